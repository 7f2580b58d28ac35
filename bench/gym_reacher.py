"""Gymnasium MuJoCo Reacher-v5 single-thread steps/s: the baseline of bench/reacher_steps.sh.

Random actions, resets on truncation, best of 3 runs of 20 000 steps (the wrappers that
gymnasium.make adds are included, as a user gets them)."""
import time

import gymnasium as gym
import numpy as np

env = gym.make("Reacher-v5")
env.reset(seed=0)
actions = np.random.default_rng(0).uniform(-1, 1, size=(20_000, 2)).astype(np.float32)
best = 0.0
for _ in range(3):
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    best = max(best, len(actions) / (time.perf_counter() - t))
print(f"{best:.1f}")
