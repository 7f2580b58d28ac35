#!/usr/bin/env bash
# Universal successor features on the reacher: the headline D_z (configs/reacher-usfa.toml) and
# its clean variant (configs/reacher-usfa-clean.toml), one run per seed, two jobs at a time
# (2 cores); then each table, normalized by the DQN baselines of results/plain-5seeds (the shipped
# SF-DQN table's baselines, seeds 0-4), into results/usfa and results/usfa-clean.
# Usage: bench/usfa_transfer.sh [SEED...]        (default seeds: 0 1 2 3 4)
# A run whose directory already exists is resumed from its newest checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2 3 4)
cargo build --release -p sf-train
runs=${RUNS:-runs-usfa}
mkdir -p "$runs/headline" "$runs/clean" logs
# The runs use a copy, so a rebuild meanwhile cannot change the code of the later jobs.
bin=$runs/sf-train
cp target/release/sf-train "$bin"
{
    for s in "${seeds[@]}"; do
        echo "configs/reacher-usfa.toml $runs/headline/usfa-s$s $s"
        echo "configs/reacher-usfa-clean.toml $runs/clean/usfa-s$s $s"
    done
} | xargs -P 2 -L 1 sh -c '
    config=$0 out=$1 seed=$2
    name=usfa-$(basename "$(dirname "$out")")-s$seed
    if [ -f "$out/latest" ]; then extra=--resume; else extra=; fi
    '"$bin"' reacher train --config "$config" --out "$out" --seed "$seed" --quiet $extra \
        > "logs/$name.log" 2>&1 || echo "FAILED: $name" >> logs/failures.log'
seed_list=$(IFS=,; echo "${seeds[*]}")
baselines=results/plain-5seeds/reacher-transfer.json
"$bin" reacher results --runs "$runs/headline" --seeds "$seed_list" --episodes 30 \
    --baselines "$baselines" --out "${OUT:-results/usfa}"
"$bin" reacher results --runs "$runs/clean" --seeds "$seed_list" --episodes 30 \
    --baselines "$baselines" --out "${OUT_CLEAN:-results/usfa-clean}"
