"""Why per-agent runs fail: how each failed episode ends, and what its unfinished agents' last moves run into.

Each run given plays ``--episodes`` held-out instances (the ``eval`` part of ``--env``'s stream, ``--seed``, as
``per_agent_eval.py``) at each ``--agents``, as its pure greedy policy. Of every episode that runs out of steps
it records :func:`~mapf_torchrl.metrics.loop_period` (a deadlock, a livelock, or still moving: a greedy
``observation=fov`` policy repeats any earlier pair of configurations forever) and, for each agent not on its
goal at the last step, :func:`~mapf_torchrl.metrics.move_outcomes` of its last move. ``--collisions pogema``
plays the same instances under POGEMA's rule, where the lowest-index agent entering a cell moves instead of
none (a diagnostic: the held-out numbers use the env's own rule)::

    python benchmarks/failure_anatomy.py RUN_DIR [RUN_DIR ...] --agents 8 \\
        --out benchmarks/results/failure_anatomy.json

Prints a markdown table and writes ``--out`` atomically (``benchmarks/tables.py`` renders it).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections import Counter
from pathlib import Path


def main() -> None:
    try:
        run()
    except ValueError as e:  # a run dir without a checkpoint, a joint run, an agent count the env cannot hold
        sys.exit(f"error: {e}")


def anatomy(actor, env, episodes: int, seed: int) -> dict:
    """One row: the failed episodes' endings and their unfinished agents' last moves over ``episodes``."""
    import torch

    from mapf_torchrl.evaluation import greedy_rollout
    from mapf_torchrl.metrics import MOVE_OUTCOMES, loop_period, move_outcomes

    keys = ("positions", ("agents", "action"), "at_goal", "grid", ("next", "positions"))
    env.set_seed(seed)
    played, ends, moves, unfinished = 0, Counter(), Counter(), 0
    while played < episodes:
        rollout, final = greedy_rollout(actor, env, keys=keys)
        take = min(env.batch_size[0], episodes - played)
        failed = ~final["at_goal"][:take].all(-1)
        rollout = rollout[:take][failed]  # each ran all max_steps: its last step is the rollout's
        played += take
        if not len(rollout):
            continue
        path = torch.cat([rollout["positions"][:, :1], rollout["next", "positions"]], 1)  # (F, T + 1, n, 2)
        period = loop_period(path)
        ends.update({"deadlock": int((period == 1).sum()), "livelock": int((period > 1).sum()),
                     "moving": int((period == 0).sum())})
        last = rollout[:, -1]
        kind = move_outcomes(last["positions"], last["agents", "action"], last["at_goal"], last["grid"])
        left = ~last["at_goal"]
        unfinished += int(left.sum())
        moves.update(MOVE_OUTCOMES[k] for k in kind[left].tolist())
    failed = sum(ends.values())
    return {"episodes": played, "failed": failed, "unfinished_agents": unfinished,
            **{f"end_{k}": ends[k] for k in ("deadlock", "livelock", "moving")},
            "last_moves": {k: moves[k] for k in MOVE_OUTCOMES}}


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="per-agent training runs")
    parser.add_argument("--env", default="random_10x10")
    parser.add_argument("--agents", nargs="+", type=int, default=[8])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=20261215, help="held-out stream seed (per_agent_eval.py's)")
    parser.add_argument("--collisions", nargs="+", default=["classic"], help="rules to play under, each a row")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()

    import torch

    from mapf_torchrl.cli import compose_config
    from mapf_torchrl.metrics import MOVE_OUTCOMES
    from mapf_torchrl.runs import load_per_agent_runs
    from mapf_torchrl.utils import provenance, write_json_atomic

    torch.set_num_threads(1)
    runs = load_per_agent_runs(args.runs)
    rows = []
    for n, collisions, (path, r) in itertools.product(args.agents, args.collisions, zip(args.runs, runs)):
        env_cfg = compose_config(f"env={args.env}", f"env.num_agents={n}", f"env.collisions={collisions}").env
        env = r.make_env(num_envs=min(250, args.episodes), seed=args.seed, env=env_cfg)
        rows.append({"agents": n, "collisions": collisions, "run": path.name,
                     **anatomy(r.make_actor(env), env, args.episodes, args.seed)})
        row = rows[-1]
        print(f"n={n} {collisions} {path.name}: {row['failed']} of {row['episodes']} failed "
              f"(deadlock {row['end_deadlock']}, livelock {row['end_livelock']}, moving {row['end_moving']}), "
              f"{row['unfinished_agents']} agents unfinished", flush=True)
    print("\n| agents | rule | run | failed | deadlock / livelock / moving | unfinished agents | "
          + " | ".join(MOVE_OUTCOMES) + " |\n|" + "---|" * (6 + len(MOVE_OUTCOMES)))
    for r in rows:
        print(f"| {r['agents']} | {r['collisions']} | {r['run']} | {r['failed']} | {r['end_deadlock']} / "
              f"{r['end_livelock']} / {r['end_moving']} | {r['unfinished_agents']} | "
              + " | ".join(str(r["last_moves"][k]) for k in MOVE_OUTCOMES) + " |")
    out = args.out or Path(__file__).parent / "results" / "failure_anatomy.json"
    write_json_atomic(out, {**provenance(), "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in
                                                     vars(args).items()} | {"runs": [str(p) for p in args.runs],
                                                                            "out": str(out)}, "rows": rows})


if __name__ == "__main__":
    main()
