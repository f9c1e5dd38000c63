"""Export a training run's playing part (actor weights, config, counters, curve) as a shippable model.

The package ships one such export as ``policy=pretrained`` (``mapf_torchrl/data/pretrained``)::

    python benchmarks/export_model.py benchmarks/results/pogema/runs/iql-bc-mixed mapf_torchrl/data/pretrained

``--results`` also copies the run's ``eval.json`` and ``learning_curve.png``: what ``tables.py`` reads of a run
committed under ``benchmarks/results/pogema/runs``. It refuses a joint network (a ``dqn`` run plays one map size
and agent count only) and a model over ``--max-mb`` (5 MB: the issue's bound on what the package carries). Its
MODEL.md is written by hand. ``--set model.max_neighbours=4`` exports the same weights to play with another value of
an option that changes no weight (``runs.PLAY_OPTIONS``), recorded in the export's ``exported_from.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--max-mb", type=float, default=5.0)
    parser.add_argument("--results", action="store_true", help="also copy the run's eval.json and learning curve")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="play the weights with this option changed (runs.PLAY_OPTIONS); repeatable")
    args = parser.parse_args()
    from mapf_torchrl.runs import export_run, load_run, parse_play_options

    try:
        run = load_run(args.run_dir)
        if run.algo.action_mode != "factored":
            raise ValueError(f"{args.run_dir} is algo={run.cfg.algo.name}, a joint network tied to its map size")
        weights = sum(t.numel() * t.element_size() for t in run.checkpoint["actor"].values()) / 1e6
        if weights > args.max_mb:
            raise ValueError(f"its weights are {weights:.2f} MB, over --max-mb {args.max_mb}")
        path = export_run(args.run_dir, args.out_dir, with_results=args.results, play=parse_play_options(args.set))
    except ValueError as e:
        sys.exit(f"error: {e}")
    mb = path.stat().st_size / 1e6
    print(f"{run.cfg.algo.name} {run.cfg.observation.name}/{run.cfg.model.name}, "
          f"{run.checkpoint['counters']['frames']} frames: {mb:.2f} MB -> {path}")


if __name__ == "__main__":
    main()
