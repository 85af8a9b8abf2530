#!/usr/bin/env bash
# Side-by-side with the reference peer (pyhsmm 0.1.7, weak-limit sticky HDP-HMM) in one run, on
# the same data, one core each: seconds per sweep (median of 100) and Hamming error after optimal
# matching. Prints a markdown table with the speed ratio.
#
# usage: scripts/peer_compare.sh PEER_DIR [OUT_DIR]
#   PEER_DIR the peer package (its install.sh; PEER_VENV: an existing venv made by it)
# Installs the peer into $PEER_VENV (default /tmp/articulate-peer-venv) when missing (2-3 min).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
peer="${1:?usage: scripts/peer_compare.sh PEER_DIR [OUT_DIR]}"
out="${2:-$(mktemp -d)}"
venv="${PEER_VENV:-/tmp/articulate-peer-venv}"
mkdir -p "$out"
[ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import pyhsmm" 2>/dev/null || "$peer/install.sh" "$venv" >&2
cargo build --release --quiet --manifest-path "$here/Cargo.toml"
bin="$here/target/release/articulate"
ham() { "$venv/bin/python" - "$1" "$2" <<'PY'
import sys, numpy as np
from scipy.optimize import linear_sum_assignment
t = np.loadtxt(sys.argv[1], dtype=int); p = np.loadtxt(sys.argv[2], dtype=int)
ti = {v: i for i, v in enumerate(np.unique(t))}; pi = {v: i for i, v in enumerate(np.unique(p))}
C = np.zeros((len(ti), len(pi)))
for a, b in zip(t, p): C[ti[a], pi[b]] += 1
r, c = linear_sum_assignment(-C)
print("%.4f" % (1 - C[r, c].sum() / len(t)))
PY
}
echo "| T | L | pyhsmm s/sweep | articulate s/sweep | speed-up | pyhsmm Hamming | articulate Hamming | articulate states |"
echo "|---|---|---|---|---|---|---|---|"
for tl in "600 20" "6000 20" "6000 50" "60000 20" "60000 50"; do
  set -- $tl; T=$1; L=$2
  log="$out/peer_T${T}_L${L}.log"
  PEER_DATA_DIR="$out" PEER_VENV="$venv" "$peer/run_bench.sh" --T "$T" --L "$L" --sweeps 100 --skip-hmmlearn > "$log" 2>&1
  line=$(grep -E "^pyhsmm +T= *$T " "$log" | tail -1)
  p_s=$(sed -E 's/.* ([0-9.]+) s\/sweep.*/\1/' <<<"$line")
  p_h=$(sed -E 's/.*ham=([0-9.]+).*/\1/' <<<"$line")
  taskset -c 0 "$bin" segment "$out/synthetic_T$T.csv" --config "$here/tests/data/peer.toml" --truncation "$L" \
    --out "$out/articulate_T${T}_L${L}.json" --labels-dir "$out/labels_T${T}_L${L}" 2>/dev/null
  a_s=$("$venv/bin/python" -c "import json,sys; print('%.5f' % json.load(open(sys.argv[1]))['seconds_per_sweep'])" "$out/articulate_T${T}_L${L}.json")
  a_n=$("$venv/bin/python" -c "import json,sys; print(len(json.load(open(sys.argv[1]))['model']['states_used']))" "$out/articulate_T${T}_L${L}.json")
  a_h=$(ham "$out/synthetic_T${T}_labels.txt" "$out/labels_T${T}_L${L}/synthetic_T$T.labels")
  ratio=$("$venv/bin/python" -c "print('%.1fx' % ($p_s / $a_s))")
  echo "| $T | $L | $p_s | $a_s | $ratio | $p_h | $a_h | $a_n |"
done
