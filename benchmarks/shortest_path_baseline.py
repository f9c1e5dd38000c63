"""The floor every learned policy should clear: shortest-path policies without learning, judged like the trained runs.

:class:`~mapf_torchrl.evaluation.ShortestPathPolicy` moves the agents towards their goals (BFS
distances): each on its own ("independent"), or by the joint move whose outcome under the env's
conflict rules is nearest the goals ("joint"); nothing is learned. It plays the held-out instances of
``benchmarks/generalization.py`` (the ``eval`` part of the env option's stream, ``--seed``) through
:func:`~mapf_torchrl.evaluation.evaluate`, each against its CBS optimum: plain, and with every
``loop_escape`` of ``loop_break=true``::

    python benchmarks/shortest_path_baseline.py --env random_10x10 --agents 2 3 4
    python benchmarks/shortest_path_baseline.py --env movingai --agents 2 3 4

Prints a markdown table (success, SOC / optimal, makespan, collisions per episode) and writes
``--out`` (default ``benchmarks/results/shortest_path_baseline_<env>.json``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

#: (label, algo giving the action layout, loop_break, loop_escape) of each policy the table compares:
#: independent shortest paths (per-agent layout), then joint moves scored after the env's conflict rules.
VARIANTS = (("independent", "iql", False, "value"), ("independent, loop_break", "iql", True, "value"),
            ("independent, loop_break, escape distance", "iql", True, "distance"),
            ("independent, loop_break, escape handover", "iql", True, "handover"),
            ("joint", "dqn", False, "value"), ("joint, loop_break", "dqn", True, "value"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="random_10x10")
    parser.add_argument("--agents", nargs="+", type=int, default=[2, 3, 4])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=20261215, help="held-out stream seed (generalization.py's)")
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides (env.density=0.2, ...)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import torch
    from hydra import compose, initialize_config_dir

    from mapf_torchrl import builders as B
    from mapf_torchrl.cli import CONFIG_DIR
    from mapf_torchrl.evaluation import OptimumCache, ShortestPathPolicy, evaluate
    from mapf_torchrl.utils import write_text_atomic

    torch.set_num_threads(1)
    rows = []
    for n in args.agents:
        optimum, envs = None, {}
        for label, algo, loop_break, escape in VARIANTS:
            if (loop_break or algo == "dqn") and n > 5:
                continue
            if algo not in envs:
                with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
                    cfg = compose("config", overrides=[f"env={args.env}", f"env.num_agents={n}", f"algo={algo}",
                                                       *args.extra])
                envs[algo] = B.make_env(cfg, num_envs=min(250, args.episodes), seed=args.seed, split="eval")
                optimum = optimum or OptimumCache(cfg.cbs_time_limit, cfg.reference_fallback)
            env = envs[algo]
            start = time.perf_counter()
            m, _ = evaluate(ShortestPathPolicy(env), env, args.episodes, optimum, seed=args.seed,
                            loop_break=loop_break, keep_rollout=False, loop_escape=escape)
            rows.append({"agents": n, "policy": label, "seconds": time.perf_counter() - start,
                         **{k: m[k] for k in ("success_rate", "soc_ratio", "makespan", "collisions_per_episode",
                                              "optimal_solved", "episodes")}})
            print(f"n={n} {label}: success {m['success_rate']:.3f} SOC/optimal {m['soc_ratio']:.3f}", flush=True)
    print(f"\nmeasured {datetime.date.today()} | env={args.env} {' '.join(args.extra)} | held-out: "
          f"{args.episodes} episodes, seed {args.seed} | ShortestPathPolicy (no learning)\n")
    print("| agents | policy | success | SOC / optimal | makespan | collisions/ep | CBS solved |\n|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['agents']} | {r['policy']} | {r['success_rate']:.3f} | {r['soc_ratio']:.3f} | {r['makespan']:.2f} "
              f"| {r['collisions_per_episode']:.2f} | {r['optimal_solved']:.0%} |")
    out = args.out or Path(__file__).parent / "results" / f"shortest_path_baseline_{args.env}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out, json.dumps({"date": str(datetime.date.today()), "args": vars(args) | {"out": str(out)},
                                       "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
