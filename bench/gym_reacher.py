"""Gymnasium MuJoCo Reacher-v5 single-thread steps/s: the baseline of bench/reacher_steps.sh.

Random actions, resets on truncation, 7 runs of 20 000 steps (the wrappers that gymnasium.make
adds are included, as a user gets them). Prints {"median": ..., "best": ...} in steps/s: the
median is what the ratio uses, the same statistic criterion reports for sf-train."""
import json
import statistics
import time

import gymnasium as gym
import numpy as np

env = gym.make("Reacher-v5")
env.reset(seed=0)
actions = np.random.default_rng(0).uniform(-1, 1, size=(20_000, 2)).astype(np.float32)
runs = []
for _ in range(7):
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    runs.append(len(actions) / (time.perf_counter() - t))
print(json.dumps({"median": statistics.median(runs), "best": max(runs)}))
