#!/usr/bin/env bash
# `sf-train sweep --backend slurm` against a real Slurm: munge, slurmctld and slurmd from
# Debian's packages on localhost, one node, everything in a temporary directory. Runs
# sweeps/smoke.toml (2 learning rates × 2 seeds), checks the merged results, resubmits (every
# job skipped), cancels a sweep mid-run and resubmits it (the interrupted jobs resume), and
# submits a sweep whose trainer fails (each failure reported by index with its log). If the daemons do not come up, it fails with their logs; it never skips.
# Needs: apt-get install slurmctld slurmd slurm-client munge (scripts/test.sh does), root.
# Usage: scripts/slurm-test.sh            (SF_TRAIN=path uses that binary instead of building)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
t0=$(date +%s)

for cmd in munged slurmctld slurmd sbatch squeue sinfo scontrol; do
    command -v "$cmd" >/dev/null || {
        echo "slurm-test: $cmd not found; install slurmctld slurmd slurm-client munge (scripts/test.sh does)" >&2
        exit 1
    }
done
[ "$(id -u)" -eq 0 ] || { echo "slurm-test: the daemons run as root here; run it as root" >&2; exit 1; }

if [ -z "${SF_TRAIN:-}" ]; then
    cargo build -p sf-train
    SF_TRAIN=$root/target/debug/sf-train
fi

tmp=$(mktemp -d /tmp/sf-slurm-test.XXXXXX)
chmod 755 "$tmp"
pids=()
cleanup() {
    status=$?
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    [ -f "$tmp/munged.pid" ] && kill "$(cat "$tmp/munged.pid")" 2>/dev/null || true
    for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
    if [ "$status" -ne 0 ]; then
        for log in slurmctld.log slurmd.log munged.log; do
            [ -f "$tmp/$log" ] && { echo "--- $log (last 30 lines)" >&2; tail -30 "$tmp/$log" >&2; }
        done
        echo "slurm-test: FAILED (files kept in $tmp)" >&2
    else
        rm -rf "$tmp"
    fi
    exit "$status"
}
trap cleanup EXIT

# munge: its own key and socket, so nothing on the machine is touched.
mkdir -m 755 "$tmp/munge"
dd if=/dev/urandom of="$tmp/munge.key" bs=1024 count=1 status=none
chmod 400 "$tmp/munge.key"
munged --force --socket="$tmp/munge/munge.sock" --key-file="$tmp/munge.key" \
    --log-file="$tmp/munged.log" --pid-file="$tmp/munged.pid" --seed-file="$tmp/munge/seed"

# Ports from a random range, to stay clear of another cluster on the machine.
port=$((20000 + RANDOM % 20000))
node=$(hostname -s)
cpus=$(nproc)
mkdir "$tmp/ctld" "$tmp/d" "$tmp/shared"
cat >"$tmp/slurm.conf" <<EOF
ClusterName=sftest
SlurmctldHost=$node(127.0.0.1)
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$tmp/munge/munge.sock
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$port
SlurmdPort=$((port + 1))
StateSaveLocation=$tmp/ctld
SlurmdSpoolDir=$tmp/d
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
MinJobAge=600
NodeName=$node CPUs=$cpus RealMemory=4000 State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$tmp/slurm.conf
slurmctld -D -f "$SLURM_CONF" >>"$tmp/slurmctld.log" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >>"$tmp/slurmd.log" 2>&1 &
pids+=($!)
for _ in $(seq 60); do
    state=$(sinfo -h -o %T 2>/dev/null || true)
    [ "$state" = idle ] && break
    for pid in "${pids[@]}"; do
        kill -0 "$pid" 2>/dev/null || { echo "slurm-test: a Slurm daemon exited at start" >&2; exit 1; }
    done
    sleep 0.5
done
[ "$state" = idle ] || { echo "slurm-test: node $node is '${state:-unknown}', not idle, after 30 s" >&2; exit 1; }
echo "slurm-test: slurmctld and slurmd up on $node ($cpus CPUs, ports $port-$((port + 1)))"

check() { grep -q -- "$1" "$2" || { echo "slurm-test: no '$1' in $2:" >&2; cat "$2" >&2; exit 1; }; }

# 1. The dry run prints the script and writes nothing.
sweep=$tmp/shared/sweep
"$SF_TRAIN" sweep --spec sweeps/smoke.toml --backend slurm --out "$sweep" --dry-run >"$tmp/dry.txt"
[ "$(head -1 "$tmp/dry.txt")" = '#!/bin/bash' ] || { echo "slurm-test: --dry-run printed more than the script" >&2; exit 1; }
check '#SBATCH --array=0-3' "$tmp/dry.txt"
check '#SBATCH --mem=1G' "$tmp/dry.txt"
[ ! -e "$sweep" ] || { echo "slurm-test: --dry-run wrote $sweep" >&2; exit 1; }

# 2. The sweep: 4 array tasks, followed to the end, merged.
"$SF_TRAIN" sweep --spec sweeps/smoke.toml --backend slurm --out "$sweep" --episodes 2 --poll 1 \
    | tee "$tmp/sweep.txt"
check 'submitted .* as Slurm job' "$tmp/sweep.txt"
check '4 jobs in .* 4 trained, 0 resumed, 0 skipped (finished before), 0 failed' "$tmp/sweep.txt"
check 'merged 4 of 4 jobs of sweep smoke' "$tmp/sweep.txt"
for f in "$sweep"/logs/sf-sweep-smoke-*_{0,1,2,3}.log; do
    [ -f "$f" ] || { echo "slurm-test: no array task log $f" >&2; exit 1; }
done

# 3. `reacher results` merges the sweep folder on its own.
"$SF_TRAIN" reacher results --runs "$sweep" --episodes 2 --out "$tmp/merged" | tee "$tmp/results.txt"
json=$tmp/merged/sweep-results.json
[ "$(grep -c '"index":' "$json")" -eq 4 ] || { echo "slurm-test: $json does not hold 4 jobs" >&2; exit 1; }
check '"unfinished": \[\]' "$json"
check 'smoke-lr=0.001 .*over 2 seeds' "$tmp/results.txt"
check 'smoke-lr=0.0003 .*over 2 seeds' "$tmp/results.txt"
[ -s "$tmp/merged/sweep-returns.png" ] || { echo "slurm-test: no sweep-returns.png" >&2; exit 1; }

# 4. Resubmitting skips every finished job and submits nothing.
"$SF_TRAIN" sweep --spec sweeps/smoke.toml --backend slurm --out "$sweep" --episodes 2 --poll 1 >"$tmp/again.txt"
check '4 finished (skipped)' "$tmp/again.txt"
check 'nothing to submit' "$tmp/again.txt"

# 5. Cancelled mid-run (longer jobs: 4 × 20 000 steps, several seconds even at the fast update's
# speed, so the cancel lands mid-run), then resubmitted: the array tasks are
# reported as cancelled, and the interrupted jobs resume from their checkpoints.
sed -e 's|^steps_per_task = .*|steps_per_task = 20000|' -e 's|^seeds = .*|seeds = [0]|' \
    -e 's|^name = .*|name = "cancel"|' sweeps/smoke.toml >"$tmp/cancel.toml"
cancel=$tmp/shared/cancel
"$SF_TRAIN" sweep --spec "$tmp/cancel.toml" --backend slurm --out "$cancel" --episodes 2 --poll 1 \
    >"$tmp/cancel.txt" 2>&1 &
follower=$!
for _ in $(seq 600); do
    [ -f "$cancel/smoke-lr=0.001/sfdqn-s0/latest" ] && [ -f "$cancel/smoke-lr=0.0003/sfdqn-s0/latest" ] && break
    sleep 0.1
done
scancel --name sf-sweep-cancel
if wait "$follower"; then
    echo "slurm-test: the cancelled sweep exited 0" >&2
    cat "$tmp/cancel.txt" >&2
    exit 1
fi
check 'job 0 (smoke-lr=0.001 s0) failed: array task 0 CANCELLED' "$tmp/cancel.txt"
"$SF_TRAIN" sweep --spec "$tmp/cancel.toml" --backend slurm --out "$cancel" --episodes 2 --poll 1 \
    >"$tmp/resumed.txt" 2>&1 || { cat "$tmp/resumed.txt" >&2; exit 1; }
check '0 new, 2 interrupted (resumed), 0 finished (skipped)' "$tmp/resumed.txt"
check '0 trained, 2 resumed, 0 skipped (finished before), 0 failed' "$tmp/resumed.txt"
check 'merged 2 of 2 jobs of sweep cancel' "$tmp/resumed.txt"
grep -h 'resumed\|interrupted' "$tmp/resumed.txt"

# 6. A trainer that fails: each failed array task is named by index with the tail of its log.
cat >"$tmp/shared/failing-sf-train" <<'EOF'
#!/bin/sh
echo "failing trainer: asked for $*"
echo "boom: the trainer gave up" >&2
exit 3
EOF
chmod +x "$tmp/shared/failing-sf-train"
sed -e "s|^# partition = .*|binary = \"$tmp/shared/failing-sf-train\"|" -e 's|^seeds = .*|seeds = [0]|' \
    -e 's|^name = .*|name = "failing"|' sweeps/smoke.toml >"$tmp/failing.toml"
sed -i "s|^configs = .*|configs = [\"$root/configs/smoke.toml\"]|" "$tmp/failing.toml"
if "$SF_TRAIN" sweep --spec "$tmp/failing.toml" --backend slurm --out "$tmp/shared/failing" --poll 1 \
    >"$tmp/failing.txt" 2>&1; then
    echo "slurm-test: a sweep whose trainer fails exited 0" >&2
    cat "$tmp/failing.txt" >&2
    exit 1
fi
check 'job 0 (smoke-lr=0.001 s0) failed: array task 0 FAILED, exit code 3:0' "$tmp/failing.txt"
check 'job 1 (smoke-lr=0.0003 s0) failed: array task 1 FAILED, exit code 3:0' "$tmp/failing.txt"
check '| boom: the trainer gave up' "$tmp/failing.txt"
check 'error: 2 of 2 jobs failed' "$tmp/failing.txt"
sed -n '/^job 0 (/,$p' "$tmp/failing.txt"

echo "slurm-test: ok in $(($(date +%s) - t0)) s"
