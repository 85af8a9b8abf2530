#!/usr/bin/env bash
# Side-by-side with the reference peers in one run, on the same data, one core each: seconds per
# sweep and Hamming error after optimal matching, as markdown tables with the speed ratio. First
# pyhsmm 0.1.7 (weak-limit sticky HDP-HMM, Gaussian states; median of 100 sweeps), then
# pyhsmm-autoregressive (ARWeakLimitStickyHDPHMM, MNIW prior; median of AR_SWEEPS sweeps, default
# 30) against `emission = "ar"` with the peer's settings on the switching VAR chains the peer
# writes (T in AR_TS, default "6000 60000"; D, r in {6 1, 12 2}; L in {20, 50}). AR=0 skips them.
#
# usage: scripts/peer_compare.sh PEER_DIR [OUT_DIR]
#   PEER_DIR the peer package (its install.sh; PEER_VENV: an existing venv made by it)
# Installs the peer into $PEER_VENV (default /tmp/articulate-peer-venv) when missing (2-3 min);
# a venv that already has it is reused.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
peer="${1:?usage: scripts/peer_compare.sh PEER_DIR [OUT_DIR]}"
out="${2:-$(mktemp -d)}"
venv="${PEER_VENV:-/tmp/articulate-peer-venv}"
mkdir -p "$out"
# Whether the venv already holds a peer package: both pyhsmm packages import logsumexp from
# scipy.misc, which this scipy no longer has, so the check sets it as the bench scripts do (a
# bare `import pyhsmm` fails, which would reinstall the venv on every run).
has() {
  [ -x "$venv/bin/python" ] && MPLBACKEND=Agg "$venv/bin/python" -c \
    "import scipy.misc, scipy.special; scipy.misc.logsumexp = scipy.special.logsumexp; import $1" 2>/dev/null
}
has pyhsmm || "$peer/install.sh" "$venv" >&2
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
for tl in "600 20" "600 50" "6000 20" "6000 50" "60000 20" "60000 50"; do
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

[ "${AR:-1}" = 0 ] && exit 0
has autoregressive || "$peer/install.sh" "$venv" >&2
echo
echo "| T | D | r | L | pyhsmm-ar s/sweep | articulate s/sweep | speed-up | pyhsmm-ar Hamming | articulate Hamming | articulate states |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for dr in "6 1" "12 2"; do
  set -- $dr; D=$1; r=$2
  for L in 20 50; do
    log="$out/peer_ar_D${D}_r${r}_L${L}.log"
    # shellcheck disable=SC2086
    PEER_DATA_DIR="$out" PEER_VENV="$venv" "$peer/run_bench_ar.sh" --T ${AR_TS:-6000 60000} --D "$D" --r "$r" --L "$L" \
      --sweeps "${AR_SWEEPS:-30}" > "$log" 2>&1
    cp "$out/results_ar.json" "$out/results_ar_D${D}_r${r}_L${L}.json"
    for T in ${AR_TS:-6000 60000}; do
      stem="synthetic_ar_T${T}_D${D}_r${r}"
      printf '[reduce]\nvariance_kept = 1.0\n[model]\ntruncation = %s\nalpha = 6.0\ngamma = 6.0\nkappa = 50.0\nemission = "ar"\nar_lags = %s\n[sampler]\nsweeps = 100\n' \
        "$L" "$r" > "$out/ar_L${L}_r${r}.toml"
      taskset -c 0 "$bin" segment "$out/$stem.csv" --config "$out/ar_L${L}_r${r}.toml" \
        --out "$out/articulate_${stem}_L${L}.json" --labels-dir "$out/labels_${stem}_L${L}" 2>/dev/null
      cp "$out/${stem}_labels.txt" "$out/${stem}_truth.labels"
      a_h=$(ham "$out/${stem}_truth.labels" "$out/labels_${stem}_L${L}/$stem.labels")
      "$venv/bin/python" - "$out/results_ar_D${D}_r${r}_L${L}.json" "$out/articulate_${stem}_L${L}.json" "$T" "$a_h" <<'PY'
import json, sys
peer = next(p for p in json.load(open(sys.argv[1])) if p["T"] == int(sys.argv[3]))
a = json.load(open(sys.argv[2]))
s = a["seconds_per_sweep"]
print(f"| {peer['T']} | {peer['D']} | {peer['r']} | {peer['L']} | {peer['s_per_sweep']:.5f} | {s:.5f} | "
      f"{peer['s_per_sweep'] / s:.1f}x | {peer['hamming']:.4f} | {sys.argv[4]} | {len(a['model']['states_used'])} |")
PY
    done
  done
done
