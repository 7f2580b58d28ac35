"""Merges `sf-train reacher results` outputs of disjoint seeds into one file of the same shape,
for adding seeds to a finished experiment (each seed is normalized by its own DQN runs, so its
rows do not depend on the other seeds). Mean and std are recomputed as `reacher results` does
(the std over per-seed means, n − 1 in the denominator).
Usage: python3 bench/merge_results.py OUT.json IN.json IN.json...
e.g.   python3 bench/merge_results.py results/dueling-5seeds/reacher-transfer.json \
           results/dueling/reacher-transfer.json results/probes/dueling-s34/reacher-transfer.json"""
import json
import os
import statistics
import sys

if len(sys.argv) < 4:
    sys.exit(__doc__)
out, inputs = sys.argv[1], [json.load(open(p)) for p in sys.argv[2:]]
episodes = {d["episodes"] for d in inputs}
if len(episodes) != 1:
    sys.exit(f"the inputs were evaluated with different episode counts: {sorted(episodes)}")
# Files written before `reacher results --epsilon` existed lack the key: each run's own ε.
epsilons = {d.get("epsilon_override") for d in inputs}
if len(epsilons) != 1:
    sys.exit(f"the inputs were evaluated with different ε overrides: {sorted(map(str, epsilons))}")
seen = set()
for path, d in zip(sys.argv[2:], inputs):
    seeds = {r["seed"] for r in d["rows"]}
    if seeds & seen:
        sys.exit(f"{path} repeats seed(s) {sorted(seeds & seen)}")
    seen |= seeds
merged = {
    "episodes": episodes.pop(),
    "epsilon_override": epsilons.pop(),
    "rows": sorted((r for d in inputs for r in d["rows"]), key=lambda r: (r["seed"], r["target"])),
    "per_seed_mean": sorted(p for d in inputs for p in d["per_seed_mean"]),
    "sfdqn_wall_seconds": [w for d in inputs for w in d["sfdqn_wall_seconds"]],
}
means = [m for _, m in merged["per_seed_mean"]]
merged["mean"] = statistics.mean(means)
merged["std"] = statistics.stdev(means) if len(means) > 1 else 0.0
os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
json.dump(merged, open(out, "w"), indent=2)
print(f"{len(means)} seeds: {merged['mean']:.3f} ± {merged['std']:.3f} "
      f"({', '.join(f'{s}: {m:.3f}' for s, m in merged['per_seed_mean'])})")
