"""What seeded LaCAM restarts buy: the first LaCAM plan against the cheapest of k seeded ones, on random mazes.

LaCAM's first plan is a depth-first path through the configuration graph; in crowded mazes it detours (makespans
of hundreds of steps where an episode has 128). ``planner=lacam_restarts`` of ``demos`` keeps the cheapest of
:data:`~mapf_torchrl.planners.LACAM_RESTARTS` plans, one per PIBT seed
(:func:`~mapf_torchrl.planners.solve_lacam_restarts`). This plans ``--instances`` training mazes per agent count
(those ``demos env=maze`` draws: ``conf/env/maze.yaml``'s stream, ``split=train``) with seeds ``0 … k - 1`` and
reports, for k = 1 and each ``--restarts``, the mean SOC and makespan relative to the first plan's, the share of
plans within the env's ``max_steps``, and the planner seconds per instance::

    python benchmarks/lacam_restarts.py --agents 16 32 48 --instances 24 --out benchmarks/results/lacam_restarts.json

Prints a markdown table and writes ``--out`` atomically (``benchmarks/tables.py`` renders it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[16, 32, 48])
    parser.add_argument("--instances", type=int, default=24, help="training mazes per agent count")
    parser.add_argument("--restarts", type=int, nargs="+", default=[4, 16], help="k: the seeded plans kept from")
    parser.add_argument("--time-limit", type=float, default=2.0, help="seconds for each LaCAM search")
    parser.add_argument("--seed", type=int, default=7, help="which mazes are drawn")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if min(args.restarts) < 1 or args.instances < 1 or min(args.agents) < 1:
        sys.exit("error: --restarts, --instances and --agents must be at least 1")

    import time
    import warnings

    import numpy as np
    import torch

    from mapf_torchrl import builders as B
    from mapf_torchrl.cli import compose_config
    from mapf_torchrl.demos import draw_instances
    from mapf_torchrl.planners import solve_suboptimal
    from mapf_torchrl.utils import provenance, write_json_atomic

    rows, most = [], max(args.restarts)
    for n in args.agents:
        env = compose_config("experiment=random_mixed", "env=maze", f"env.num_agents={n}", "out=unused",
                             config_name="demos").env
        generator = torch.Generator().manual_seed(args.seed)
        instances = draw_instances(B.make_source(env, "train"), args.instances, generator)
        soc, makespan, seconds = (np.full((args.instances, most), np.nan) for _ in range(3))
        for i in range(args.instances):
            for s in range(most):
                start = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    plan = solve_suboptimal(instances[i].grid, instances[i].starts, instances[i].goals, "lacam",
                                            args.time_limit, seed=s)
                seconds[i, s] = time.perf_counter() - start
                if plan.solved:
                    soc[i, s], makespan[i, s] = plan.sum_of_costs, plan.makespan
        solved = ~np.isnan(soc[:, 0])
        for k in [1, *args.restarts]:
            best = np.nanargmin(np.where(np.isnan(soc[:, :k]), np.inf, soc[:, :k]), axis=1)
            pick = np.arange(args.instances)
            rows.append({"agents": n, "restarts": k, "instances": args.instances, "first_solved": int(solved.sum()),
                         "soc_vs_first": float(np.mean(soc[pick, best][solved] / soc[solved, 0])),
                         "makespan_vs_first": float(np.mean(makespan[pick, best][solved] / makespan[solved, 0])),
                         "within_max_steps": float(np.mean(makespan[pick, best] <= env.max_steps)),
                         "seconds": float(seconds[:, :k].sum(axis=1).mean())})
    print("| agents | restarts | SOC / first plan's | makespan / first's | within max steps | s per instance |\n"
          "|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['agents']} | {r['restarts']} | {r['soc_vs_first']:.3f} | {r['makespan_vs_first']:.3f} | "
              f"{r['within_max_steps']:.3f} | {r['seconds']:.2f} |")
    out = args.out or Path(__file__).parent / "results" / "lacam_restarts.json"
    settings = {**{k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
                "max_steps": int(env.max_steps)}
    write_json_atomic(out, {**provenance(), "args": settings, "rows": rows})


if __name__ == "__main__":
    main()
