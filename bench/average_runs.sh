#!/usr/bin/env bash
# Weight-averaged copies of every finished run of an experiment (`sf-train reacher average`:
# the mean of each run's two kept checkpoints, 10k steps apart), then the transfer table on them.
# Usage: bench/average_runs.sh RUNS OUT_RUNS RESULTS SEEDS
#   e.g. bench/average_runs.sh runs-dueling runs-dueling-avg results/probes/dueling-s34-avg 3,4
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 4 ] || { sed -n 2,5p "$0"; exit 2; }
runs=$1 avg=$2 out=$3 seeds=$4
cargo build --release -p sf-train
bin=target/release/sf-train
for s in ${seeds//,/ }; do
    for name in sfdqn-s$s dqn-t{4,5,6,7,8,9,10,11}-s$s; do
        rm -rf "${avg:?}/$name"
        "$bin" reacher average --run "$runs/$name" --out "$avg/$name"
    done
done
"$bin" reacher results --runs "$avg" --seeds "$seeds" --episodes 30 --out "$out"
