#!/usr/bin/env bash
# Settled copies of every finished run of an experiment (`sf-train reacher settle`: the run's
# policies frozen, then UPDATES more updates fitting their SFs to them on the run's replay
# buffer), two jobs at a time, the DQN baselines included; then the transfer table on them.
# Usage: bench/settle_runs.sh RUNS OUT_RUNS RESULTS UPDATES SEEDS
#   e.g. bench/settle_runs.sh runs-dueling-double runs-dds results/probes/dueling-double-settle 100000 0,1,2,3,4
# A settled run that already exists is kept (delete it to redo it).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 5 ] || { sed -n 2,7p "$0"; exit 2; }
runs=$1 settled=$2 out=$3 updates=$4 seeds=$5
cargo build --release -p sf-train
bin=target/release/sf-train
mkdir -p "$settled" logs
for s in ${seeds//,/ }; do
    for name in sfdqn-s$s dqn-t{4,5,6,7,8,9,10,11}-s$s; do echo "$name"; done
done | xargs -P 2 -I{} sh -c '
    [ -d "'"$settled"'/{}" ] && exit 0
    '"$bin"' reacher settle --run "'"$runs"'/{}" --out "'"$settled"'/{}" --updates '"$updates"' --quiet \
        > "logs/settle-$(basename "'"$settled"'")-{}.log" 2>&1 || echo "FAILED: settle {}" >> logs/failures.log'
"$bin" reacher results --runs "$settled" --seeds "$seeds" --episodes 30 --out "$out"
