#!/usr/bin/env bash
# Adaptation on the 8 test targets against DQN from scratch (results/adapt/): for each seed,
# `reacher adapt` of the finished SF-DQN run SOURCES/sfdqn-s{seed} to each test target for
# STEPS (100k) steps, and DQN from scratch on the same target with configs/reacher-dqn-curve.toml
# (400k steps: its first 100k are the same-budget comparison, its end the 4x baseline), both
# scored every 5 000 steps on the same 20 evaluation episodes (seed = the run's seed); JOBS at a
# time (default 2, the machine's cores). Then the curves, their table and plot.
# DQN runs to 4x only for the seeds in DQN4X_SEEDS (default: all), the others stop at 100k
# (configs/reacher-dqn-curve-1x.toml).
# Usage: SOURCES=runs bench/adapt_curves.sh [SEED...]     (default seeds: 0 1 2 3 4)
# A finished job is skipped; an unfinished one is resumed.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2 3 4)
sources=${SOURCES:-runs}
runs=${RUNS:-runs-adapt}
steps=${STEPS:-100000}
cargo build --release -p sf-train
mkdir -p "$runs" logs
bin=$runs/sf-train
cp target/release/sf-train "$bin"
{
    for s in "${seeds[@]}"; do
        for k in 4 5 6 7 8 9 10 11; do
            echo "adapt $runs/adapt-t$k-s$s $(printf ckpt-%09d $((5 * steps))) --checkpoint $sources/sfdqn-s$s --target $k --seed $s --steps $steps --eval-every 5000 --eval-episodes 20"
            case " ${DQN4X_SEEDS:-${seeds[*]}} " in
                *" $s "*) echo "dqn $runs/dqn-t$k-s$s ckpt-000400000 --target $k --seed $s --config configs/reacher-dqn-curve.toml" ;;
                *) echo "dqn $runs/dqn-t$k-s$s $(printf ckpt-%09d "$steps") --target $k --seed $s --config configs/reacher-dqn-curve-1x.toml" ;;
            esac
        done
    done
} | xargs -P "${JOBS:-2}" -L 1 sh -c '
    cmd=$0 out=$1 last=$2; shift 2
    name=$(basename "$out")
    if [ -f "$out/latest" ]; then
        # A finished run (its newest checkpoint is the last step) is kept; an interrupted
        # adaptation continues; an interrupted DQN starts again.
        [ "$(cat "$out/latest")" = "$last" ] && exit 0
        if [ "$cmd" = adapt ]; then set -- --resume; else rm -rf "$out"; fi
    fi
    '"$bin"' reacher "$cmd" --out "$out" --quiet "$@" > "logs/$name.log" 2>&1 \
        || echo "FAILED: $name" >> logs/failures.log'
seed_list=$(IFS=,; echo "${seeds[*]}")
cargo run --release -p sf-train --example adapt_curves -- "$runs" "$seed_list" "$steps" "${OUT:-results/adapt}"
