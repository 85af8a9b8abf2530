#!/usr/bin/env bash
# One set of recordings segmented at two frame rates: the high rate and every FACTOR-th frame of
# it. For each seed, the Hamming error (after optimal matching, `articulate eval`) against the
# truth at each rate, between the two segmentations (the low rate's labels repeated FACTOR times),
# and the states used; then the means.
#
# usage: scripts/two_rates.sh HI_DIR LO_DIR HI_RATE FACTOR [SEEDS] [CONFIG]
#   HI_DIR, LO_DIR  <seq>.csv and <seq>.labels at the two rates (scripts/mocap6_amc.py writes
#                   the mocap6 recordings at 120 and 30 fps)
#   SEEDS           default "1 2 3 4 5"; CONFIG an articulate config file (default: built in)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
hi="${1:?usage: scripts/two_rates.sh HI_DIR LO_DIR HI_RATE FACTOR [SEEDS] [CONFIG]}"
lo="${2:?}" rate="${3:?}" factor="${4:?}" seeds="${5:-1 2 3 4 5}" config="${6:-}"
bin="${ARTICULATE:-$here/target/release/articulate}"
[ -n "${ARTICULATE:-}" ] || cargo build --release --quiet --manifest-path "$here/Cargo.toml"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
ham() { "$bin" eval --truth-dir "$1" --pred-dir "$2" --json | python3 -c 'import json,sys; print("%.3f" % json.load(sys.stdin)["hamming"])'; }
echo "| seed | ${rate} Hz vs truth | $(python3 -c "print(f'{$rate/$factor:g}')") Hz vs truth | between the rates | states (high / low) |"
echo "|---|---|---|---|---|"
for seed in $seeds; do
  for side in hi lo; do
    dir="$hi" r="$rate"
    [ "$side" = lo ] && dir="$lo" r="$(python3 -c "print($rate/$factor)")"
    mkdir -p "$work/$side-$seed"
    "$bin" segment "$dir"/*.csv --rate "$r" --seed "$seed" ${config:+--config "$config"} \
      --labels-dir "$work/$side-$seed" --out "$work/$side-$seed.json" > /dev/null 2> "$work/log" \
      || { cat "$work/log" >&2; exit 2; }
  done
  # The low rate's labels repeated to the high rate's frames, as a truth to match against.
  mkdir -p "$work/up-$seed"
  for f in "$work/hi-$seed"/*.labels; do
    n="$(wc -l < "$f")"
    awk -v k="$factor" '{for (i = 0; i < k; i++) print}' "$work/lo-$seed/$(basename "$f")" \
      | head -n "$n" > "$work/up-$seed/$(basename "$f")"
  done
  states() { python3 -c 'import json,sys; print(len(json.load(open(sys.argv[1]))["model"]["states_used"]))' "$1"; }
  echo "| $seed | $(ham "$hi" "$work/hi-$seed") | $(ham "$lo" "$work/lo-$seed") | $(ham "$work/up-$seed" "$work/hi-$seed") | $(states "$work/hi-$seed.json") / $(states "$work/lo-$seed.json") |"
done | tee "$work/rows"
python3 - "$work/rows" <<'PY'
import sys
rows = [l.strip("|\n").split("|") for l in open(sys.argv[1])]
cols = list(zip(*[[c.strip() for c in r] for r in rows]))
mean = lambda c: sum(float(x) for x in c) / len(c)
print(f"| mean | {mean(cols[1]):.3f} | {mean(cols[2]):.3f} | {mean(cols[3]):.3f} | |")
PY
