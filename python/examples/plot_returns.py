#!/usr/bin/env python3
"""The learning curve of torch_sfdqn.py (its OUT/returns.json) as a PNG, with Matplotlib:
the greedy GPI return on each training task while it is trained, one line per task, and the
int8 blob's return on the test tasks from OUT/summary.json beside PyTorch's.

    python3 python/examples/plot_returns.py runs/torch docs/img/python-returns.png
"""
import json
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    run, png = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    curve = json.loads((run / "returns.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.4), gridspec_kw={"width_ratios": [3, 1]})
    for task in sorted({p["task"] for p in curve}):
        pts = [p for p in curve if p["task"] == task]
        ax.plot([p["step"] for p in pts], [p["return"] for p in pts], marker=".", label=f"training target {task}")
    ax.set_xlabel("environment steps (all tasks)")
    ax.set_ylabel("greedy GPI return (100 steps)")
    ax.set_title("SF-DQN in PyTorch on sf_gpi/Reacher-v0")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    vals = [summary["return_f32"], summary["return_int8"]]
    bx.bar(["f32\n(PyTorch weights)", "int8 blob\n(sf-infer)"], vals, color=["tab:blue", "tab:orange"])
    for i, v in enumerate(vals):
        bx.text(i, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
    bx.set_title(f"8 test tasks, ratio {summary['return_ratio']:.4f}", fontsize=9)
    bx.set_ylim(0, max(vals) * 1.15)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
