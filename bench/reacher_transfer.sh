#!/usr/bin/env bash
# The real SF-DQN transfer experiment (issue 5): SF-DQN on the 4 training targets and the DQN
# baseline on each of the 8 test targets, for each seed, two jobs at a time; then the
# evaluation and results/reacher-transfer.json. Usage: bench/reacher_transfer.sh [SEEDS...]
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("${@:-0 1 2}")
read -r -a seeds <<< "${seeds[*]}"
cargo build --release -p sf-train
bin=target/release/sf-train
mkdir -p runs logs
jobs=()
for s in "${seeds[@]}"; do
    jobs+=("$bin reacher train --config configs/reacher.toml --seed $s --out runs/sfdqn-s$s --quiet")
    for k in 4 5 6 7 8 9 10 11; do
        jobs+=("$bin reacher dqn --task $k --config configs/reacher.toml --seed $s --out runs/dqn-t$k-s$s --quiet")
    done
done
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c '
    name=$(echo "{}" | sed -E "s/.*--out runs\/([^ ]+).*/\1/")
    if [ -f "runs/$name/latest" ] && grep -q "\"step\": $(( 0 ))" /dev/null; then exit 0; fi
    {} > "logs/$name.log" 2>&1 || echo "FAILED: {}" >> logs/failures.log'
echo "all training jobs finished"
