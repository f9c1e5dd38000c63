"""The floor every learned policy should clear: shortest-path policies without learning, judged like the trained runs.

:class:`~mapf_torchrl.policies.ShortestPathPolicy` moves the agents towards their goals (BFS
distances): each on its own ("independent"), or by the joint move whose outcome under the env's
conflict rules is nearest the goals ("joint"); nothing is learned. It plays the held-out instances of
``benchmarks/generalization.py`` (the ``eval`` part of the env option's stream, ``--seed``) through
:func:`~mapf_torchrl.evaluation.evaluate`, each against its CBS optimum: plain, and with every
``loop_escape`` of ``loop_break=true``. ``--tie-break RUN_DIR`` adds the joint rule with a trained
run's Q-values breaking its ties (on that run's env and agent count), and as the control three
seeded draws of random ties: what the learnt values add::

    python benchmarks/shortest_path_baseline.py --env random_10x10 --agents 2 3 4
    python benchmarks/shortest_path_baseline.py --env movingai --agents 2 3 4
    python benchmarks/shortest_path_baseline.py --agents --tie-break \
        benchmarks/results/generalization/random_10x10_iql_n3_seed0

Prints a markdown table (success, SOC / optimal, makespan, collisions per episode) and writes
``--out`` (default ``benchmarks/results/shortest_path_baseline_<env>.json``, which ``benchmarks/tables.py``
turns into the README's table; ``…_<env>_tie_break.json`` with ``--tie-break``).
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

#: (label, algo giving the action layout, loop_break, loop_escape) of each policy the table compares:
#: independent shortest paths (per-agent layout), then joint moves scored after the env's conflict rules.
VARIANTS = (("independent", "iql", False, "value"), ("independent, loop_break", "iql", True, "value"),
            ("independent, loop_break, escape distance", "iql", True, "distance"),
            ("independent, loop_break, escape handover", "iql", True, "handover"),
            ("joint", "dqn", False, "value"), ("joint, loop_break", "dqn", True, "value"))


def main() -> None:
    try:
        run()
    except ValueError as e:  # a bad argument (a run dir without a checkpoint, > 5 agents for the joint rule)
        sys.exit(f"error: {e}")


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="random_10x10")
    parser.add_argument("--agents", nargs="*", type=int, default=[2, 3, 4])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=20261215, help="held-out stream seed (generalization.py's)")
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides (env.density=0.2, ...)")
    parser.add_argument("--tie-break", nargs="*", type=Path, default=[], metavar="RUN_DIR",
                        help="trained runs whose Q-values break the joint rule's ties (on their own env and n)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import torch

    from mapf_torchrl import builders as B
    from mapf_torchrl.cli import compose_config
    from mapf_torchrl.evaluation import OptimumCache, evaluate
    from mapf_torchrl.planners import default_cache_dir
    from mapf_torchrl.policies import JOINT_VALUE_KEY, ShortestPathPolicy
    from mapf_torchrl.runs import load_run
    from mapf_torchrl.utils import provenance, write_json_atomic

    torch.set_num_threads(1)
    rows, optimum = [], OptimumCache(cache_dir=default_cache_dir())  # the plan cache: a rerun plans nothing

    def measure(n: int, label: str, policy, env, loop_break: bool, escape: str = "value") -> None:
        start = time.perf_counter()
        m, _ = evaluate(policy, env, args.episodes, optimum, seed=args.seed, loop_break=loop_break,
                        keep_rollout=False, loop_escape=escape)
        rows.append({"agents": n, "policy": label, "seconds": time.perf_counter() - start,
                     **{k: m[k] for k in ("success_rate", "soc_ratio", "makespan", "collisions_per_episode",
                                          "optimal_solved", "episodes")}})
        print(f"n={n} {label}: success {m['success_rate']:.3f} SOC/optimal {m['soc_ratio']:.3f}", flush=True)

    for n in args.agents:
        envs = {}
        for label, algo, loop_break, escape in VARIANTS:
            if (loop_break or algo == "dqn") and n > 5:
                continue
            if algo not in envs:
                cfg = compose_config(f"env={args.env}", f"env.num_agents={n}", f"algo={algo}", *args.extra)
                envs[algo] = B.make_env(cfg, num_envs=min(250, args.episodes), seed=args.seed, split="eval")
            measure(n, label, ShortestPathPolicy(envs[algo]), envs[algo], loop_break, escape)

    class RandomValues(torch.nn.Module):
        """The control for ``--tie-break``: random joint-action values (seeded), ties broken by chance."""

        def __init__(self, seed: int):
            super().__init__()
            self.gen = torch.Generator().manual_seed(seed)

        def forward(self, td):
            td[JOINT_VALUE_KEY] = torch.rand(td.batch_size[0], 5 ** td["positions"].shape[-2], generator=self.gen)
            return td

    controls = set()
    for run in args.tie_break:
        trained = load_run(run, key="--tie-break")
        cfg = trained.cfg
        env = trained.make_env(num_envs=min(250, args.episodes), seed=args.seed)
        actor = trained.make_actor(env)
        n = cfg.env.num_agents
        tied = [(f"{cfg.algo.name} Q ties ({run.name})", ShortestPathPolicy(env, tie_break=actor))]
        if (cfg.env.kind, n) not in controls:
            controls.add((cfg.env.kind, n))
            tied += [(f"random ties (seed {s})", ShortestPathPolicy(env, tie_break=RandomValues(s))) for s in range(3)]
        for name, policy in tied:
            for loop_break in (False, True):
                measure(n, f"joint, {name}" + (", loop_break" if loop_break else ""), policy, env, loop_break)
    print(f"\nmeasured {datetime.date.today()} | env={args.env} {' '.join(args.extra)} | held-out: "
          f"{args.episodes} episodes, seed {args.seed} | ShortestPathPolicy\n")
    print("| agents | policy | success | SOC / optimal | makespan | collisions/ep | CBS solved |\n"
          "|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['agents']} | {r['policy']} | {r['success_rate']:.3f} | {r['soc_ratio']:.3f} | {r['makespan']:.2f} "
              f"| {r['collisions_per_episode']:.2f} | {r['optimal_solved']:.0%} |")
    # the README's table reads shortest_path_baseline_<env>.json: a --tie-break run does not overwrite it
    name = f"shortest_path_baseline_{args.env}{'_tie_break' if args.tie_break else ''}.json"
    out = args.out or Path(__file__).parent / "results" / name
    write_json_atomic(out, {**provenance(), "args": vars(args) | {"out": str(out)}, "rows": rows})


if __name__ == "__main__":
    main()
