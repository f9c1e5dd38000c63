"""Cost of one learning update as the number of agents grows: centralized joint DQN vs per-agent VDN.

Builds the training pipeline's own learner (``algorithms.Learner``: actor, loss, target updater,
Adam, replay buffer) for random 10×10 instances with ``n`` agents, fills the buffer with
random-action transitions, and times ``--updates`` optimizer steps (batch ``replay.batch_size``).
Each ``(algo, n)`` runs in its own process so that its peak resident memory is its own::

    python benchmarks/update_cost.py                      # dqn n=2..6, vdn n=2..16
    python benchmarks/update_cost.py --algos dqn qmix --agents 2 3 4
    python benchmarks/update_cost.py --json benchmarks/results/update_cost.json   # the README's table
    python benchmarks/update_cost.py --model comm --algos iql vdn --agents 2 4 8 16 32 \
        --json benchmarks/results/update_cost_comm.json     # fov views + CommQNet (RESULTS.md)
    python benchmarks/update_cost.py --model comm --algos iql --agents 8 --step bc   # one behaviour-cloning step
    python benchmarks/update_cost.py --model comm --algos iql --agents 8 --step bc --threads 2 \
        --set "model.hidden=[192]" --set model.conv_channels=64 --precision bf16     # the shipped width, bfloat16

``--step bc`` times :func:`mapf_torchrl.pretrain.bc_step` instead (``pretrain=bc``'s Adam step), on batches of
the same transitions with their random actions as the expert's, at ``--precision`` (``pretrain.precision``).
``--set`` adds a Hydra override to every row's config.

Prints a markdown table: parameters, Q-values per transition, ms per update, peak RSS; ``--json``
also writes the rows with the command, commit, date and machine (``benchmarks/tables.py`` reads it).
The joint network's output layer has 5ⁿ units, so its parameters, its Q-value tensor and its
update time grow as 5ⁿ; the shared per-agent network's do not depend on n beyond the inputs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import resource
import subprocess
import sys
import time

from mapf_torchrl.pretrain import PRECISIONS
from mapf_torchrl.utils import provenance, write_json_atomic

DEFAULT_AGENTS = {"dqn": [2, 3, 4, 5, 6], "iql": [2, 4, 8, 16], "vdn": [2, 3, 4, 5, 6, 8, 16], "qmix": [2, 4, 8, 16]}


#: ``--model``: the overrides beside ``experiment=random_10x10`` (default: the experiment's own model).
MODELS = {"default": (), "comm": ("observation=fov", "model=comm")}


def measure(algo: str, n: int, updates: int, threads: int, model: str = "default", step: str = "td",
            precision: str = "fp32", overrides: tuple[str, ...] = ()) -> dict:
    """One ``(algo, n)`` in this process: build, fill the buffer, time the updates (``step``: td or bc)."""
    import torch
    from torchrl.envs.utils import step_mdp

    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.cli import compose_config
    from mapf_torchrl.pretrain import bc_step

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = compose_config(f"algo={algo}", "experiment=random_10x10", f"env.num_agents={n}", *MODELS[model], *overrides)
    env = B.make_env(cfg, num_envs=256)
    learner = get_algo(cfg).build(env)
    td = env.reset()
    for _ in range(4):  # 1,024 random-action transitions
        td = env.rand_step(td)
        learner.extend(td)
        td = step_mdp(td)
    if step == "bc":
        def update():
            bc_step(learner, learner.replay.sample(cfg.replay.batch_size), precision)
    else:
        update = learner.update
    for _ in range(5):  # warm-up
        update()
    start = time.perf_counter()
    for _ in range(updates):
        update()
    ms = (time.perf_counter() - start) / updates * 1e3
    actor = learner.actor
    q_per_transition = n * 5 if env.factored else env.action_spec_unbatched.space.n
    return {
        "algo": algo, "model": cfg.model.name, "step": step, "precision": precision, "agents": n,
        "parameters": sum(p.numel() for p in learner.loss.parameters()),
        "actor_parameters": sum(p.numel() for p in actor.parameters()),
        "q_values_per_transition": q_per_transition, "batch_size": cfg.replay.batch_size,
        "ms_per_update": ms, "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", nargs="+", default=["dqn", "vdn"])
    parser.add_argument("--agents", nargs="+", type=int, help="default: per algo, see DEFAULT_AGENTS")
    parser.add_argument("--updates", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--model", choices=list(MODELS), default="default",
                        help="comm: observation=fov model=comm (per-agent algos only)")
    parser.add_argument("--step", choices=["td", "bc"], default="td",
                        help="td: the learner's update (loss, Adam, target); bc: one behaviour-cloning step")
    parser.add_argument("--precision", choices=list(PRECISIONS), default="fp32",
                        help="--step bc: the forward pass's precision (pretrain.precision)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a Hydra override added to every row's config (repeatable)")
    parser.add_argument("--json", metavar="OUT", help="also write the rows to this JSON file (atomically)")
    parser.add_argument("--one", nargs=2, metavar=("ALGO", "N"), help=argparse.SUPPRESS)  # the child process
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(args.one[0], int(args.one[1]), args.updates, args.threads, args.model, args.step,
                                 args.precision, tuple(args.set))))
        return
    load = os.getloadavg()  # other jobs on the cores slow the updates: the table says how loaded they were
    rows = []
    for algo in args.algos:
        for n in args.agents or DEFAULT_AGENTS[algo]:
            cmd = [sys.executable, __file__, "--one", algo, str(n), "--updates", str(args.updates),
                   "--threads", str(args.threads), "--model", args.model, "--step", args.step,
                   "--precision", args.precision, *(f"--set={o}" for o in args.set)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode:
                print(f"{algo} n={n} failed: {proc.stderr.strip().splitlines()[-1]}", file=sys.stderr)
                continue
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            print(rows[-1], file=sys.stderr, flush=True)
    print(f"\nmeasured {datetime.date.today()} | random 10x10, batch {rows[0]['batch_size'] if rows else '?'}, "
          f"{args.threads} thread(s), mean of {args.updates} updates\n")
    print("| algo | model | agents | trained parameters | Q-values per transition | "
          f"ms / {'update' if args.step == 'td' else 'BC step'} | peak RSS MiB |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['algo']} | {r['model']} | {r['agents']} | {r['parameters']:,} | {r['q_values_per_transition']:,} "
              f"| {r['ms_per_update']:.1f} | {r['peak_rss_mib']:.0f} |")
    if args.json:
        write_json_atomic(args.json, {**provenance(), "load_average_at_start": load, "threads": args.threads,
                                      "model": args.model, "step": args.step, "precision": args.precision,
                                      "overrides": args.set,
                                      "updates": args.updates, "rows": rows})


if __name__ == "__main__":
    main()
