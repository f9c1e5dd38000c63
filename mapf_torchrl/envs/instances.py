"""Where a MAPFEnv's instances come from: fixed pools (explicit, seed, MovingAI) and random streams.

A source hands the environment batches of ``(blocked, starts, goals, dist)``
tensors on reset; ``dist`` holds the BFS distance field of every goal, so the
step never searches. The seed instances are this project's design of the
seed paper's 10×10 map (its Fig. 1 is not in the text); see the README picture.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Optional, Sequence

import numpy as np
import torch

from .grid import (
    UNREACHABLE,
    Instance,
    as_grid,
    bfs_distances,
    movingai_instance,
    read_map,
    read_scen,
    sample_maze_instances,
    sample_random_instances,
    validate_instance,
)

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
    """A fixed list of instances; reset draws uniformly among them (one instance: always it).

    Args:
        instances: instances with one agent count.
        sequential: hand out the instances in order, cycling (reseeding starts again at the first),
            so that ``B`` envs play instances ``0 … B−1``, then ``B … 2B−1``: each one once per pass.
        pad: accept maps of different sizes: each is padded with blocks on its bottom and right to the
            largest height and width, so every position stays in its map's own frame.
    """

    def __init__(self, instances: Sequence[Instance], sequential: bool = False, pad: bool = False):
        if not instances:
            raise ValueError("an instance pool needs at least one instance")
        counts = {i.num_agents for i in instances}
        if len(counts) != 1:
            raise ValueError(f"all instances of a pool need the same agent count, got {sorted(counts)}")
        shapes = {i.shape for i in instances}
        if len(shapes) != 1 and not pad:
            raise ValueError(f"all instances of a pool need the same grid shape, got {sorted(shapes)}; "
                             "pad=True pads them with blocks")
        solved = [k for k, inst in enumerate(instances) if np.array_equal(inst.starts, inst.goals)]
        if solved:
            raise ValueError(
                f"instance {solved[0]} is already solved: every agent starts on its goal, "
                "so its episode would end at reset"
            )
        self.instances = list(instances)
        self.height, self.width = max(h for h, _ in shapes), max(w for _, w in shapes)
        self.num_agents = counts.pop()
        self.sequential, self._cursor = bool(sequential), 0
        self._cache: dict[torch.device, tuple[torch.Tensor, ...]] = {}

    def _tensors(self, device: torch.device) -> tuple[torch.Tensor, ...]:
        if device not in self._cache:
            grids = [np.pad(i.grid, ((0, self.height - i.shape[0]), (0, self.width - i.shape[1])),
                            constant_values=True) for i in self.instances]
            blocked = torch.as_tensor(np.stack(grids), device=device)
            starts = torch.as_tensor(np.stack([i.starts for i in self.instances]), device=device)
            goals = torch.as_tensor(np.stack([i.goals for i in self.instances]), device=device)
            self._cache[device] = (blocked, starts, goals, bfs_distances(blocked, goals))
        return self._cache[device]

    def reseed(self) -> None:
        self._cursor = 0

    def sample(self, count, generator, device):
        tensors = self._tensors(torch.device(device))
        if len(self.instances) == 1:
            return tuple(t.expand(count, *t.shape[1:]) for t in tensors)
        if self.sequential:
            idx = (self._cursor + torch.arange(count, device=device)) % len(self.instances)
            self._cursor = (self._cursor + count) % len(self.instances)
        else:
            idx = torch.randint(len(self.instances), (count,), generator=generator, device=device)
        return tuple(t[idx] for t in tensors)


#: Parts of a random instance stream: ``train`` and ``eval`` never share an instance (see :func:`instance_split`).
SPLITS = ("all", "train", "eval")


@functools.lru_cache(maxsize=None)
def _hash_weights(height: int, width: int, num_agents: int, device: torch.device) -> torch.Tensor:
    g = torch.Generator().manual_seed(height * 1_000_003 + width * 1009 + num_agents)
    return torch.randint(-(2**62), 2**62, (height * width + 2 * num_agents,), generator=g).to(device)


def instance_hash(blocked: torch.Tensor, starts: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """A deterministic int64 hash ``(k,)`` of ``k`` instances (the same on every device and run)."""
    k, H, W = blocked.shape
    n = starts.shape[1]
    w = _hash_weights(H, W, n, blocked.device)
    cells = torch.cat([starts[..., 0] * W + starts[..., 1], goals[..., 0] * W + goals[..., 1]], 1) + 1
    h = (blocked.reshape(k, -1).long() * w[: H * W]).sum(1) + (cells * w[H * W :]).sum(1)  # wraps mod 2^64
    for shift, mult in ((31, 0x5EB7C2A13F4D9E57), (29, 0x14B5E8D3C2A9F671)):  # avalanche the sum's bits
        h = (h ^ (h >> shift)) * mult
    return h ^ (h >> 32)


def instance_split(blocked: torch.Tensor, starts: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """``(k,)`` bool: True for instances of the ``eval`` part, False for ``train`` (about half each).

    The split is a function of the instance alone, so a training stream and an
    evaluation stream drawn with any seeds can never hold the same instance.
    """
    return ((instance_hash(blocked, starts, goals) >> 11) & 1).bool()


class InstanceStream(InstanceSource):
    """Base of random sources: instances drawn in chunks (with their BFS fields) and handed out in order.

    Generation is amortised: ``chunk`` instances are made at once, so a partial
    reset costs an index, not a search. ``split`` keeps only the ``train`` or the
    ``eval`` part of the stream (``all``: both). Reproducible from the env's seed.
    """

    chunk: int = 1024
    split: str = "all"

    def _check_split(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")

    def _draw(self, count: int, generator: torch.Generator, device) -> tuple[torch.Tensor, ...]:
        """``count`` candidate instances ``(blocked, starts, goals)``, before the split."""
        raise NotImplementedError

    def reseed(self) -> None:
        self._buffer: tuple[torch.Tensor, ...] | None = None
        self._next = 0

    def sample(self, count, generator, device):
        if self._buffer is None or self._next + count > len(self._buffer[0]):
            self._buffer = self._fill(max(count, self.chunk), generator, device)
            self._next = 0
        out = tuple(t[self._next : self._next + count] for t in self._buffer)
        self._next += count
        return out

    def _fill(self, size: int, generator, device) -> tuple[torch.Tensor, ...]:
        parts, have = [], 0
        while have < size:
            blocked, starts, goals = self._draw(size, generator, device)
            if self.split != "all":
                keep = instance_split(blocked, starts, goals) == (self.split == "eval")
                blocked, starts, goals = blocked[keep], starts[keep], goals[keep]
            parts.append((blocked, starts, goals))
            have += len(blocked)
        blocked, starts, goals = (torch.cat(p)[:size] for p in zip(*parts))
        return blocked, starts, goals, bfs_distances(blocked, goals)


@dataclasses.dataclass
class RandomInstances(InstanceStream):
    """Random walled grids at ``density`` with ``num_agents`` agents (see :func:`sample_random_instances`).

    ``density`` may be changed between samples (a curriculum); it applies from the next chunk on.
    ``min_size`` and ``min_density`` mix map sizes and densities: each instance draws its side from
    ``[min_size, height]`` (``width``) and its density from ``[min_density, density]``.
    """

    height: int = 10
    width: int = 10
    num_agents: int = 2
    density: float = 0.15
    chunk: int = 1024
    split: str = "all"
    min_size: Optional[int] = None
    min_density: Optional[float] = None

    def __post_init__(self):
        self._check_split()
        self._check_density()
        if not isinstance(self.num_agents, (int, np.integer)) or self.num_agents < 1:
            raise ValueError(f"num_agents must be a positive integer, got {self.num_agents!r}")
        if self.height < 3 or self.width < 3:
            raise ValueError(f"a walled random grid needs height and width >= 3, got {self.height}x{self.width}")
        if self.min_size is not None and not 3 <= self.min_size <= min(self.height, self.width):
            raise ValueError(f"min_size must be in [3, {min(self.height, self.width)}] (a walled grid within the "
                             f"{self.height}x{self.width} one), got {self.min_size}")
        if self.min_density is not None and not 0.0 <= self.min_density <= self.density:
            raise ValueError(f"min_density must be in [0, density={self.density}], got {self.min_density}")
        smallest = (self.height, self.width) if self.min_size is None else (self.min_size, self.min_size)
        interior = (smallest[0] - 2) * (smallest[1] - 2)
        if 2 * self.num_agents > interior:
            raise ValueError(
                f"{self.num_agents} agents need {2 * self.num_agents} distinct start and goal cells, "
                f"the {smallest[0]}x{smallest[1]} interior has {interior}"
            )
        self.reseed()

    def _check_density(self) -> None:
        if not 0.0 <= self.density < 1.0:
            raise ValueError(f"density must be in [0, 1), got {self.density}")

    def _draw(self, count, generator, device):
        return sample_random_instances(count, self.height, self.width, self.num_agents, self.density, generator, device,
                                       min_size=self.min_size, min_density=self.min_density)


@dataclasses.dataclass
class MazeInstances(RandomInstances):
    """Random mazes in the style of POGEMA's ``mazes`` set (see :func:`sample_maze_instances`).

    ``density`` is the seed density of the walls' walks, in [0, 1] (POGEMA's mazes draw it from [0, 1]);
    ``min_size`` and ``min_density`` mix sizes and densities as for :class:`RandomInstances`.
    """

    density: float = 1.0

    def _check_density(self) -> None:
        if not 0.0 <= self.density <= 1.0:
            raise ValueError(f"a maze's density must be in [0, 1], got {self.density}")

    def _draw(self, count, generator, device):
        return sample_maze_instances(count, self.height, self.width, self.num_agents, self.density, generator, device,
                                     min_size=self.min_size, min_density=self.min_density)


class ScenarioInstances(InstanceStream):
    """MovingAI instances drawn per episode: a ``.scen`` file, then ``num_agents`` distinct agents of it.

    Agents of one scenario file have distinct starts and distinct goals, so any
    subset is a valid instance; ``split`` separates training from held-out ones.
    """

    def __init__(self, map_path, scen_paths: Sequence, num_agents: int, split: str = "all", chunk: int = 1024):
        self.split, self.chunk, self.num_agents = split, chunk, int(num_agents)
        self._check_split()
        if not scen_paths:
            raise ValueError("ScenarioInstances needs at least one .scen file")
        self.grid = read_map(map_path)
        self.height, self.width = self.grid.shape
        scens = [read_scen(p) for p in scen_paths]
        fewest = min(len(s) for s, _ in scens)
        if fewest < self.num_agents:
            raise ValueError(f"a scenario file has {fewest} agents, fewer than num_agents={self.num_agents}")
        # (files, agents, 2): the first ``fewest`` agents of each file.
        self._starts = torch.as_tensor(np.stack([s[:fewest] for s, _ in scens]))
        self._goals = torch.as_tensor(np.stack([g[:fewest] for _, g in scens]))
        self._check_agents(scen_paths)
        self.reseed()

    def _check_agents(self, scen_paths) -> None:
        """What :func:`validate_instance` checks, for every agent of every file at once."""
        grid = torch.as_tensor(self.grid)
        H, W = grid.shape
        for path, starts, goals in zip(scen_paths, self._starts, self._goals):
            for name, cells in (("start", starts), ("goal", goals)):
                inside = (cells >= 0).all(-1) & (cells[:, 0] < H) & (cells[:, 1] < W)
                if not bool(inside.all()) or bool(grid[cells[:, 0], cells[:, 1]].any()):
                    raise ValueError(f"{path}: an agent's {name} is off the {H}x{W} map or on a block")
                if len(torch.unique(cells, dim=0)) != len(cells):
                    raise ValueError(f"{path}: two agents share a {name}")
            dist = bfs_distances(grid.unsqueeze(0), goals.unsqueeze(0))[0]
            if bool((dist[torch.arange(len(starts)), starts[:, 0], starts[:, 1]] >= UNREACHABLE).any()):
                raise ValueError(f"{path}: an agent's goal is unreachable from its start")

    def _draw(self, count, generator, device):
        files, agents = self._starts.shape[:2]
        f = torch.randint(files, (count,), generator=generator, device=device)
        pick = torch.rand(count, agents, generator=generator, device=device).argsort(1)[:, : self.num_agents]
        starts, goals = self._starts.to(device)[f.unsqueeze(1), pick], self._goals.to(device)[f.unsqueeze(1), pick]
        keep = ~(starts == goals).all(-1).all(-1)  # an instance solved at reset would end its episode at once
        blocked = torch.as_tensor(self.grid, device=device).expand(int(keep.sum()), self.height, self.width)
        return blocked, starts[keep], goals[keep]


def movingai_pool(
    map_path: str | os.PathLike, scen_paths: Sequence[str | os.PathLike], num_agents: int
) -> InstancePool:
    """One instance per scenario file: its first ``num_agents`` agents on the map."""
    return InstancePool([movingai_instance(map_path, p, num_agents) for p in scen_paths])
