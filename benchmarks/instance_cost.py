"""Cost of drawing a chunk of random training instances (maps, starts, goals and their BFS distance fields).

A random env option draws its instances ``chunk`` at a time (``envs.instances.RandomInstances``, 1,024 by
default); the collector waits while a chunk is drawn. This times :meth:`~InstanceStream.sample` of a
fresh stream, which draws and BFSes one chunk, for each env option given::

    python benchmarks/instance_cost.py                          # random_10x10, random_mixed, random_small
    python benchmarks/instance_cost.py --envs random_mixed --repeats 3 --threads 1

Prints seconds per chunk (the best of ``--repeats``) and instances per second.
"""

from __future__ import annotations

import argparse
import time

import torch

from mapf_torchrl import builders as B
from mapf_torchrl.cli import compose_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=["random_10x10", "random_mixed", "random_small"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1, one core)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("| env | map | agents | chunk | s per chunk | instances / s |")
    print("|---|---|---:|---:|---:|---:|")
    for name in args.envs:
        cfg = compose_config(f"env={name}")
        best = float("inf")
        for r in range(args.repeats):
            stream = B.make_source(cfg.env, "train")
            start = time.perf_counter()
            stream.sample(1, torch.Generator().manual_seed(r), torch.device("cpu"))
            best = min(best, time.perf_counter() - start)
        e = cfg.env
        print(f"| {name} | {e.height}x{e.width} | {e.num_agents} | {stream.chunk} | {best:.2f} "
              f"| {stream.chunk / best:,.0f} |", flush=True)


if __name__ == "__main__":
    main()
