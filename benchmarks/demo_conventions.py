"""Who waits in a planner's demonstrations: is there a yielding rule a deterministic clone could learn?

A greedy per-agent clone sees its own view and the others' positions and cost-to-go, nothing that tells two
symmetric agents apart unless the demonstrations carry a convention (the lower index goes first, the agent with
further to go goes first, ...). For every demonstration step where an agent not on its goal waits
(expert action ``stay``) next to another agent (Manhattan distance at most ``--radius``; the nearest, the lowest
index among equals), this counts whether that neighbour has the lower or the higher index, and whether the
waiter has more, fewer or as many steps to go (the ``observation=fov`` scalar ``log_distance``;
:func:`~mapf_torchrl.metrics.wait_conventions`)::

    python benchmarks/demo_conventions.py DEMOS_DIR [DEMOS_DIR ...] --out benchmarks/results/demo_conventions.json

Each dir's own shards only (not the DAgger bases it aggregates). Prints a markdown table and writes ``--out``
atomically (``benchmarks/tables.py`` renders it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main() -> None:
    try:
        run()
    except ValueError as e:  # a dir without a manifest, demonstrations made without observation=fov
        sys.exit(f"error: {e}")


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", type=Path, metavar="DEMOS_DIR", help="python -m mapf_torchrl.demos outputs")
    parser.add_argument("--radius", type=int, default=2, help="a neighbour within this Manhattan distance")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    from collections import Counter

    from tensordict import TensorDict

    from mapf_torchrl.demos import read_manifest
    from mapf_torchrl.envs.observations import is_local_view
    from mapf_torchrl.metrics import WAIT_COUNTS, wait_conventions
    from mapf_torchrl.utils import provenance, write_json_atomic

    rows = []
    for path in args.dirs:
        manifest = read_manifest(path, "DEMOS_DIR")
        if not is_local_view(manifest["config"]["observation"]):
            raise ValueError(f"{path} was made with observation={manifest['config']['observation']}: "
                             "its scalars carry no distance to go (make it with observation=fov)")
        counts = Counter()
        for shard in manifest["shards"]:
            if shard["transitions"]:
                td = TensorDict.load_memmap(path / shard["name"])
                scalars = td["agents", "scalars"]  # FOV_SCALARS: log_distance to go, at_goal, ...
                counts.update(wait_conventions(td["positions"], td["agents", "action"], scalars[..., 1] > 0,
                                               scalars[..., 0], args.radius))
        rows.append({"dir": path.name, "planner": manifest["planner"], "dagger": manifest["dagger"] is not None,
                     "transitions": manifest["transitions"], **counts})
    print("| dir | planner | " + " | ".join(WAIT_COUNTS) + " |\n|" + "---|" * (2 + len(WAIT_COUNTS)))
    for r in rows:
        print(f"| {r['dir']} | {r['planner']} | " + " | ".join(str(r.get(k, 0)) for k in WAIT_COUNTS) + " |")
    out = args.out or Path(__file__).parent / "results" / "demo_conventions.json"
    write_json_atomic(out, {**provenance(), "args": {"dirs": [str(d) for d in args.dirs], "radius": args.radius,
                                                     "out": str(out)}, "rows": rows})


if __name__ == "__main__":
    main()
