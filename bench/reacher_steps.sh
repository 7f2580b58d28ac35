#!/usr/bin/env bash
# Reacher env steps/s against Gymnasium's MuJoCo Reacher-v5, both single-thread, same run.
# Usage: bench/reacher_steps.sh   (installs gymnasium + mujoco with pip if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -c "import gymnasium, mujoco, imageio, packaging" 2>/dev/null \
    || pip install --quiet "gymnasium[mujoco]" imageio packaging
gym=$(python3 bench/gym_reacher.py)
cargo bench -p sf-train --bench reacher_env -- --noplot >/dev/null 2>&1
mkdir -p bench/results
python3 - "$gym" > bench/results/reacher-steps.md <<'PY'
import json, pathlib, sys
gym = float(sys.argv[1])
print(f"Gymnasium Reacher-v5 (MuJoCo, dt 0.01 × frame-skip 2): {gym:,.0f} steps/s\n")
print("| sf-train reacher | ns/step (median) | steps/s | vs Gymnasium |")
print("|---|---:|---:|---:|")
for s in (1, 2, 4):
    est = json.loads(pathlib.Path(f"target/criterion/reacher_step_substeps_{s}/new/estimates.json").read_text())
    ns = est["median"]["point_estimate"]
    tag = " (default, as Gymnasium)" if s == 2 else ""
    print(f"| {s} × {0.02/s:.3f} s substeps{tag} | {ns:.0f} | {1e9/ns:,.0f} | {1e9/ns/gym:.1f}× |")
PY
cat bench/results/reacher-steps.md
