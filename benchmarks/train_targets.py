"""Training targets: time for the default DQN to solve the seed instances, median over seeds.

Runs ``python -m mapf_torchrl.train env=<env> seed=<s>`` once per seed (default settings,
which stop once the greedy policy solves every evaluation episode at SOC ≤ stop_soc_ratio ×
optimal) and prints a markdown table: per env, the median wall time and frames to that point,
the final success rate and SOC / optimal, and the training throughput::

    python benchmarks/train_targets.py --envs seed_2 seed_3 --seeds 0 1 2
    python benchmarks/train_targets.py --envs seed_4 --seeds 0 --extra total_frames=3000000 stop_soc_ratio=1.2

Results go to ``--out`` (default ``benchmarks/results/train_targets``), one run dir per job,
plus ``summary.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
from pathlib import Path

from mapf_torchrl.metrics import first_reaching, median
from mapf_torchrl.cli import training_option
from mapf_torchrl.utils import provenance, write_json_atomic

TARGETS = {"seed_2": 1.05, "seed_3": 1.10, "seed_4": 1.10}


def run(env: str, seed: int, out: Path, extra: list[str]) -> dict:
    run_dir = out / f"{env}_seed{seed}"
    ratio = TARGETS.get(env, 1.10)
    cmd = [sys.executable, "-m", "mapf_torchrl.train", training_option(env), f"seed={seed}", f"stop_soc_ratio={ratio}",
           "progress=false", f"hydra.run.dir={run_dir}", *extra]
    print("$", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, check=True)
    result = json.loads((run_dir / "eval.json").read_text())
    hit = first_reaching(result["curve"], success=1.0, max_soc_ratio=ratio)
    return {
        "env": env, "seed": seed, "target_soc_ratio": ratio,
        "reached": hit is not None,
        "wall_s_to_target": hit["wall_time_s"] if hit else None,
        "frames_to_target": hit["frames"] if hit else None,
        "final_success": result["success_rate"], "final_soc_ratio": result["soc_ratio"],
        "frames": result["frames"], "wall_time_s": result["wall_time_s"],
        "frames_per_s": result["frames"] / result["wall_time_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=["seed_2", "seed_3"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "train_targets")
    parser.add_argument("--extra", nargs="*", default=[], help="more overrides for every run")
    args = parser.parse_args()
    rows = [run(env, s, args.out, args.extra) for env in args.envs for s in args.seeds]
    print(f"\nmeasured {datetime.date.today()} | overrides: {' '.join(args.extra) or '(defaults)'}\n")
    print("| env | seeds reaching target | target SOC/opt | median wall s to target | median frames to target "
          "| median final success | median final SOC/opt | median frames/s |")
    print("|---|---|---|---|---|---|---|---|")
    for env in args.envs:
        rs = [r for r in rows if r["env"] == env]
        print(f"| {env} | {sum(r['reached'] for r in rs)}/{len(rs)} | {rs[0]['target_soc_ratio']} "
              f"| {median([r['wall_s_to_target'] for r in rs]):.1f} "
              f"| {median([r['frames_to_target'] for r in rs]):,.0f} "
              f"| {median([r['final_success'] for r in rs]):.2f} | {median([r['final_soc_ratio'] for r in rs]):.3f} "
              f"| {median([r['frames_per_s'] for r in rs]):,.0f} |")
    write_json_atomic(args.out / "summary.json", {**provenance(), "rows": rows})


if __name__ == "__main__":
    main()
