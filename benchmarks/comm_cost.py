"""Policy cost per env step against n: the fov views, CommQNet's forward and the PIBT shield, on one thread.

For each agent count a random map (density 0.1, about 4 free cells per agent), batch 1, no grad::

    python benchmarks/comm_cost.py                    # n = 8, 64, 256
    python benchmarks/comm_cost.py --agents 8 32 --reps 50
    python benchmarks/comm_cost.py --json benchmarks/results/comm_cost.json   # RESULTS.md's table
    python benchmarks/comm_cost.py --runs pretrained RUN_DIR    # trained runs' own networks instead

Prints a markdown table of CPU milliseconds (``time.process_time``, so other processes on a busy
machine inflate it less than wall time) per call.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import torch

from mapf_torchrl.comm import CommEnsemble, CommQNet
from mapf_torchrl.envs.grid import bfs_distances
from mapf_torchrl.envs.observations import FovObservation
from mapf_torchrl.shield import pibt_actions


def cpu_ms(f, reps: int) -> float:
    f()
    start = time.process_time()
    for _ in range(reps):
        f()
    return (time.process_time() - start) / reps * 1e3


def run_nets(runs, radius: int) -> dict[str, CommQNet | CommEnsemble]:
    """The trained :class:`CommQNet` (or :class:`CommEnsemble`) of each run (``pretrained`` or a run dir), by the
    run's directory name.

    Raises:
        ValueError: a run that does not load, is not ``observation=fov model=comm``, or reads another view radius
            than ``radius`` (the views timed are ``fov``'s at ``radius``).
    """
    from mapf_torchrl.runs import load_run, policy_dir

    nets = {}
    for name in runs:
        run = load_run(policy_dir(name), key="--runs")
        kind = (run.cfg.observation.name, run.cfg.model.name, run.cfg.env.fov_radius)
        if kind != ("fov", "comm", radius):
            raise ValueError(f"--runs {name}: observation={kind[0]} model={kind[1]} env.fov_radius={kind[2]}; "
                             f"this script times observation=fov model=comm at --radius {radius}")
        nets[Path(name).name] = next(m for m in run.actor.modules() if isinstance(m, (CommEnsemble, CommQNet))).eval()
    return nets


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", type=int, nargs="+", default=[8, 64, 256])
    p.add_argument("--reps", type=int, default=20)
    p.add_argument("--radius", type=int, default=5)
    p.add_argument("--runs", nargs="+", metavar="RUN", help="time these runs' networks (a run dir, or "
                   "pretrained) instead of three untrained ones")
    p.add_argument("--json", metavar="OUT", help="also write the rows to this JSON file (atomically)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    try:
        nets = run_nets(args.runs, args.radius) if args.runs else {
            f"comm rounds={r}, conv={c}": CommQNet(comm_rounds=r, comm_radius=args.radius, conv_channels=c,
                                                   view_shape=(8, 2 * args.radius + 1, 2 * args.radius + 1)).eval()
            for r, c in ((0, 32), (2, 32), (2, 16))}
    except ValueError as e:  # no such run, a joint run, another radius
        raise SystemExit(f"error: {e}") from None
    load = os.getloadavg()  # CPU time, but other jobs still slow the caches: the table says how loaded they were
    print("| n | map | fov views | " + " | ".join(nets) + " | PIBT shield |")
    print("|---" * (4 + len(nets)) + "|")
    rows = []
    for n in args.agents:
        side = max(8, math.ceil(math.sqrt(4 * n / 0.9)))
        blocked = torch.rand(1, side, side) < 0.1
        free = (~blocked).flatten(1).nonzero()[:, 1]
        cells = free[torch.randperm(len(free))[:2 * n]]
        starts, goals = torch.stack([cells // side, cells % side], -1).reshape(1, 2, n, 2).unbind(1)
        dist = bfs_distances(blocked, goals).reshape(1, n, -1).float()
        fov = FovObservation(args.radius)
        view, scalars = fov.views(blocked, dist, goals, starts, starts)
        views_ms = cpu_ms(lambda: fov.views(blocked, dist, goals, starts, starts), args.reps)
        row = [str(n), f"{side}×{side}", f"{views_ms:.2f}"]
        with torch.no_grad():
            row += [f"{cpu_ms(lambda: net(view, scalars, starts), args.reps):.2f}" for net in nets.values()]
        q = torch.randn(1, n, 5)
        row.append(f"{cpu_ms(lambda: pibt_actions(q, starts, blocked), args.reps):.2f}")
        print("| " + " | ".join(row) + " |", flush=True)
        rows.append({"agents": n, "map": f"{side}x{side}", "views_ms": float(row[2]),
                     "nets_ms": dict(zip(nets, map(float, row[3:-1]))), "pibt_ms": float(row[-1])})
    if args.json:
        from mapf_torchrl.utils import provenance, write_json_atomic

        parameters = {k: sum(p.numel() for p in net.parameters()) for k, net in nets.items()}
        write_json_atomic(args.json, {**provenance(), "load_average_at_start": load, "radius": args.radius,
                                      "reps": args.reps, "parameters": parameters, "rows": rows,
                                      "classes": {k: type(net).__name__ for k, net in nets.items()}})


if __name__ == "__main__":
    main()
