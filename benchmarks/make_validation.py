"""Write a validation split shaped like POGEMA's sets, from our own generators: for choosing runs, not for reporting.

Picking the best of several seeds or chain steps by their POGEMA sum reports a number the benchmark itself chose.
These three instance files let a run be chosen on instances that are neither POGEMA's nor any training set's,
then reported once on POGEMA::

    python benchmarks/make_validation.py                      # benchmarks/validation/val-{small,random,mazes}.json.gz
    python -m mapf_torchrl.benchmark suite=benchmarks/validation/val-random.json.gz policy=<run> reference=none

* ``val-small``: 2, 3 and 4 agents on 5×5 maps (a walled 7×7) at densities 0.2–0.5, 150 instances each: the
  puzzles' size and agent counts (the puzzles are hand-made; these are random);
* ``val-random``: 8–64 agents on maps of sides 17–21 at densities 0.1–0.3, 128 instances each: the ``random`` set's
  shapes (our ``random`` generator);
* ``val-mazes``: 8–64 agents on mazes of sides 17, 19 and 21 (our PRIMAL2-style ``maze`` generator), 128 each.

Every instance is drawn from the ``eval`` part of the generators' hash split (``mapf_torchrl.envs.instances``), so
no training stream (the ``train`` part, any seed) holds one, and with seed 20261225, which no held-out set uses.
Each map is cropped to its free cells' bounding box (outside the map counts as blocked, as in POGEMA's files).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from mapf_torchrl.envs import BenchmarkInstance, MazeInstances, RandomInstances, write_instances

OUT = Path(__file__).resolve().parent / "validation"

#: name -> (source factory taking the agent count, agent counts, instances per count)
SPLITS = {
    "val-small": (lambda n: RandomInstances(7, 7, n, 0.5, min_density=0.2, split="eval"), (2, 3, 4), 150),
    "val-random": (lambda n: RandomInstances(23, 23, n, 0.3, min_size=19, min_density=0.1, split="eval"),
                   (8, 16, 24, 32, 48, 64), 128),
    "val-mazes": (lambda n: MazeInstances(24, 24, n, 1.0, min_size=19, min_density=0.0, split="eval"),
                  (8, 16, 24, 32, 48, 64), 128),
}


def cropped(blocked: torch.Tensor, starts: torch.Tensor, goals: torch.Tensor, name: str,
            seed: int) -> BenchmarkInstance:
    """One drawn instance as a :class:`BenchmarkInstance` on its free cells' bounding box."""
    rows, cols = (~blocked).any(1).nonzero()[:, 0], (~blocked).any(0).nonzero()[:, 0]
    top, left = int(rows.min()), int(cols.min())
    grid = blocked[top:int(rows.max()) + 1, left:int(cols.max()) + 1]
    shift = torch.tensor([top, left])
    return BenchmarkInstance(grid.numpy(), (starts - shift).numpy(), (goals - shift).numpy(), name, seed)


def split_instances(name: str, seed: int) -> list[BenchmarkInstance]:
    """The instances of ``name`` (a key of :data:`SPLITS`), in agent-count order."""
    factory, counts, per_count = SPLITS[name]
    out = []
    for n in counts:
        generator = torch.Generator().manual_seed(seed * 100 + n)
        blocked, starts, goals, _ = factory(n).sample(per_count, generator, "cpu")
        out += [cropped(blocked[k], starts[k], goals[k], f"{name}-{n}-{k:03d}", k) for k in range(per_count)]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="the directory the three files go to")
    parser.add_argument("--seed", type=int, default=20261225)
    args = parser.parse_args()
    for name in SPLITS:
        instances = split_instances(name, args.seed)
        path = write_instances(args.out / f"{name}.json.gz", instances)
        print(f"{path}: {len(instances)} instances")


if __name__ == "__main__":
    main()
