#!/usr/bin/env bash
# Renders a `segment --report` HTML file in real headless Chromium and writes a PNG screenshot.
# Usage: scripts/report-screenshot.sh REPORT.html OUT.png [WIDTH HEIGHT]
# Needs Debian's chromium (`apt-get install -y chromium`); exits 3 with a message when it is
# missing, so callers can skip loudly. Not part of `cargo test`.
set -euo pipefail
html=${1:?usage: $0 REPORT.html OUT.png [WIDTH HEIGHT]}
png=${2:?usage: $0 REPORT.html OUT.png [WIDTH HEIGHT]}
width=${3:-1100}
height=${4:-2400}
browser=$(command -v chromium || command -v chromium-browser || true)
if [[ -z "$browser" ]]; then
    echo "SKIPPED: no chromium on PATH (apt-get install -y chromium)" >&2
    exit 3
fi
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
# The background-networking flags keep Chromium from dialling out on a closed network.
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --hide-scrollbars --window-size="$width,$height" \
    --screenshot="$png" "file://$(realpath "$html")" 2>"$profile/stderr" || {
    cat "$profile/stderr" >&2
    exit 1
}
[[ -s "$png" ]] || { echo "no screenshot written" >&2; cat "$profile/stderr" >&2; exit 1; }
echo "wrote $png"
