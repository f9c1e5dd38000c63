"""Generalization targets: train on random (or MovingAI) instances, judge on held-out ones.

For every agent count and training seed, runs the env option's own recipe
(``python -m mapf_torchrl.train env=<env> env.num_agents=<n> seed=<s>``), then
``python -m mapf_torchrl.evaluate run_dir=<run> episodes=<E> seed=<eval seed>`` on instances
of the held-out part of the stream under another seed than the one training evaluated on,
each compared with its CBS optimum. Prints a markdown table, mean ± std over seeds::

    python benchmarks/generalization.py --env random_10x10 --agents 2 3 --seeds 0 1 2 --jobs 2
    python benchmarks/generalization.py --env random_10x10 --agents 2 --seeds 0 1 2 --tag mask \\
        --extra env.action_mask=true
    python benchmarks/generalization.py --env movingai --agents 2 3 4 --seeds 0
    python benchmarks/generalization.py --env random_10x10 --agents 2 --densities 0.05 0.1 0.15 0.2 0.25
    python benchmarks/generalization.py --env random_10x10 --agents 8 --seeds 0 --tag vdn --extra algo=vdn \
        --eval-extra cbs_time_limit=2 reference_fallback=lacam

``--densities`` adds a held-out evaluation per obstacle density (random instances only).
Where CBS cannot finish, ``--eval-extra reference_fallback=lacam`` judges against LaCAM's plan;
the table says which share of the instances each reference covers.
Runs whose directory already holds ``eval.json`` are not trained again (``--retrain`` forces it),
so an interrupted benchmark picks up where it stopped, and ``--eval-extra loop_break=true`` judges
finished runs again with the loop-breaking greedy policy (each ``--eval-extra`` set has its own
held-out dir). Every run trains with one torch thread
(``threads=1``; ``--extra threads=2`` overrides it), so ``--jobs 2`` trains two runs side by side,
each on one core: the wall times below are per run under that load.
Results go to ``--out`` (default ``benchmarks/results/generalization``), plus ``summary.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mapf_torchrl.metrics import format_mean_std as mean_std
from mapf_torchrl.cli import training_option
from mapf_torchrl.utils import provenance, write_json_atomic

#: (success, SOC / optimal) targets of the generalization issue, per env option and agent count.
TARGETS = {("random_10x10", 2): (0.98, 1.05), ("random_10x10", 3): (0.95, 1.10)}


def train(env: str, n: int, seed: int, run_dir: Path, extra: list[str], retrain: bool) -> dict:
    if retrain or not (run_dir / "eval.json").exists():
        cmd = [sys.executable, "-m", "mapf_torchrl.train", training_option(env), f"env.num_agents={n}", f"seed={seed}",
               "threads=1", "progress=false", f"hydra.run.dir={run_dir}", *extra]
        print("$", " ".join(cmd[1:]), flush=True)
        with open(run_dir.with_suffix(".log"), "w") as log:
            subprocess.run(cmd, check=True, stdout=log, stderr=subprocess.STDOUT)
    return json.loads((run_dir / "eval.json").read_text())


def evaluate(run_dir: Path, name: str, episodes: int, seed: int, *extra: str) -> dict:
    out = run_dir / "heldout" / name
    if not (out / "eval.json").exists():
        cmd = [sys.executable, "-m", "mapf_torchrl.evaluate", f"run_dir={run_dir}", f"episodes={episodes}",
               f"seed={seed}", "gif=false", f"hydra.run.dir={out}", *extra]
        print("$", " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads((out / "eval.json").read_text())


def eval_tag(eval_extra: list[str]) -> str:
    """Names the held-out evaluations of one set of ``--eval-extra`` overrides, so each set is kept apart."""
    return "_".join(re.sub(r"[^A-Za-z0-9.]+", "-", e) for e in eval_extra)


def job(args, n: int, seed: int) -> dict:
    name = args.env if args.tag == "default" else f"{args.env}_{args.tag}"
    run_dir = args.out / f"{name}_n{n}_seed{seed}"
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    trained = train(args.env, n, seed, run_dir, args.extra, args.retrain)
    suffix = f"_{eval_tag(args.eval_extra)}" if args.eval_extra else ""
    held = evaluate(run_dir, f"default{suffix}", args.episodes, args.eval_seed, *args.eval_extra)
    row = {
        "env": args.env, "tag": args.tag, "agents": n, "seed": seed,
        "train_frames": trained["frames"], "train_wall_s": trained["wall_time_s"],
        "train_eval_success": trained["success_rate"],
        **{k: held[k] for k in ("success_rate", "soc_ratio", "makespan", "collisions_per_episode", "episodes")},
        "optimal_solved": held["optimal_solved"],
        "reference_solved": held.get("reference_solved", held["optimal_solved"]),
        "by_optimal_makespan": held["by_optimal_makespan"], "by_density": {},
    }
    for d in args.densities:
        e = evaluate(run_dir, f"density{d}{suffix}", args.density_episodes, args.eval_seed, f"density={d}",
                     *args.eval_extra)
        row["by_density"][d] = {"success_rate": e["success_rate"], "soc_ratio": e["soc_ratio"]}
    return row


def report(args, rows: list[dict]) -> None:
    print(f"\nmeasured {datetime.date.today()} | env={args.env} tag={args.tag} | overrides: "
          f"{' '.join(args.extra) or '(recipe defaults)'} | held-out: {args.episodes} episodes, seed {args.eval_seed} "
          f"{' '.join(args.eval_extra)}\n")
    print("| agents | seeds | held-out success | SOC/reference | reference: CBS, fallback | makespan | collisions/ep "
          "| train minutes | train frames | target (success, SOC) | met by |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in args.agents:
        rs = [r for r in rows if r["agents"] == n]
        target = TARGETS.get((args.env, n))
        ok = sum(r["success_rate"] >= target[0] and r["soc_ratio"] <= target[1] and r["train_wall_s"] <= 1800
                 for r in rs) if target else 0
        met = f"{ok}/{len(rs)} seeds" if target else "–"
        cbs = statistics.mean(r.get("optimal_solved", 1.0) for r in rs)
        fallback = statistics.mean(r.get("reference_solved", 1.0) for r in rs) - cbs
        print(f"| {n} | {len(rs)} | {mean_std([r['success_rate'] for r in rs])} "
              f"| {mean_std([r['soc_ratio'] for r in rs])} | {cbs:.0%}, {fallback:.0%} "
              f"| {mean_std([r['makespan'] for r in rs])} | {mean_std([r['collisions_per_episode'] for r in rs])} "
              f"| {mean_std([r['train_wall_s'] / 60 for r in rs])} "
              f"| {statistics.mean(r['train_frames'] for r in rs):,.0f} "
              f"| {target or '–'} | {met} |")
    for n in args.agents:
        rs = [r for r in rows if r["agents"] == n]
        bins = sorted({b["bin"] for r in rs for b in r["by_optimal_makespan"]},
                      key=lambda b: int(b.lstrip(">=").split("-")[0]))
        print(f"\n{n} agents, per optimal makespan (held-out, mean over seeds):\n")
        print("| optimal makespan | episodes | success | SOC/optimal |\n|---|---|---|---|")
        for b in bins:
            cells = [x for r in rs for x in r["by_optimal_makespan"] if x["bin"] == b]
            print(f"| {b} | {sum(c['episodes'] for c in cells)} | {mean_std([c['success_rate'] for c in cells])} "
                  f"| {mean_std([c['soc_ratio'] for c in cells])} |")
        if args.densities:
            print(f"\n{n} agents, per obstacle density ({args.density_episodes} held-out episodes each):\n")
            print("| density | success | SOC/optimal |\n|---|---|---|")
            for d in args.densities:
                print(f"| {d} | {mean_std([r['by_density'][d]['success_rate'] for r in rs])} "
                      f"| {mean_std([r['by_density'][d]['soc_ratio'] for r in rs])} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="random_10x10")
    parser.add_argument("--agents", nargs="+", type=int, default=[2, 3])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--tag", default="default", help="names this variant's run dirs (with --extra)")
    parser.add_argument("--extra", nargs="*", default=[], help="more training overrides for every run")
    parser.add_argument("--eval-extra", nargs="*", default=[],
                        help="overrides for every evaluation (cbs_time_limit=2 reference_fallback=lacam)")
    parser.add_argument("--episodes", type=int, default=1000, help="held-out evaluation episodes")
    parser.add_argument("--eval-seed", type=int, default=20261215, help="held-out stream seed (not training's)")
    parser.add_argument("--densities", nargs="*", type=float, default=[])
    parser.add_argument("--density-episodes", type=int, default=300)
    parser.add_argument("--jobs", type=int, default=1, help="runs trained side by side")
    parser.add_argument("--retrain", action="store_true")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "generalization")
    args = parser.parse_args()
    if args.densities and args.env != "random_10x10":
        parser.error("--densities applies to random instances (--env random_10x10)")
    with ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(lambda ns: job(args, *ns), [(n, s) for n in args.agents for s in args.seeds]))
    report(args, rows)
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = f"_{eval_tag(args.eval_extra)}" if args.eval_extra else ""
    summary = args.out / f"summary_{args.env}_{args.tag}{suffix}.json"
    write_json_atomic(summary, {**provenance(), "rows": rows})


if __name__ == "__main__":
    main()
