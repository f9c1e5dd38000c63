"""MAPF instances: validation, BFS distance fields, random generation, MovingAI files.

A grid is a 2-D array with 0 = free and 1 = block; cells are ``(row, col)``.
Every construction path (explicit, ``seed``, ``random``, ``movingai``) ends in
:func:`validate_instance`, so one place says what a valid instance is.
"""

from __future__ import annotations

import dataclasses
import os
from collections import deque
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

UNREACHABLE = 1 << 20  #: distance assigned to cells that cannot reach the source
MAX_REDRAWS = 100  #: random grids redrawn at most this often before the density is called infeasible


@dataclasses.dataclass(frozen=True)
class Instance:
    """A validated MAPF instance: ``grid`` (H, W) bool (True = block), ``starts``/``goals`` (n, 2) int64."""

    grid: np.ndarray
    starts: np.ndarray
    goals: np.ndarray

    @property
    def num_agents(self) -> int:
        return len(self.starts)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.grid.shape)


def walled(instance: Instance, height: int, width: int) -> Instance:
    """``instance`` inside a ring of blocks, in the top-left corner of a ``height × width`` grid (the rest blocks).

    The frame of the random generator's mixed sizes (``min_size``), which a network tied to one map size
    (the joint ``dqn``) was trained in; positions shift by one cell, costs do not change. Other fields of
    the instance (a benchmark instance's map name and seed) are kept.

    Raises:
        ValueError: the instance with its ring is larger than ``height × width``.
    """
    h, w = instance.shape
    if h + 2 > height or w + 2 > width:
        raise ValueError(f"a {h}x{w} map inside its wall ring is {h + 2}x{w + 2}, larger than {height}x{width}")
    grid = np.ones((height, width), dtype=bool)
    grid[1: h + 1, 1: w + 1] = instance.grid
    return dataclasses.replace(instance, grid=grid, starts=instance.starts + 1, goals=instance.goals + 1)


def as_grid(grid) -> np.ndarray:
    """A 0/1 array-like (nested lists or array) to a (H, W) bool array; ``ValueError`` if ragged or not 0/1."""
    if isinstance(grid, (np.ndarray, torch.Tensor)):
        arr = np.asarray(grid)
    else:
        try:
            rows = [list(r) for r in grid]
        except TypeError:
            raise ValueError("grid must be a 2-D array-like: a sequence of rows of 0/1 values") from None
        if any(len(r) != len(rows[0]) for r in rows):
            raise ValueError("grid is ragged: every row must have the same number of columns")
        arr = np.asarray(rows)
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(f"grid must be a non-empty 2-D array, got shape {arr.shape}")
    if not np.isin(arr, (0, 1)).all():
        raise ValueError("grid values must be 0 (free) or 1 (block)")
    return arr.astype(bool)


def _cells(cells, name: str) -> np.ndarray:
    try:
        raw = np.asarray(cells)
        arr = raw.astype(np.int64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of (row, col) pairs") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
        raise ValueError(f"{name} must be a non-empty sequence of (row, col) pairs, got shape {arr.shape}")
    if not np.array_equal(arr, raw):
        raise ValueError(f"{name} must be integer (row, col) cells, got {raw.tolist()}")
    return arr


def bfs_distance_map(grid: np.ndarray, source: Sequence[int]) -> np.ndarray:
    """4-connected shortest-path lengths from ``source`` to every cell ((H, W) int64, UNREACHABLE where none)."""
    H, W = grid.shape
    dist = np.full((H, W), UNREACHABLE, dtype=np.int64)
    r0, c0 = int(source[0]), int(source[1])
    dist[r0, c0] = 0
    queue = deque([(r0, c0)])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((-1, 0), (1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < H and 0 <= nc < W and not grid[nr, nc] and dist[nr, nc] == UNREACHABLE:
                dist[nr, nc] = dist[r, c] + 1
                queue.append((nr, nc))
    return dist


def component_labels(grid: np.ndarray) -> np.ndarray:
    """(H, W) int64: the 4-connected component of every free cell, numbered from 0 (−1 on blocks).

    One pass over the grid, so checking that n goals are reachable costs one search, not n.
    """
    H, W = grid.shape
    labels = np.full((H, W), -1, dtype=np.int64)
    free = ~grid
    count = 0
    for r0, c0 in zip(*np.nonzero(free)):
        if labels[r0, c0] >= 0:
            continue
        labels[r0, c0] = count
        queue = deque([(r0, c0)])
        while queue:
            r, c = queue.popleft()
            for nr, nc in ((r - 1, c), (r + 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= nr < H and 0 <= nc < W and free[nr, nc] and labels[nr, nc] < 0:
                    labels[nr, nc] = count
                    queue.append((nr, nc))
        count += 1
    return labels


def validate_instance(grid, starts, goals) -> Instance:
    """Check an instance and return it normalised; one ``ValueError`` naming the first problem."""
    g = as_grid(grid)
    s, t = _cells(starts, "starts"), _cells(goals, "goals")
    if len(s) != len(t):
        raise ValueError(f"len(starts)={len(s)} but len(goals)={len(t)}: each agent needs one start and one goal")
    free = int((~g).sum())
    if len(s) > free:
        raise ValueError(f"{len(s)} agents but only {free} free cells")
    H, W = g.shape
    for name, cells in (("start", s), ("goal", t)):
        for i, (r, c) in enumerate(cells):
            if not (0 <= r < H and 0 <= c < W):
                raise ValueError(f"agent {i} {name} {(int(r), int(c))} is off the {H}x{W} grid")
            if g[r, c]:
                raise ValueError(f"agent {i} {name} {(int(r), int(c))} is on a block")
        seen: dict[tuple[int, int], int] = {}
        for i, cell in enumerate(map(tuple, cells.tolist())):
            if cell in seen:
                raise ValueError(f"duplicate {name}s: agents {seen[cell]} and {i} both use {cell}")
            seen[cell] = i
    labels = component_labels(g)
    for i, (start, goal) in enumerate(zip(s, t)):
        if labels[start[0], start[1]] != labels[goal[0], goal[1]]:
            raise ValueError(f"agent {i}: goal {tuple(goal.tolist())} is unreachable from start "
                             f"{tuple(start.tolist())}")
    return Instance(g, s, t)


# --------------------------------------------------------------------------- batched torch helpers


def bfs_distances(blocked: torch.Tensor, sources: torch.Tensor) -> torch.Tensor:
    """Batched BFS distance fields.

    Args:
        blocked: ``(B, H, W)`` bool.
        sources: ``(B, k, 2)`` long cells.

    Returns:
        ``(B, k, H, W)`` long distances from each source; UNREACHABLE where none.
    """
    B, k, _ = sources.shape
    H, W = blocked.shape[-2:]
    free = ~blocked.unsqueeze(1).expand(B, k, H, W)
    # int32 and one padded buffer written in place: 6x faster than int64 with a fresh pad per sweep
    # (a chunk of 1,024 random 24x24 maps with 8 agents: 20.6 s -> 3.3 s on one core).
    d = torch.full((B, k, H * W), UNREACHABLE, dtype=torch.int32, device=blocked.device)
    d.scatter_(2, (sources[..., 0] * W + sources[..., 1]).unsqueeze(-1), 0)
    d = d.view(B, k, H, W)
    padded = torch.full((B, k, H + 2, W + 2), UNREACHABLE, dtype=torch.int32, device=blocked.device)
    for _ in range(H * W):
        padded[..., 1:-1, 1:-1] = d
        near = torch.minimum(torch.minimum(padded[..., :-2, 1:-1], padded[..., 2:, 1:-1]),
                             torch.minimum(padded[..., 1:-1, :-2], padded[..., 1:-1, 2:]))
        nd = torch.where(free, torch.minimum(d, near + 1), d)
        if torch.equal(nd, d):
            break
        d = nd
    return d.long()


def largest_component(free: torch.Tensor) -> torch.Tensor:
    """Mask ``(B, H, W)`` of the largest 4-connected component of free cells in each grid."""
    B, H, W = free.shape
    ids = torch.arange(1, H * W + 1, device=free.device).view(1, H, W).expand(B, H, W)
    labels = torch.where(free, ids, torch.zeros_like(ids))
    for _ in range(H * W):
        p = F.pad(labels, (1, 1, 1, 1))
        neigh = torch.maximum(
            torch.maximum(p[:, :-2, 1:-1], p[:, 2:, 1:-1]), torch.maximum(p[:, 1:-1, :-2], p[:, 1:-1, 2:])
        )
        new = torch.where(free, torch.maximum(labels, neigh), labels)
        if torch.equal(new, labels):
            break
        labels = new
    flat = labels.view(B, -1)
    counts = torch.zeros(B, H * W + 1, dtype=torch.long, device=free.device)
    counts.scatter_add_(1, flat, torch.ones_like(flat))
    counts[:, 0] = 0
    return (labels == counts.argmax(1).view(B, 1, 1)) & free  # & free: a grid with no free cell has none


def sample_random_instances(
    count: int,
    height: int,
    width: int,
    num_agents: int,
    density: float,
    generator: torch.Generator,
    device: torch.device | str = "cpu",
    *,
    min_size: int | None = None,
    min_density: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sample ``count`` random walled instances in one vectorized pass.

    Interior cells are blocks with probability ``density``; the outer ring is
    always block. Starts and goals are ``2n`` distinct cells drawn uniformly from
    the largest connected free component, so every goal is reachable from its
    start and no agent starts on its own goal. Grids whose largest component is
    smaller than ``2n`` cells are redrawn.

    Args:
        min_size: mixed sizes: each instance's walled map is ``h × w``, ``h`` uniform in ``[min_size, height]``
            and ``w`` in ``[min_size, width]``, in the top-left corner of the ``height × width`` grid, the rest
            blocks (a local view cannot tell the padding from a wall). None: every map is ``height × width``.
        min_density: mixed densities: each instance's density uniform in ``[min_density, density]``.

    Returns:
        ``blocked (count, H, W)`` bool, ``starts`` and ``goals`` ``(count, n, 2)`` long.
    """
    H, W, n = height, width, num_agents
    walls = _walled(*_sides(count, H, W, min_size, generator, device), H, W)
    top = density
    if min_density is not None:
        density = min_density + (density - min_density) * torch.rand(count, 1, 1, generator=generator, device=device)

    def draw(todo):
        b = torch.rand(len(todo), H, W, generator=generator, device=device) < (
            density[todo] if torch.is_tensor(density) else density)
        return b | walls[todo]

    return _place_agents(count, H, W, n, draw, generator, device, f"density={top}")


def sample_maze_instances(
    count: int,
    height: int,
    width: int,
    num_agents: int,
    density: float,
    generator: torch.Generator,
    device: torch.device | str = "cpu",
    *,
    min_size: int | None = None,
    min_density: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sample ``count`` random mazes with agents, as :func:`sample_random_instances` samples random grids.

    The generator of PRIMAL2 that POGEMA's ``mazes`` set was drawn with (pogema-toolbox's ``MazeGenerator``),
    batched over maps: walls run along the even rows and columns of an odd-sided walled map; each of
    ``area × density / k`` seeds, one after another, puts a pillar on a random even cell and walks ``k`` steps
    of two cells from it (``k`` uniform in 1..8 per map), walling each step that lands on a free cell; it goes
    straight on with weight 0.75–0.85 per map, each other way with the rest.

    Args:
        density: the largest seed density (POGEMA's ``obstacle_density``); each map's uniform in
            ``[min_density or 0, density]``. Walls cover at most about 40 % of a map (POGEMA's mazes: 0–41 %).
        min_size: mixed sizes, as for random grids; a map of an even side leaves its last row (column) blocked.
            None: every map is ``height × width`` (made odd the same way).

    Returns:
        ``blocked (count, H, W)`` bool, ``starts`` and ``goals`` ``(count, n, 2)`` long.
    """
    H, W, n = height, width, num_agents
    if not 0.0 <= density <= 1.0:
        raise ValueError(f"a maze's density is a seed density in [0, 1], got {density}")

    def draw(todo):
        k = len(todo)
        # odd sides, so that the walls' lattice of even rows and columns closes on the far ring
        mh, mw = (side - 1 + side % 2 for side in _sides(k, H, W, min_size, generator, device))
        low = 0.0 if min_density is None else min_density
        dens = low + (density - low) * torch.rand(k, generator=generator, device=device)
        steps = torch.randint(1, MAZE_STEPS + 1, (k,), generator=generator, device=device)
        straight = 0.75 + 0.1 * torch.rand(k, generator=generator, device=device)
        # One seed after another, as PRIMAL2's: event t of a map is its seed t // (steps + 1)'s pillar (t at a
        # multiple of steps + 1) or that seed's next step; the maps run side by side.
        events = (mh * mw * dens / steps).long() * (steps + 1)
        b = _walled(mh, mw, H, W)
        flat, base = b.view(-1), torch.arange(k, device=device) * H * W
        y = x = last = torch.zeros(k, dtype=torch.long, device=device)
        dy, dx = (torch.tensor(d, device=device) for d in ((0, 0, -2, 2), (-2, 2, 0, 0)))
        for t in range(int(events.max()) if k else 0):
            active, pillar = t < events, t % (steps + 1) == 0
            py = 2 * (torch.rand(k, generator=generator, device=device) * (mh // 2)).long()
            px = 2 * (torch.rand(k, generator=generator, device=device) * (mw // 2)).long()
            ny, nx = y.unsqueeze(-1) + dy, x.unsqueeze(-1) + dx  # (k, 4): the steps of two cells
            ok = (ny >= 0) & (ny < mh.view(-1, 1)) & (nx >= 0) & (nx < mw.view(-1, 1))
            same = torch.arange(4, device=device) == last.unsqueeze(-1)
            go = torch.multinomial(torch.where(same, straight.view(-1, 1), 1 - straight.view(-1, 1)) * ok, 1,
                                   generator=generator)[:, 0]
            ty, tx = ny.gather(1, go.view(-1, 1))[:, 0], nx.gather(1, go.view(-1, 1))[:, 0]
            step = active & ~pillar
            move = step & ~flat[base + ty * W + tx]
            flat[(base + py * W + px)[active & pillar]] = True
            flat[(base + ty * W + tx)[move]] = True
            flat[(base + (y + ty) // 2 * W + (x + tx) // 2)[move]] = True
            y = torch.where(pillar, py, torch.where(move, ty, y))
            x = torch.where(pillar, px, torch.where(move, tx, x))
            last = torch.where(pillar, -1, torch.where(step, go, last))
        return b

    return _place_agents(count, H, W, n, draw, generator, device, f"a maze density of up to {density}")


MAZE_STEPS = 8  #: the most two-cell steps of a maze's wall walk (pogema-toolbox's ``wall_components_max``)


def _sides(count, H, W, min_size, generator, device) -> list[torch.Tensor]:
    """Each map's height and width, uniform in ``[min_size, H]`` and ``[min_size, W]``; ``H`` and ``W`` at
    ``min_size=None``, drawing nothing (so the fixed-size stream stays the one it always was)."""
    if min_size is None:
        return [torch.full((count,), side, device=device) for side in (H, W)]
    return [torch.randint(min_size, side + 1, (count,), generator=generator, device=device) for side in (H, W)]


def _walled(h: torch.Tensor, w: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """``(k, H, W)``: True on the ring of each ``h × w`` map in the grid's top-left corner and beyond it."""
    rows, cols = torch.arange(H, device=h.device).view(1, H, 1), torch.arange(W, device=h.device).view(1, 1, W)
    h, w = h.view(-1, 1, 1), w.view(-1, 1, 1)
    return (rows == 0) | (cols == 0) | (rows >= h - 1) | (cols >= w - 1)


def _place_agents(count, H, W, n, draw, generator, device, what) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Maps from ``draw(todo)`` (redrawn while the largest free component has fewer than ``2n`` cells), then
    ``2n`` distinct starts and goals drawn uniformly from that component."""
    blocked = torch.empty(count, H, W, dtype=torch.bool, device=device)
    comp = torch.empty_like(blocked)
    todo = torch.arange(count, device=device)
    for _ in range(MAX_REDRAWS):
        b = draw(todo)
        c = largest_component(~b)
        blocked[todo], comp[todo] = b, c
        todo = todo[c.view(len(todo), -1).sum(1) < 2 * n]
        if not len(todo):
            break
    if len(todo):
        raise ValueError(
            f"{what} leaves fewer than {2 * n} connected free cells for "
            f"{n} agents' starts and goals in {MAX_REDRAWS} draws of a {H}x{W} grid; lower the density or the "
            f"agent count"
        )
    scores = torch.rand(count, H * W, generator=generator, device=device)
    scores = scores.masked_fill(~comp.view(count, -1), -1.0)
    cells = scores.topk(2 * n, dim=1).indices
    rc = torch.stack((cells // W, cells % W), dim=-1)
    return blocked, rc[:, :n], rc[:, n:]


# --------------------------------------------------------------------------- MovingAI benchmark files

_MAP_FREE, _MAP_BLOCKED = set(".GS"), set("@OTW")


def read_map(path: str | os.PathLike) -> np.ndarray:
    """Read a MovingAI ``.map`` file into a (H, W) bool grid (True = block)."""
    with open(path) as f:
        lines = [line.rstrip("\r\n") for line in f]
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0]] = parts[1]
        elif parts:
            raise ValueError(f"{path}: malformed header line {i + 1}: {lines[i]!r}")
        i += 1
    try:
        H, W = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise ValueError(f"{path}: header needs integer 'height' and 'width' lines before 'map'") from None
    rows = lines[i + 1 : i + 1 + H]
    if i >= len(lines) or len(rows) != H:
        raise ValueError(f"{path}: expected {H} map rows after 'map', found {len(rows)}")
    grid = np.zeros((H, W), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != W:
            raise ValueError(f"{path}: map row {r} has {len(row)} characters, expected {W}")
        for c, ch in enumerate(row):
            if ch in _MAP_BLOCKED:
                grid[r, c] = True
            elif ch not in _MAP_FREE:
                raise ValueError(f"{path}: unknown map character {ch!r} at row {r}, column {c}")
    return grid


def read_scen(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a MovingAI ``.scen`` file into ``starts`` and ``goals`` (k, 2) as (row, col).

    The file's x is the column and y the row. Its optimal_length column is the
    8-connected octile distance, not a 4-connected reference, so it is ignored.
    """
    with open(path) as f:
        lines = [line.rstrip("\r\n") for line in f if line.strip()]
    if not lines or not lines[0].startswith("version"):
        raise ValueError(f"{path}: a .scen file starts with a 'version' line")
    starts, goals = [], []
    for k, line in enumerate(lines[1:], start=2):
        cols = line.split("\t")
        if len(cols) != 9:
            raise ValueError(f"{path}: line {k} has {len(cols)} tab-separated columns, expected 9")
        try:
            sx, sy, gx, gy = (int(v) for v in cols[4:8])
        except ValueError:
            raise ValueError(f"{path}: line {k}: start/goal coordinates must be integers") from None
        starts.append((sy, sx))
        goals.append((gy, gx))
    if not starts:
        raise ValueError(f"{path}: no agents in scenario")
    return np.asarray(starts, dtype=np.int64), np.asarray(goals, dtype=np.int64)


def movingai_instance(
    map_path: str | os.PathLike, scen_path: str | os.PathLike, num_agents: int, first: int = 0
) -> Instance:
    """The instance made of agents ``first .. first + num_agents - 1`` of a scenario on its map."""
    grid = read_map(map_path)
    starts, goals = read_scen(scen_path)
    if first < 0 or first + num_agents > len(starts):
        raise ValueError(f"{scen_path}: asked for agents {first}..{first + num_agents - 1}, file has {len(starts)}")
    return validate_instance(grid, starts[first : first + num_agents], goals[first : first + num_agents])
