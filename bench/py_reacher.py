#!/usr/bin/env python3
"""Reacher steps/s from Python: sf_gpi's Gymnasium environments against Gymnasium's MuJoCo
Reacher-v5, single-thread, measured in the same run.

Each round times, one after the other, the same loop of 20 000 random steps (resetting on
truncation) through `gymnasium.make` with its default wrappers, as a user gets them:
Reacher-v5; sf_gpi/ReacherContinuous-v0 (the same action box); sf_gpi/Reacher-v0 (9 discrete
actions); and sf_gpi's vector environment, 64 reachers per Rust call (steps counted per
environment). The VM's speed drifts over minutes, so ratios are taken within each round and the
median over rounds is reported. Writes bench/results/py-reacher-steps.md and .json.

Usage: python3 bench/py_reacher.py [ROUNDS]   (needs sf_gpi, gymnasium and mujoco installed)
"""
import json
import os
import pathlib
import statistics
import sys
import time

for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import sf_gpi  # noqa: E402,F401

STEPS = 20_000
VEC = 64


def single(env_id, actions):
    env = gym.make(env_id)
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions) / (time.perf_counter() - t)


def vector(actions):
    env = gym.make_vec("sf_gpi/Reacher-v0", num_envs=VEC, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)  # next-step autoreset inside
    return actions.size / (time.perf_counter() - t)


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    rng = np.random.default_rng(0)
    box = rng.uniform(-1, 1, size=(STEPS, 2)).astype(np.float32)
    discrete = rng.integers(0, 9, size=STEPS)
    batched = rng.integers(0, 9, size=(STEPS // VEC * 4, VEC))
    rows = []
    for _ in range(rounds):
        r = {
            "mujoco": single("Reacher-v5", box),
            "continuous": single("sf_gpi/ReacherContinuous-v0", box),
            "discrete": single("sf_gpi/Reacher-v0", discrete),
            "vector64": vector(batched),
        }
        rows.append(r)
        print(json.dumps(r), file=sys.stderr)
    keys = ["continuous", "discrete", "vector64"]
    ratio = {k: statistics.median(r[k] / r["mujoco"] for r in rows) for k in keys}
    out = pathlib.Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "py-reacher-steps.json").write_text(json.dumps({"rounds": rows, "median_ratio": ratio}, indent=1) + "\n")
    lines = [
        "Reacher steps/s from Python through `gymnasium.make` (default wrappers), single thread,",
        f"{STEPS} random steps per run, {rounds} interleaved rounds (`python3 bench/py_reacher.py`).",
        "Gymnasium's MuJoCo Reacher-v5 against sf_gpi's reacher (rapier2d, stepped in Rust); the",
        f"vector row steps {VEC} reachers per call and counts environment steps.\n",
        "| round | MuJoCo Reacher-v5 | sf_gpi continuous | sf_gpi discrete | sf_gpi vector ×64 |",
        "|---:|---:|---:|---:|---:|",
    ]
    for i, r in enumerate(rows, 1):
        lines.append(f"| {i} | {r['mujoco']:,.0f} | {r['continuous']:,.0f} | {r['discrete']:,.0f} | {r['vector64']:,.0f} |")
    lines.append("")
    lines.append("Median ratio to MuJoCo Reacher-v5 (within each round): " + ", ".join(
        f"{k} **{ratio[k]:.2f}×**" for k in keys) + ".")
    (out / "py-reacher-steps.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
