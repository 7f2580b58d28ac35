#!/usr/bin/env bash
# Universal successor features on the reacher, one run per variant and seed, two jobs at a time
# (2 cores); then each variant's table, normalized by the DQN baselines of results/plain-5seeds
# (the shipped SF-DQN table's baselines, seeds 0-4).
# Usage: bench/usfa_transfer.sh [SEED...]        (default seeds: 0 1 2 3 4)
# VARIANTS lists name=config=out triples; the default is the off-policy pair:
#   headline=configs/reacher-usfa.toml=results/usfa clean=configs/reacher-usfa-clean.toml=results/usfa-clean
# With its own exploration (results/usfa-own, results/usfa-own-clean):
#   VARIANTS="own=configs/reacher-usfa-own.toml=results/usfa-own own-clean=configs/reacher-usfa-own-clean.toml=results/usfa-own-clean" bench/usfa_transfer.sh
# A run whose directory already exists is resumed from its newest checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2 3 4)
default_variants="headline=configs/reacher-usfa.toml=results/usfa clean=configs/reacher-usfa-clean.toml=results/usfa-clean"
read -r -a variants <<< "${VARIANTS:-$default_variants}"
cargo build --release -p sf-train
runs=${RUNS:-runs-usfa}
mkdir -p "$runs" logs
# The runs use a copy, so a rebuild meanwhile cannot change the code of the later jobs.
bin=$runs/sf-train
cp target/release/sf-train "$bin"
{
    for s in "${seeds[@]}"; do
        for v in "${variants[@]}"; do
            IFS== read -r name config _ <<< "$v"
            mkdir -p "$runs/$name"
            echo "$config $runs/$name/usfa-s$s $s"
        done
    done
} | xargs -P 2 -L 1 sh -c '
    config=$0 out=$1 seed=$2
    name=usfa-$(basename "$(dirname "$out")")-s$seed
    if [ -f "$out/latest" ]; then extra=--resume; else extra=; fi
    '"$bin"' reacher train --config "$config" --out "$out" --seed "$seed" --quiet $extra \
        > "logs/$name.log" 2>&1 || echo "FAILED: $name" >> logs/failures.log'
seed_list=$(IFS=,; echo "${seeds[*]}")
baselines=results/plain-5seeds/reacher-transfer.json
for v in "${variants[@]}"; do
    IFS== read -r name _ out <<< "$v"
    "$bin" reacher results --runs "$runs/$name" --seeds "$seed_list" --episodes 30 \
        --baselines "$baselines" --out "$out"
done
