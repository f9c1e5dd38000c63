"""What ``compile=true`` buys: the training loop's collection and updates with ``torch.compile`` off and on.

For each run below, two processes (``compile=false``, then ``compile=true``) build the training
pipeline's own pieces (``builders.make_env``, ``make_train_env``, ``make_collector`` with its
``compile_policy``, the algo's ``Learner`` with :meth:`~mapf_torchrl.algorithms.common.Learner.compile`)
and run ``--batches`` batches of the training loop: collect, extend, ``updates_per_batch`` updates.
The first batch holds the compilation; the rates are medians over the batches after ``--skip``::

    python benchmarks/compile_cost.py                       # seed_2, seed_3, vdn with 16 agents
    python benchmarks/compile_cost.py --runs seed_2 --batches 20
    python benchmarks/compile_cost.py --json benchmarks/results/compile_cost.json   # the README's table

Columns: the first batch's seconds (compilation included), steady ms per update, ms per collected
batch (policy + env), steady frames/s, and frames/s over all batches (what a run of that length sees).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from mapf_torchrl.utils import provenance, write_json_atomic

#: run name → overrides of ``python -m mapf_torchrl.train`` (the issue's three cases)
RUNS = {
    "seed_2": (),  # the default run
    "seed_3": ("env=seed_3",),
    "vdn_16": ("experiment=random_10x10", "algo=vdn", "env.num_agents=16"),
}


def measure(run: str, compiled: bool, batches: int, skip: int, threads: int) -> dict:
    """``batches`` batches of the training loop for ``run`` in this process, compiled or not."""
    import torch

    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.cli import compose_config

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = compose_config(*RUNS[run], f"compile={str(compiled).lower()}", "device=cpu")
    env = B.make_env(cfg, device=torch.device("cpu"))
    learner = get_algo(cfg).build(env)
    learner.compile(B.compile_mode(cfg))
    collector = B.make_collector(cfg, lambda: B.make_train_env(cfg, env), learner.policy,
                                 batches * cfg.frames_per_batch, torch.device("cpu"))
    collect_s, update_s = [], []
    start = tick = time.perf_counter()
    for batch in collector:
        collect_s.append(time.perf_counter() - tick)
        learner.extend(batch)
        learner.explore.step(batch.numel())
        tick = time.perf_counter()
        for _ in range(cfg.updates_per_batch):
            learner.update()
        update_s.append(time.perf_counter() - tick)
        collector.update_policy_weights_()
        tick = time.perf_counter()
    total_s = time.perf_counter() - start
    collector.shutdown()
    steady = [c + u for c, u in zip(collect_s[skip:], update_s[skip:])]
    return {
        "run": run, "overrides": list(RUNS[run]), "compile": compiled, "mode": B.compile_mode(cfg),
        "frames_per_batch": cfg.frames_per_batch, "updates_per_batch": cfg.updates_per_batch, "batches": batches,
        "first_batch_s": collect_s[0] + update_s[0],
        "ms_per_update": statistics.median(update_s[skip:]) / cfg.updates_per_batch * 1e3,
        "ms_per_collected_batch": statistics.median(collect_s[skip:]) * 1e3,
        "steady_frames_per_s": cfg.frames_per_batch / statistics.median(steady),
        "frames_per_s_all_batches": batches * cfg.frames_per_batch / total_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", nargs="+", choices=list(RUNS), default=list(RUNS))
    parser.add_argument("--batches", type=int, default=12)
    parser.add_argument("--skip", type=int, default=2, help="batches left out of the steady rates (compilation)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (training's default: 2)")
    parser.add_argument("--json", metavar="OUT", help="also write the rows to this JSON file (atomically)")
    parser.add_argument("--one", nargs=2, metavar=("RUN", "COMPILE"), help=argparse.SUPPRESS)  # the child process
    args = parser.parse_args()
    if args.batches <= args.skip:
        parser.error(f"--batches {args.batches} must exceed --skip {args.skip}")
    if args.one:
        print(json.dumps(measure(args.one[0], args.one[1] == "on", args.batches, args.skip, args.threads)))
        return
    load, rows = os.getloadavg(), []
    for run in args.runs:
        for flag in ("off", "on"):
            cmd = [sys.executable, __file__, "--one", run, flag, "--batches", str(args.batches),
                   "--skip", str(args.skip), "--threads", str(args.threads)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode:
                sys.exit(f"{run} compile={flag} failed: {proc.stderr.strip().splitlines()[-1]}")
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            print(rows[-1], file=sys.stderr, flush=True)
    print(f"\n{args.threads} thread(s), {args.batches} batches, steady = median after the first {args.skip}\n")
    print("| run | compile | first batch s | ms / update | ms / collected batch | steady frames/s "
          "| frames/s, all batches |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['run']} | {r['mode'] or 'off'} | {r['first_batch_s']:.1f} | {r['ms_per_update']:.1f} "
              f"| {r['ms_per_collected_batch']:.0f} | {r['steady_frames_per_s']:,.0f} "
              f"| {r['frames_per_s_all_batches']:,.0f} |")
    if args.json:
        write_json_atomic(args.json, {**provenance(), "load_average_at_start": load, "threads": args.threads,
                                      "batches": args.batches, "skip": args.skip, "rows": rows})


if __name__ == "__main__":
    main()
