"""Where a MAPFEnv's instances come from: fixed pools (explicit, seed, MovingAI) and random streams.

A source hands the environment batches of ``(blocked, starts, goals, dist)``
tensors on reset; ``dist`` holds the BFS distance field of every goal, so the
step never searches. The seed instances are this project's design of the
seed paper's 10×10 map (its Fig. 1 is not in the text); see the README picture.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Sequence

import numpy as np
import torch

from .grid import Instance, as_grid, bfs_distances, movingai_instance, sample_random_instances, validate_instance

#: The seed map: a walled 10×10 room split by a wall with two one-cell doors
#: (row 4, columns 3 and 6), so agents crossing between halves must share them.
SEED_MAP = (
    "##########",
    "#........#",
    "#.#....#.#",
    "#...##...#",
    "###.##.###",
    "#........#",
    "#.#....#.#",
    "#...##...#",
    "#........#",
    "##########",
)
#: Starts and goals of up to 4 agents; ``seed_n`` uses the first n. Chosen so that
#: CBS's optimum exceeds the sum of individual shortest paths (19 > 16, 30 > 25,
#: 40 > 32 for n = 2, 3, 4): the agents must coordinate.
SEED_STARTS = ((1, 5), (8, 6), (1, 7), (5, 1))
SEED_GOALS = ((7, 7), (2, 8), (7, 8), (3, 6))


def parse_ascii_map(rows: Sequence[str]) -> np.ndarray:
    """An ASCII map (``#`` or ``@`` block, ``.`` free) to a 0/1 int grid."""
    bad = {ch for row in rows for ch in row} - set("#@.")
    if bad:
        raise ValueError(f"ASCII map characters must be '#', '@' or '.', found {sorted(bad)}")
    return as_grid([[ch in "#@" for ch in row] for row in rows]).astype(np.int64)


def seed_instance(num_agents: int = 2) -> Instance:
    """The seed map with its first ``num_agents`` (1–4) agents."""
    if not 1 <= num_agents <= len(SEED_STARTS):
        raise ValueError(f"the seed instance has 1 to {len(SEED_STARTS)} agents, asked for {num_agents}")
    return validate_instance(parse_ascii_map(SEED_MAP), SEED_STARTS[:num_agents], SEED_GOALS[:num_agents])


class InstanceSource:
    """Base class: ``sample(count, generator, device)`` returns ``count`` instances as stacked tensors."""

    height: int
    width: int
    num_agents: int

    def sample(
        self, count: int, generator: torch.Generator, device: torch.device
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def reseed(self) -> None:
        """Forget buffered instances (called when the env is seeded)."""


class InstancePool(InstanceSource):
    """A fixed list of instances of one size; reset draws uniformly among them (one instance: always it)."""

    def __init__(self, instances: Sequence[Instance]):
        if not instances:
            raise ValueError("an instance pool needs at least one instance")
        shapes = {(i.shape, i.num_agents) for i in instances}
        if len(shapes) != 1:
            raise ValueError(f"all instances of a pool need the same grid shape and agent count, got {sorted(shapes)}")
        solved = [k for k, inst in enumerate(instances) if np.array_equal(inst.starts, inst.goals)]
        if solved:
            raise ValueError(
                f"instance {solved[0]} is already solved: every agent starts on its goal, "
                "so its episode would end at reset"
            )
        self.instances = list(instances)
        (self.height, self.width), self.num_agents = shapes.pop()
        self._cache: dict[torch.device, tuple[torch.Tensor, ...]] = {}

    def _tensors(self, device: torch.device) -> tuple[torch.Tensor, ...]:
        if device not in self._cache:
            blocked = torch.as_tensor(np.stack([i.grid for i in self.instances]), device=device)
            starts = torch.as_tensor(np.stack([i.starts for i in self.instances]), device=device)
            goals = torch.as_tensor(np.stack([i.goals for i in self.instances]), device=device)
            self._cache[device] = (blocked, starts, goals, bfs_distances(blocked, goals))
        return self._cache[device]

    def sample(self, count, generator, device):
        tensors = self._tensors(torch.device(device))
        if len(self.instances) == 1:
            return tuple(t.expand(count, *t.shape[1:]) for t in tensors)
        idx = torch.randint(len(self.instances), (count,), generator=generator, device=device)
        return tuple(t[idx] for t in tensors)


@dataclasses.dataclass
class RandomInstances(InstanceSource):
    """Random walled grids at ``density`` with ``num_agents`` agents, generated in chunks.

    Generation is vectorized and amortised: ``chunk`` instances (with their BFS
    fields) are made at once and handed out in order, so a partial reset costs
    an index, not a search. The stream is reproducible from the env's seed.
    """

    height: int = 10
    width: int = 10
    num_agents: int = 2
    density: float = 0.15
    chunk: int = 1024

    def __post_init__(self):
        if not 0.0 <= self.density < 1.0:
            raise ValueError(f"density must be in [0, 1), got {self.density}")
        if not isinstance(self.num_agents, (int, np.integer)) or self.num_agents < 1:
            raise ValueError(f"num_agents must be a positive integer, got {self.num_agents!r}")
        if self.height < 3 or self.width < 3:
            raise ValueError(f"a walled random grid needs height and width >= 3, got {self.height}x{self.width}")
        interior = (self.height - 2) * (self.width - 2)
        if 2 * self.num_agents > interior:
            raise ValueError(
                f"{self.num_agents} agents need {2 * self.num_agents} distinct start and goal cells, "
                f"the {self.height}x{self.width} interior has {interior}"
            )
        self.reseed()

    def reseed(self) -> None:
        self._buffer: tuple[torch.Tensor, ...] | None = None
        self._next = 0

    def sample(self, count, generator, device):
        if self._buffer is None or self._next + count > len(self._buffer[0]):
            size = max(count, self.chunk)
            blocked, starts, goals = sample_random_instances(
                size, self.height, self.width, self.num_agents, self.density, generator, device
            )
            self._buffer = (blocked, starts, goals, bfs_distances(blocked, goals))
            self._next = 0
        out = tuple(t[self._next : self._next + count] for t in self._buffer)
        self._next += count
        return out


def movingai_pool(
    map_path: str | os.PathLike, scen_paths: Sequence[str | os.PathLike], num_agents: int
) -> InstancePool:
    """One instance per scenario file: its first ``num_agents`` agents on the map."""
    return InstancePool([movingai_instance(map_path, p, num_agents) for p in scen_paths])
