#!/usr/bin/env bash
# The Python client's tests against the real daemon: creates (once) a venv under target/,
# installs the pinned test requirements and this package into it, and runs pytest.
#
#   clients/python/ci.sh [PYTEST ARGS...]
#
# ARTICULATE_BIN names the articulate binary to test (the cargo test running this script sets
# it); without it the release binary is built. PYTHON picks the interpreter (python3).
set -euo pipefail
client="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$client/../.." && pwd)"
venv="$root/target/python-venv"
python="${PYTHON:-python3}"

if [[ -z "${ARTICULATE_BIN:-}" ]]; then
    cargo build --release --quiet --features bridge --manifest-path "$root/Cargo.toml"
    export ARTICULATE_BIN="$root/target/release/articulate"
fi

# One set-up at a time: a second run in this checkout (a developer's run beside
# `cargo test`) waits here instead of deleting the venv the first one is installing into.
mkdir -p "$root/target"
exec 9>"$root/target/python-venv.lock"
flock 9

# Recreated when the pinned requirements change; reinstalled when the package's files do.
want="$(cat "$client/requirements-test.txt" | sha256sum | cut -d' ' -f1)"
if [[ ! -x "$venv/bin/python" || "$(cat "$venv/.requirements" 2>/dev/null)" != "$want" ]]; then
    rm -rf "$venv"
    "$python" -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
        -r "$client/requirements-test.txt"
    echo "$want" > "$venv/.requirements"
fi
pkg="$(cd "$client" && find pyproject.toml README.md src -type f -not -path '*/__pycache__/*' \
    | sort | xargs sha256sum | sha256sum | cut -d' ' -f1)"
if [[ "$(cat "$venv/.package" 2>/dev/null)" != "$pkg" ]]; then
    # Built from a copy, so setuptools writes nothing into the source tree.
    rm -rf "$venv/package-src" && mkdir "$venv/package-src"
    cp -r "$client/pyproject.toml" "$client/README.md" "$client/src" "$venv/package-src/"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps \
        --no-build-isolation --force-reinstall "$venv/package-src"
    echo "$pkg" > "$venv/.package"
fi
flock -u 9
exec 9>&-
cd "$client"
exec "$venv/bin/python" -m pytest -p no:cacheprovider "$@"
