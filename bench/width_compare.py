"""Compares two `sf-train reacher results` outputs seed by seed (issue 5's width question).
Usage: python3 bench/width_compare.py results/reacher-transfer.json results/width-256/reacher-transfer.json"""
import json
import statistics
import sys

a, b = (json.load(open(p)) for p in sys.argv[1:3])
seeds = sorted({r["seed"] for r in b["rows"]})
print("| seed | 64-64 GPI return | 256-256 GPI return | 64-64 normalized | 256-256 normalized |")
print("|---:|---:|---:|---:|---:|")
gains = []
for s in seeds:
    ra = [r for r in a["rows"] if r["seed"] == s]
    rb = [r for r in b["rows"] if r["seed"] == s]
    ga, gb = (statistics.mean(r["gpi"] for r in rs) for rs in (ra, rb))
    na, nb = (statistics.mean(r["normalized_gpi"] for r in rs) for rs in (ra, rb))
    gains.append(nb - na)
    print(f"| {s} | {ga:.2f} | {gb:.2f} | {na:.3f} | {nb:.3f} |")
print(f"\nNormalized gain of 256-256 over 64-64, same seeds: {statistics.mean(gains):+.3f} "
      f"(per seed {', '.join(f'{g:+.3f}' for g in gains)}).")
