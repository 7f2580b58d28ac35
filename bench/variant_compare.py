"""Compares two `sf-train reacher results` outputs seed by seed (issue 5's probes: width, γ,
updates per step), on the seeds both hold. Each side is normalized by its own DQN baseline.
Usage: python3 bench/variant_compare.py BASE.json VARIANT.json [BASE_LABEL VARIANT_LABEL]
e.g.   python3 bench/variant_compare.py results/probes/candle-3seeds/reacher-transfer.json \
           results/probes/width-256/reacher-transfer.json 64-64 256-256"""
import json
import statistics
import sys

a, b = (json.load(open(p)) for p in sys.argv[1:3])
la, lb = sys.argv[3:5] if len(sys.argv) >= 5 else ("base", "variant")
seeds = sorted({r["seed"] for r in a["rows"]} & {r["seed"] for r in b["rows"]})
if not seeds:
    sys.exit("no seed in common")
print(f"| seed | {la} GPI return | {lb} GPI return | {la} DQN | {lb} DQN "
      f"| {la} normalized | {lb} normalized |")
print("|---:|---:|---:|---:|---:|---:|---:|")
gains = []
for s in seeds:
    ra = [r for r in a["rows"] if r["seed"] == s]
    rb = [r for r in b["rows"] if r["seed"] == s]
    ga, gb = (statistics.mean(r["gpi"] for r in rs) for rs in (ra, rb))
    da, db = (statistics.mean(r["dqn"] for r in rs) for rs in (ra, rb))
    na, nb = (statistics.mean(r["normalized_gpi"] for r in rs) for rs in (ra, rb))
    gains.append(nb - na)
    print(f"| {s} | {ga:.2f} | {gb:.2f} | {da:.2f} | {db:.2f} | {na:.3f} | {nb:.3f} |")
print(f"\nNormalized gain of {lb} over {la}, same seeds: {statistics.mean(gains):+.3f} "
      f"(per seed {', '.join(f'{g:+.3f}' for g in gains)}).")
