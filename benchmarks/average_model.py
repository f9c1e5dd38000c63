"""Average the weights of per-agent runs into one network (a uniform model soup), to play like any run.

Two seeds of one fine-tuning step (the same ``init=``, the same demonstrations) differ on POGEMA by as much as two
steps of the chain do (RESULTS.md, "A fourth round from small6ip's states"); their mean is one network at the same
cost per step::

    python benchmarks/average_model.py benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed \\
        benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed-s1 \\
        --out benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed-avg2

With ``--ensemble`` it keeps every network and plays the mean of their Q-values instead (``model.ensemble``: a
Q-ensemble, one forward per run a step; the runs need no common start).

The output loads as ``policy=<out>`` in ``evaluate`` and ``benchmark`` and in ``per_agent_eval.py``; its
``averaged_from.json`` names the runs and what was averaged.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run directories with the same network")
    parser.add_argument("--out", type=Path, required=True, help="directory for the averaged network")
    parser.add_argument("--ensemble", action="store_true", help="average the Q-values, not the weights")
    args = parser.parse_args(argv)
    from mapf_torchrl.runs import average_runs, ensemble_runs

    try:
        path = (ensemble_runs if args.ensemble else average_runs)(args.runs, args.out)
    except ValueError as e:
        sys.exit(f"error: {e}")
    what = "Q-values" if args.ensemble else "weights"
    print(f"mean {what} of {len(args.runs)} runs: {path.stat().st_size / 1e6:.2f} MB -> {path}")


if __name__ == "__main__":
    main()
