"""Per-agent runs played on held-out random instances at several agent counts, pure and shielded, beside the rule.

A per-agent network (``observation=fov model=comm``, or the ``cnn``) plays any agent count. Each run given plays
``--episodes`` held-out instances (the ``eval`` part of ``--env``'s stream, ``--seed``) at each ``--agents``,
as its pure greedy policy and through ``shield=pibt``; the no-learning rule (``ShortestPathPolicy``: joint up
to 5 agents; independent, plain and through the same shield) plays the same instances. One CBS cache serves
every row, so each instance is solved once (``--cbs-time-limit``; LaCAM's plan where CBS runs out, counted in
``optimal solved``), and the plans persist in the benchmark's plan cache, so a second call plans nothing::

    python benchmarks/per_agent_eval.py RUN_DIR [RUN_DIR ...] --agents 2 3 4 8 \\
        --out benchmarks/results/per_agent_random_10x10.json

Where the joint rule plays too, each row also carries ``vs_rule``: its SOC / optimal and the joint rule's on the
instances both solved, with the standard error of their per-instance difference (``reporting.paired_soc``),
since a policy that solves more, harder, instances pays for them in its plain mean. Prints a markdown table and
writes ``--out`` atomically (``benchmarks/tables.py`` renders it).
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path


RULE, JOINT_RULE = "rule (independent)", "rule (joint)"
#: The joint rule scores all 5^n joint moves: played, and paired with every row, up to this many agents.
JOINT_RULE_MAX_AGENTS = 5


def main() -> None:
    try:
        run()
    except ValueError as e:  # a run dir without a checkpoint, a joint run, an agent count the env cannot hold
        sys.exit(f"error: {e}")


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path, metavar="RUN_DIR", help="per-agent training runs")
    parser.add_argument("--env", default="random_10x10")
    parser.add_argument("--agents", nargs="+", type=int, default=[2, 3, 4, 8])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=20261215, help="held-out stream seed (generalization.py's)")
    parser.add_argument("--cbs-time-limit", type=float, default=10.0)
    parser.add_argument("--no-rule", action="store_true", help="leave out the rule's rows")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import torch

    from mapf_torchrl import builders as B
    from mapf_torchrl.cli import compose_config
    from mapf_torchrl.evaluation import OptimumCache, evaluate
    from mapf_torchrl.planners import default_cache_dir
    from mapf_torchrl.policies import ShortestPathPolicy
    from mapf_torchrl.reporting import paired_soc
    from mapf_torchrl.runs import load_per_agent_runs
    from mapf_torchrl.utils import provenance, write_json_atomic

    torch.set_num_threads(1)
    runs = load_per_agent_runs(args.runs)
    rows, optimum = [], OptimumCache(args.cbs_time_limit, "lacam", cache_dir=default_cache_dir())
    rule_episodes = {}  # agents -> the joint rule's per-episode rows, to pair every other row with

    def measure(n: int, label: str, policy, env, shield: str | None, extra: dict) -> None:
        start = time.perf_counter()
        m, _ = evaluate(policy, env, args.episodes, optimum, seed=args.seed, keep_rollout=False, shield=shield)
        if label == JOINT_RULE:
            rule_episodes[n] = m["rows"]
        paired = {"vs_rule": paired_soc(m["rows"], rule_episodes[n])} if n in rule_episodes else {}
        rows.append({"agents": n, "policy": label, "shield": shield, "seconds": time.perf_counter() - start, **extra,
                     **{k: m[k] for k in ("success_rate", "soc_ratio", "makespan", "collisions_per_episode",
                                          "optimal_solved", "episodes")}, **paired})
        print(f"n={n} {label}{' + ' + shield if shield else ''}: success {m['success_rate']:.3f} "
              f"SOC/optimal {m['soc_ratio']:.3f} ({rows[-1]['seconds']:.0f} s)", flush=True)

    for n in args.agents:
        env_cfg = compose_config(f"env={args.env}", f"env.num_agents={n}").env
        if not args.no_rule:
            for label, algo in ((JOINT_RULE, "dqn"), (RULE, "iql")):
                if algo == "dqn" and n > JOINT_RULE_MAX_AGENTS:
                    continue
                cfg = compose_config(f"env={args.env}", f"env.num_agents={n}", f"algo={algo}")
                env = B.make_env(cfg, num_envs=min(250, args.episodes), seed=args.seed, split="eval")
                for shield in (None, "pibt") if algo == "iql" else (None,):  # the joint rule has no per-agent Qs
                    measure(n, label, ShortestPathPolicy(env), env, shield, {})
        for path, r in zip(args.runs, runs):
            env = r.make_env(num_envs=min(250, args.episodes), seed=args.seed, env=env_cfg)
            actor = r.make_actor(env)
            c = r.cfg
            extra = {"run": path.name, "algo": c.algo.name, "model": c.model.name,
                     "comm_rounds": c.model.comm_rounds if c.model.name == "comm" else None,
                     "train_frames": r.checkpoint["counters"]["frames"],
                     "train_seconds": r.checkpoint["counters"]["wall_time_s"]}
            for shield in (None, "pibt"):
                measure(n, f"{c.algo.name} {path.name}", actor, env, shield, extra)
    print(f"\nmeasured {datetime.date.today()} | env={args.env} | held-out: {args.episodes} episodes, "
          f"seed {args.seed}\n")
    print("| agents | policy | shield | success | SOC / optimal | makespan | collisions/ep | CBS solved "
          "| SOC / optimal where the joint rule also solved: this, rule (instances) |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        p = r.get("vs_rule")
        both = (f"{p['soc_ratio']:.3f}, {p['other_soc_ratio']:.3f} ({p['episodes']}; difference "
                f"{p['soc_ratio'] - p['other_soc_ratio']:+.3f} ± {p['difference_se']:.3f})" if p else "—")
        print(f"| {r['agents']} | {r['policy']} | {r['shield'] or '—'} | {r['success_rate']:.3f} "
              f"| {r['soc_ratio']:.3f} | {r['makespan']:.2f} | {r['collisions_per_episode']:.2f} "
              f"| {r['optimal_solved']:.0%} "
              f"| {both} |")
    out = args.out or Path(__file__).parent / "results" / f"per_agent_{args.env}.json"
    write_json_atomic(out, {**provenance(), "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in
                                                     vars(args).items()} | {"runs": [str(p) for p in args.runs],
                                                                            "out": str(out)}, "rows": rows})


if __name__ == "__main__":
    main()
