#!/usr/bin/env bash
# SF-DQN gradient updates per second on ONE thread: sf-train's fast update, its candle reference
# and the PyTorch twin (bench/torch_sfdqn.py), for configs/reacher.toml at batch 32 with all four
# policies trained (task 3). The machine is shared and drifts, so the three are measured in ROUNDS
# interleaved rounds and the ratios are taken within each round. Before timing, the twin checks
# that it computes the same loss, gradient and Adam step as sf-train on the same weights and batch
# (exit 1 past 1e-5).
#
# Usage: bench/train_speed.sh [ROUNDS] [--full]
#   --full also trains a whole seed of configs/reacher.toml (400k env steps) and the DQN baseline
#   (100k steps) with the fast update, and a 40k-step chunk (10k per task) with each update.
# Writes bench/results/train-speed.md. Installs torch with pip if it is missing (PyPI's Linux
# wheel is the CUDA build: ~5 GB installed with its nvidia-* and triton packages, ~3.5 min here;
# only its CPU path is used).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=5
full=0
for a in "$@"; do
    case "$a" in
        --full) full=1 ;;
        ''|*[!0-9]*) echo "usage: bench/train_speed.sh [ROUNDS] [--full]" >&2; exit 2 ;;
        *) rounds=$a ;;
    esac
done
export RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1

if ! python3 -c "import torch" 2>/dev/null; then
    echo "train_speed.sh: PyTorch is missing; installing it with pip (PyPI's wheel with its CUDA" >&2
    echo "libraries, ~5 GB installed; the bench uses only its CPU path)" >&2
    pip install --quiet torch
fi
cargo build --release -p sf-train >/dev/null
bin=target/release/sf-train
cfg=configs/reacher.toml
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

echo "== equivalence: the same weights and batch through sf-train and torch" >&2
check_out=""
for task in 0 3; do
    "$bin" reacher speed --config "$cfg" --task "$task" --updates 1 --record "$tmp/rec$task.json" >/dev/null
    check_out+="$(python3 bench/torch_sfdqn.py --check "$tmp/rec$task.json")"$'\n'
done
printf '%s' "$check_out" >&2

rows=()
for r in $(seq "$rounds"); do
    echo "== round $r of $rounds" >&2
    fast=$("$bin" reacher speed --config "$cfg" --backend fast --updates 20000 --json)
    cand=$("$bin" reacher speed --config "$cfg" --backend candle --updates 2000 --json)
    torch=$(python3 bench/torch_sfdqn.py --bench --updates 2000)
    rows+=("$fast|$cand|$torch")
done

full_out=""
if [ "$full" = 1 ]; then
    echo "== a whole seed of $cfg (400k env steps), fast update" >&2
    full_out+="sfdqn-full|$("$bin" reacher train --config "$cfg" --out "$tmp/sfdqn" --quiet | tail -1)"$'\n'
    echo "== DQN baseline (100k env steps), fast update" >&2
    full_out+="dqn-full|$("$bin" reacher dqn --target 0 --config "$cfg" --out "$tmp/dqn" --quiet | tail -1)"$'\n'
    for b in fast candle; do
        echo "== a 40k-step chunk (10k per task), $b update" >&2
        sed -e 's/^steps_per_task = .*/steps_per_task = 10000/' -e 's/^checkpoint_every = .*/checkpoint_every = 10000/' \
            "$cfg" > "$tmp/chunk-$b.toml"
        echo "backend = \"$b\"" >> "$tmp/chunk-$b.toml"
        full_out+="chunk-$b|$("$bin" reacher train --config "$tmp/chunk-$b.toml" --out "$tmp/chunk-$b" --quiet | tail -1)"$'\n'
    done
fi

mkdir -p bench/results
python3 - "$check_out" "$full_out" "${rows[@]}" > bench/results/train-speed.md <<'PY'
import json, re, statistics, sys
check, full, rows = sys.argv[1], sys.argv[2], [r.split("|") for r in sys.argv[3:]]
rows = [[json.loads(x) for x in r] for r in rows]
print("SF-DQN gradient updates per second, one thread, `configs/reacher.toml` (batch 32, trunk 64-64,")
print("4 policies × 9 actions × 12 features, all four policies trained: task 3), measured by")
print("`bench/train_speed.sh`. sf-train: `sf-train reacher speed` (a replay buffer of 20 000 random-action")
print("transitions, 200 untimed updates, then the timed ones). PyTorch: `bench/torch_sfdqn.py --bench`,")
print(f"{rows[0][2]['backend']}, `torch.set_num_threads(1)`, the same network, loss and Adam.")
print("The machine is shared with other jobs: *wall* rates are what a run sees, *CPU* rates count only the")
print("time the thread was on a core. Ratios are within each round.\n")
print("| round | fast updates/s wall (CPU) | candle | torch | fast / torch wall (CPU) | fast / candle wall (CPU) |")
print("|---:|---:|---:|---:|---:|---:|")
rt, rc, rtc, rcc = [], [], [], []
for i, (f, c, t) in enumerate(rows, 1):
    rt.append(f["updates_per_s"] / t["updates_per_s"])
    rc.append(f["updates_per_s"] / c["updates_per_s"])
    rtc.append(f["updates_per_cpu_s"] / t["updates_per_cpu_s"])
    rcc.append(f["updates_per_cpu_s"] / c["updates_per_cpu_s"])
    cell = lambda x: f"{x['updates_per_s']:,.0f} ({x['updates_per_cpu_s']:,.0f})"
    print(f"| {i} | {cell(f)} | {cell(c)} | {cell(t)} | {rt[-1]:.1f}× ({rtc[-1]:.1f}×) | {rc[-1]:.1f}× ({rcc[-1]:.1f}×) |")
med = lambda xs: statistics.median(xs)
print(f"\n**Median: fast {med([r[0]['updates_per_s'] for r in rows]):,.0f} updates/s wall "
      f"({med([r[0]['updates_per_cpu_s'] for r in rows]):,.0f} per CPU second); "
      f"{med(rt):.1f}× the PyTorch twin** (range {min(rt):.1f}–{max(rt):.1f}×; by CPU time "
      f"{med(rtc):.1f}×, range {min(rtc):.1f}–{max(rtc):.1f}×), "
      f"{med(rc):.1f}× candle (by CPU time {med(rcc):.1f}×).\n")
print("Equivalence, checked before timing (`sf-train reacher speed --record` after 200 updates, then")
print("`torch_sfdqn.py --check`: the same weights, target weights, Adam moments and minibatch in float32")
print("torch; limit 1e-5):\n")
print("```text")
print(check.strip())
print("```\n")
if full.strip():
    print("Whole runs (`sf-train reacher train` / `dqn`, one thread, evaluation and checkpoints included):\n")
    print("| run | env steps | updates | seconds | env steps/s | updates/s |")
    print("|---|---:|---:|---:|---:|---:|")
    names = {"sfdqn-full": "SF-DQN, one seed of configs/reacher.toml, fast",
             "dqn-full": "DQN baseline (target 0, 100k steps), fast",
             "chunk-fast": "SF-DQN 40k-step chunk (10k per task), fast",
             "chunk-candle": "SF-DQN 40k-step chunk (10k per task), candle"}
    for line in full.strip().splitlines():
        name, text = line.split("|", 1)
        m = re.search(r"trained (\d+) steps, (\d+) updates in (\d+) s \((\d+) env steps/s, (\d+) updates/s\)", text)
        if m:
            s, u, secs, sps, ups = m.groups()
            print(f"| {names.get(name, name)} | {int(s):,} | {int(u):,} | {secs} | {int(sps):,} | {int(ups):,} |")
        else:
            print(f"| {names.get(name, name)} | {text} | | | | |")
PY
cat bench/results/train-speed.md
