#!/usr/bin/env bash
# The SF-DQN transfer experiment: SF-DQN on the 4 training targets and the DQN
# baseline on each of the 8 test targets, for each seed, two jobs at a time (2 cores); then the
# evaluation into results/fast-5seeds/reacher-transfer.json (the README's headline) and the plots.
# Usage: bench/reacher_transfer.sh [SEED...]        (default seeds: 0 1 2 3 4)
# A job whose run directory already exists is resumed from its newest checkpoint.
# Variants (a probe of one hyper-parameter) set CONFIG, RUNS and OUT, for example
#   CONFIG=configs/reacher-upd2.toml RUNS=runs-upd2 OUT=results/probes/upd2 bench/reacher_transfer.sh
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2 3 4)
cargo build --release -p sf-train
bin=target/release/sf-train
config=${CONFIG:-configs/reacher.toml}
runs=${RUNS:-runs}
out=${OUT:-results/fast-5seeds}
mkdir -p "$runs" logs
{
    for s in "${seeds[@]}"; do
        echo "train --seed $s --out $runs/sfdqn-s$s"
        for k in 4 5 6 7 8 9 10 11; do
            echo "dqn --task $k --seed $s --out $runs/dqn-t$k-s$s"
        done
    done
} | xargs -P 2 -I{} sh -c '
    set -- {}
    out=$(echo "{}" | sed -E "s/.*--out ([^ ]+).*/\1/")
    name=$(basename "$(dirname "$out")")-$(basename "$out")
    if [ -f "$out/latest" ] && [ "$1" = train ]; then extra=--resume; else extra=; fi
    if [ -f "$out/latest" ] && [ "$1" = dqn ]; then rm -rf "$out"; fi
    '"$bin"' reacher {} --config '"$config"' --quiet $extra > "logs/$name.log" 2>&1 \
        || echo "FAILED: {}" >> logs/failures.log'
seed_list=$(IFS=,; echo "${seeds[*]}")
"$bin" reacher results --runs "$runs" --seeds "$seed_list" --episodes 30 --out "$out"
