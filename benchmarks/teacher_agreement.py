"""How often a demonstrations round's expert action differs from a policy's greedy action.

For a ``planner=shielded`` round whose teacher is the policy itself, the differing agent-steps are exactly where
the PIBT shield overrode the policy's first choice; after a fine-tune on the round, the same count says how many
of those corrections the clone took in::

    python benchmarks/teacher_agreement.py DEMOS_DIR RUN [RUN ...] --out benchmarks/results/teacher_agreement.json

The dir's own transitions only (not the DAgger bases it aggregates), observed as the runs see them. Prints a
markdown table and writes ``--out`` atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


BATCH = 256  #: transitions decoded and played at a time


def main() -> None:
    try:
        run()
    except ValueError as e:  # a dir without a manifest, a run that reads another observation
        sys.exit(f"error: {e}")


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demos", type=Path, metavar="DEMOS_DIR", help="a python -m mapf_torchrl.demos output")
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="run dirs (or exported models)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import torch

    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import DemoEnsemble, load_demos, read_manifest
    from mapf_torchrl.runs import load_run
    from mapf_torchrl.utils import provenance, write_json_atomic

    torch.set_num_threads(1)
    manifest = read_manifest(args.demos, "DEMOS_DIR")
    rows = []
    for path in args.runs:
        run = load_run(path, key="RUN")
        run.cfg.demos.storage = "memmap"  # read in place, a batch at a time: crowded rounds outgrow memory decoded
        buffer, _, _ = load_demos(args.demos, run.cfg)  # a ValueError where the run reads another observation
        if isinstance(buffer, DemoEnsemble):  # noqa: TRY004 (bad input: a dir of several agent counts)
            raise ValueError(f"{args.demos} holds several agent counts: count one at a time")
        actor = run.make_actor(B.make_env(run.cfg, num_envs=1))
        counts = {"agent_steps": 0, "differ": 0, "transitions_differ": 0}
        for start in range(0, manifest["transitions"], BATCH):  # its own transitions come first, its bases' after
            own = buffer[start: min(start + BATCH, manifest["transitions"])]
            with torch.no_grad():
                greedy = actor(own.clone())["agents", "action_value"].argmax(-1)
            differ = greedy != own["agents", "action"]
            counts["agent_steps"] += differ.numel()
            counts["differ"] += int(differ.sum())
            counts["transitions_differ"] += int(differ.any(-1).sum())
        rows.append({"run": path.name, "transitions": manifest["transitions"], **counts})
    print("| run | transitions | agent-steps | differing agent-steps | transitions with one |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['run']} | {r['transitions']} | {r['agent_steps']} | {r['differ']} "
              f"({r['differ'] / r['agent_steps']:.2%}) | {r['transitions_differ']} "
              f"({r['transitions_differ'] / r['transitions']:.2%}) |")
    out = args.out or Path(__file__).parent / "results" / "teacher_agreement.json"
    write_json_atomic(out, {**provenance(), "args": {"demos": str(args.demos), "runs": [str(r) for r in args.runs],
                                                     "out": str(out)}, "planner": manifest["planner"], "rows": rows})


if __name__ == "__main__":
    main()
