#!/usr/bin/env bash
# The README "Results" tables on mocap6: Hamming error of the sticky HDP-HMM (several seeds) and
# of the Bayes-HMM and ML-HMM baselines with K = 12, and the seed study's Figure 15 comparison
# (ln p(y) after 10 iterations against the number of states: finite models at each K averaged
# over 3 seeds, the sticky model over 30 seeds at the number of states it chose).
#
# Usage: scripts/fig15.sh CONFIG DATA_DIR > results.md
#   CONFIG   a config file for every run (default: config/mocap6.toml; "-" = built-in defaults)
#   DATA_DIR the mocap6 folder (required: its <stem>.csv and <stem>.labels files)
# Environment: SWEEPS (iterations of the Hamming runs, default 100), SEEDS (sticky seeds of the
# Hamming table, default 10), KS (the K of Figure 15, default "2 4 6 8 10 12 14 16 20 25 30"),
# STUDY_EPS (an extra ML-HMM column with this epsilon, default 1.0: on standardised data that is
# about one dimension's variance, the strength the study's 1e-4 had on its data of amplitude 1e-2;
# empty = no extra column; skipped when CONFIG has its own [baseline] section).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
config=${1:-$root/config/mocap6.toml}
data=${2:?usage: scripts/fig15.sh CONFIG DATA_DIR (the mocap6 folder)}
[[ -d $data ]] || { echo "error: $data is not a directory" >&2; exit 2; }
sweeps=${SWEEPS:-100}
seeds=${SEEDS:-10}
ks=${KS:-2 4 6 8 10 12 14 16 20 25 30}
study_eps=${STUDY_EPS-1.0}
cargo build --release --quiet --manifest-path "$root/Cargo.toml"
bin=$root/target/release/articulate
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
config_args=()
[[ $config != - ]] && config_args=(--config "$config")
eps_args=()
if [[ -n $study_eps ]] && ! { [[ $config != - ]] && grep -q '^\[baseline\]' "$config"; }; then
    { [[ $config != - ]] && cat "$config"; printf '\n[baseline]\nepsilon = %s\n' "$study_eps"; } > "$work/eps.toml"
    eps_args=(--config "$work/eps.toml")
else
    study_eps=
fi

CONFIG_ARGS=("${config_args[@]}")
# run NAME ARGS...: one segment run (with CONFIG_ARGS), JSON in $work/NAME.json, labels in $work/NAME/.
run() {
    local name=$1
    shift
    "$bin" segment "$data"/*.csv "${CONFIG_ARGS[@]}" --out "$work/$name.json" \
        --labels-dir "$work/$name" "$@" 2>/dev/null
}
# hamming NAME: pooled Hamming of a run's labels.
hamming() {
    "$bin" eval --truth-dir "$data" --pred-dir "$work/$1" --json |
        python3 -c 'import json,sys; print(json.load(sys.stdin)["hamming"])'
}

echo "config: ${config}; data: ${data}; $sweeps iterations per Hamming run"
echo
echo "| model | K / L | runs | Hamming mean ± sd | best | at highest final ln p(y) | states used (mean) |"
echo "|---|---|---|---|---|---|---|"
table_row() { # LABEL SIZE NAMES...
    local label=$1 size=$2
    shift 2
    for n in "$@"; do
        printf '%s %s\n' "$(hamming "$n")" "$work/$n.json"
    done | python3 -c '
import json, statistics, sys
rows = [l.split() for l in sys.stdin if l.strip()]
h = [float(r[0]) for r in rows]
res = [json.load(open(r[1])) for r in rows]
last = [r["trace"][-1]["ln_lik"] for r in res]
used = [len(r["model"]["states_used"]) for r in res]
pick = max(range(len(h)), key=lambda i: last[i])
sd = statistics.stdev(h) if len(h) > 1 else 0.0
print(f"| {sys.argv[1]} | {sys.argv[2]} | {len(h)} | {statistics.mean(h):.3f} ± {sd:.3f} | {min(h):.3f} | {h[pick]:.3f} | {statistics.mean(used):.1f} |")
' "$label" "$size"
}
names=()
for s in $(seq 1 "$seeds"); do run "sticky-$s" --seed "$s" --sweeps "$sweeps"; names+=("sticky-$s"); done
table_row sticky-hdp "L = 30" "${names[@]}"
for m in bayes-hmm ml-hmm; do
    names=()
    for s in 1 2 3; do run "$m-$s" --model "$m" --states 12 --seed "$s" --sweeps "$sweeps"; names+=("$m-$s"); done
    table_row "$m" "K = 12" "${names[@]}"
done

echo
echo "Figure 15: ln p(y | parameters) at iteration 10 (mean ± sd over seeds)"
echo
if [[ -n $study_eps ]]; then
    echo "| states | ML-HMM (3 seeds) | Bayes-HMM (3 seeds) | ML-HMM, epsilon = $study_eps (3 seeds) |"
    echo "|---|---|---|---|"
else
    echo "| states | ML-HMM (3 seeds) | Bayes-HMM (3 seeds) |"
    echo "|---|---|---|"
fi
ll10() { # NAMES...: "mean ± sd" of ln_lik at iteration 10
    for n in "$@"; do echo "$work/$n.json"; done | python3 -c '
import json, statistics, sys
v = [json.load(open(l.strip()))["trace"][9]["ln_lik"] for l in sys.stdin if l.strip()]
sd = statistics.stdev(v) if len(v) > 1 else 0.0
print(f"{statistics.mean(v):.1f} ± {sd:.1f}")'
}
for k in $ks; do
    row="| $k"
    for m in ml-hmm bayes-hmm; do
        names=()
        for s in 1 2 3; do run "f-$m-$k-$s" --model "$m" --states "$k" --seed "$s" --sweeps 10; names+=("f-$m-$k-$s"); done
        row+=" | $(ll10 "${names[@]}")"
    done
    if [[ -n $study_eps ]]; then
        CONFIG_ARGS=("${eps_args[@]}")
        names=()
        for s in 1 2 3; do run "f-eps-$k-$s" --model ml-hmm --states "$k" --seed "$s" --sweeps 10; names+=("f-eps-$k-$s"); done
        CONFIG_ARGS=("${config_args[@]}")
        row+=" | $(ll10 "${names[@]}")"
    fi
    echo "$row |"
done
names=()
for s in $(seq 1 30); do run "f-sticky-$s" --seed "$s" --sweeps 10; names+=("f-sticky-$s"); done
for n in "${names[@]}"; do echo "$work/$n.json"; done | python3 -c '
import json, statistics, sys
res = [json.load(open(l.strip())) for l in sys.stdin if l.strip()]
v = [r["trace"][9]["ln_lik"] for r in res]
k = [r["trace"][9]["states_used"] for r in res]
print()
print(f"sticky HDP-HMM (L = 30, 30 seeds): ln p(y) at sweep 10 = {statistics.mean(v):.1f} ± {statistics.stdev(v):.1f}, "
      f"with {statistics.mean(k):.1f} ± {statistics.stdev(k):.1f} states in use (range {min(k)}-{max(k)})")'
