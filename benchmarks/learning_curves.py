"""Learning curves of several runs in one figure: greedy success against frames and against wall time.

Reads each run's evaluation points (the ``curve`` of its checkpoint, through ``runs.load_run``), so a run
that pretrained on demonstrations starts its curve at frame 0 after the wall time its cloning took::

    python benchmarks/learning_curves.py benchmarks/results/pogema/runs/iql-{comm2,comm0,bc,dqfd}-mixed \\
        --out benchmarks/figures/learning_from_planners.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from matplotlib.figure import Figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--title", default="held-out instances of each run's own env, greedy policy")
    args = parser.parse_args()
    from mapf_torchrl.plots import save_figure
    from mapf_torchrl.runs import load_run

    try:
        runs = [load_run(r) for r in args.runs]
    except ValueError as e:
        sys.exit(f"error: {e}")
    fig = Figure(figsize=(11, 4))
    by_frames, by_wall = fig.subplots(1, 2, sharey=True)
    for run in runs:
        curve = run.checkpoint["curve"]
        demos = " + BC" if run.cfg.pretrain.name != "none" else ""
        label = f"{run.cfg.algo.name} {run.run_dir.name}{demos}"
        success = [p["success_rate"] for p in curve]
        by_frames.plot([p["frames"] for p in curve], success, marker="o", label=label)
        by_wall.plot([p["wall_time_s"] / 60 for p in curve], success, marker="o", label=label)
    by_frames.set(xlabel="environment frames", ylabel="greedy success rate", ylim=(-0.02, 1.02))
    by_wall.set(xlabel="wall time (min), cloning included")
    for ax in (by_frames, by_wall):
        ax.grid(alpha=0.3)
    by_wall.legend(fontsize=8, loc="lower right")
    fig.suptitle(args.title)
    fig.tight_layout()
    save_figure(fig, args.out)
    print(f"{len(runs)} runs -> {args.out}")


if __name__ == "__main__":
    main()
