#!/usr/bin/env bash
# Reacher env steps/s against Gymnasium's MuJoCo Reacher-v5, both single-thread, same run.
# This VM drifts by ±30 % over minutes, so the default step is measured in ROUNDS interleaved
# rounds (Gymnasium, then criterion), and the ratio is taken within each round.
# Usage: bench/reacher_steps.sh [ROUNDS]   (installs gymnasium + mujoco with pip if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-5}
python3 -c "import gymnasium, mujoco, imageio, packaging" 2>/dev/null \
    || pip install --quiet "gymnasium[mujoco]" imageio packaging
cargo bench -p sf-train --bench reacher_env --no-run >/dev/null 2>&1
crit() { cargo bench -p sf-train --bench reacher_env -- --noplot --warm-up-time 2 --measurement-time 5 "$@" >/dev/null 2>&1; }
median_ns() { python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['median']['point_estimate'])" \
    "target/criterion/$1/new/estimates.json"; }
pairs=()
for r in $(seq "$rounds"); do
    gym=$(python3 bench/gym_reacher.py)
    crit reacher_step_substeps_2
    pairs+=("$gym|$(median_ns reacher_step_substeps_2)")
done
crit reacher_step_substeps_1
crit reacher_step_substeps_4
crit reacher_reset
extra="$(median_ns reacher_step_substeps_1) $(median_ns reacher_step_substeps_4) $(median_ns reacher_reset)"
mkdir -p bench/results
python3 - "$extra" "${pairs[@]}" > bench/results/reacher-steps.md <<'PY'
import json, statistics, sys
ns1, ns4, reset = map(float, sys.argv[1].split())
rounds = [(json.loads(p.split("|")[0]), float(p.split("|")[1])) for p in sys.argv[2:]]
print("Gymnasium Reacher-v5 (MuJoCo, dt 0.01 × frame-skip 2): median of 7 runs of 20 000 random")
print("steps per round. sf-train: criterion median, release profile (thin LTO, codegen-units 1),")
print("mimalloc as in the binary. Default step: 2 × 0.010 s substeps, as Gymnasium.\n")
print("| round | Gymnasium steps/s | sf-train ns/step | sf-train steps/s | ratio |")
print("|---:|---:|---:|---:|---:|")
ratios = []
for i, (g, ns) in enumerate(rounds, 1):
    ratios.append(1e9 / ns / g["median"])
    print(f"| {i} | {g['median']:,.0f} | {ns:.0f} | {1e9/ns:,.0f} | {ratios[-1]:.1f}× |")
med = statistics.median(ratios)
print(f"\n**Median ratio {med:.1f}×** (range {min(ratios):.1f}–{max(ratios):.1f}× over {len(ratios)} rounds).\n")
gym = statistics.median(g["median"] for g, _ in rounds)
print(f"Other substep counts, against the median Gymnasium rate {gym:,.0f} steps/s:")
print(f"1 × 0.020 s: {ns1:.0f} ns/step, {1e9/ns1/gym:.1f}×; 4 × 0.005 s: {ns4:.0f} ns/step, {1e9/ns4/gym:.1f}×.")
print(f"A reset (new arm, seeded initial state) costs {reset:.0f} ns, once per 100-step episode.")
PY
cat bench/results/reacher-steps.md
