"""LaCAM* with PIBT's swap (:func:`solve_lacam_star`): a complete search whose first plan comes fast in crowds.

LaCAM (Okumura, AAAI 2023) searches joint configurations depth first and makes each successor lazily: PIBT fills
in every agent's next cell under a growing tree of "agent i goes to v" constraints, so one expansion costs one
PIBT call. pymapf's LaCAM (:func:`~mapf_torchrl.planners.pymapf.solve_suboptimal`) is that search with plain
PIBT, which deadlocks where two agents must pass each other in a corridor: on the POGEMA mazes it solves 0.60
of the 32-agent instances in 10 s where the published LaCAM solves all of them. This module ports the search of
Okumura's LaCAM3 (AAMAS 2024; github.com/Kei18/lacam3, MIT licence and source: ``mapf_torchrl/data/lacam3/``):

- PIBT with the swap operation of LaCAM* (IJCAI 2023): an agent that must pass a neighbour in a corridor pulls
  it along instead of pushing it back and forth;
- PIBT's dynamic priorities carried by the search nodes, and the random re-insertion of known nodes;
- LaCAM*'s refinement (``refine_iterations``): after the first plan the search goes on, rewires the explored
  graph's g-values (a Dijkstra pass on each rediscovered node) and prunes nodes whose f is no better.

Left out: LaCAM3's several PIBTs per expansion, its space-utilisation-optimisation guide and its refiner
threads. The search is seeded (``seed``): with ``refine_iterations`` binding before ``time_limit`` the plan is
the same on any machine.
"""

from __future__ import annotations

import random
import time
from collections import deque

import numpy as np
import torch

from ..envs.grid import bfs_distances, validate_instance
from .plan import Plan, PlanningError, _finish, _solved_plan, _validate_plan

_NONE = -1
#: LaCAM3's odds of re-entering a rediscovered configuration at the start instead, and, after the first plan,
#: of expanding a random node of OPEN (``RANDOM_INSERT_PROB1`` / ``PROB2``)
_RESTART_ODDS, _RANDOM_NODE_ODDS = 0.1, 0.01
#: the refinement iterations of the planner ``lacam_star`` (:func:`~mapf_torchrl.planners.solve`) after its first plan:
#: under 1 s at 64 agents in a 21 × 21 maze, and a tenth off the first plan's SOC there
LACAM_STAR_ITERATIONS = 8_000


def _graph(grid: np.ndarray):
    """Free cells numbered row-major, their 4-neighbours' numbers, and each number's ``(row, col)``."""
    H, W = grid.shape
    ids = np.full((H, W), _NONE, dtype=np.int64)
    free = np.argwhere(~grid)
    ids[free[:, 0], free[:, 1]] = np.arange(len(free))
    cells = [(int(r), int(c)) for r, c in free]
    neighbours = []
    for r, c in cells:
        near = [int(ids[nr, nc]) for nr, nc in ((r - 1, c), (r, c + 1), (r + 1, c), (r, c - 1))
                if 0 <= nr < H and 0 <= nc < W and ids[nr, nc] != _NONE]
        neighbours.append(near)
    return ids, cells, neighbours


class _PIBT:
    """LaCAM3's configuration generator: one PIBT step under constraints, with the swap operation."""

    def __init__(self, neighbours, dist, goals, rng: random.Random, swap: bool):
        self.neighbours, self.dist, self.goals, self.rng, self.swap = neighbours, dist, goals, rng, swap
        self.now = [_NONE] * len(neighbours)   # vertex -> agent there in Q_from
        self.next = [_NONE] * len(neighbours)  # vertex -> agent there in Q_to
        self.tie = [0.0] * len(neighbours)

    def step(self, q_from, q_to: list[int], order) -> bool:
        """Fill ``q_to``'s undecided agents (``-1``) in ``order``; ``False`` where no valid configuration results."""
        now, nxt = self.now, self.next
        ok = True
        for i, v in enumerate(q_from):
            now[v] = i
        for i, u in enumerate(q_to):
            if u == _NONE:
                continue
            j = now[u]
            if nxt[u] != _NONE or (j != _NONE and j != i and q_to[j] == q_from[i]):
                ok = False
                break
            nxt[u] = i
        if ok:
            for i in order:
                if q_to[i] == _NONE and not self._pibt(i, q_from, q_to):
                    ok = False
                    break
        for i, v in enumerate(q_from):
            now[v] = _NONE
            if q_to[i] != _NONE:
                nxt[q_to[i]] = _NONE
        return ok

    def _pibt(self, i: int, q_from, q_to) -> bool:
        now, nxt, tie, d = self.now, self.next, self.tie, self.dist[i]
        v = q_from[i]
        cands = self.neighbours[v] + [v]
        for u in cands:
            tie[u] = self.rng.random()
        cands.sort(key=lambda u: d[u] + tie[u])
        swapper = self._swap_partner(i, q_from, q_to, cands[0]) if self.swap else _NONE
        if swapper != _NONE:
            cands.reverse()
        for k, u in enumerate(cands):
            if nxt[u] != _NONE:
                continue
            j = now[u]
            if j != _NONE and q_to[j] == v:
                continue
            nxt[u] = i
            q_to[i] = u
            if j != _NONE and u != v and q_to[j] == _NONE and not self._pibt(j, q_from, q_to):
                continue
            if k == 0 and swapper != _NONE and q_to[swapper] == _NONE and nxt[v] == _NONE:
                nxt[v] = swapper  # pull the partner into the vertex this agent leaves
                q_to[swapper] = v
            return True
        nxt[v] = i
        q_to[i] = v
        return False

    def _swap_partner(self, i: int, q_from, q_to, best: int) -> int:
        now, v = self.now, q_from[i]
        j = now[best]
        if (j != _NONE and j != i and q_to[j] == _NONE and self._swap_required(i, j, v, q_from[j])
                and self._swap_possible(q_from[j], v)):
            return j
        if best != v:  # the clear operation of push and swap
            for u in self.neighbours[v]:
                k = now[u]
                if (k != _NONE and best != q_from[k] and self._swap_required(k, i, v, best)
                        and self._swap_possible(best, v)):
                    return k
        return _NONE

    def _corridor_exits(self, at: int, behind: int) -> tuple[int, int]:
        """How many ways lead on from ``at`` other than back to ``behind`` (dead ends holding their agent's
        goal do not count), and one of them."""
        now, neighbours, goals = self.now, self.neighbours, self.goals
        count, onward = len(neighbours[at]), _NONE
        for u in neighbours[at]:
            a = now[u]
            if u == behind or (len(neighbours[u]) == 1 and a != _NONE and goals[a] == u):
                count -= 1
            else:
                onward = u
        return count, onward

    def _swap_required(self, pusher: int, puller: int, v_pusher: int, v_puller: int) -> bool:
        dp = self.dist[pusher]
        while dp[v_puller] < dp[v_pusher]:
            count, onward = self._corridor_exits(v_puller, v_pusher)
            if count >= 2:
                return False  # the two can pass at v_puller
            if count <= 0:
                break
            v_pusher, v_puller = v_puller, onward
        dq = self.dist[puller]
        return dq[v_pusher] < dq[v_puller] and (dp[v_pusher] == 0 or dp[v_puller] < dp[v_pusher])

    def _swap_possible(self, v_pusher_origin: int, v_puller_origin: int) -> bool:
        v_pusher, v_puller = v_pusher_origin, v_puller_origin
        while v_puller != v_pusher_origin:
            count, onward = self._corridor_exits(v_puller, v_pusher)
            if count >= 2:
                return True
            if count <= 0:
                return False
            v_pusher, v_puller = v_puller, onward
        return False


class _Node:
    """A configuration of the search, its g-value, PIBT priorities, and its lazily grown constraint tree."""

    __slots__ = ("config", "parent", "neighbours", "g", "h", "f", "priorities", "order", "tree")

    def __init__(self, config: tuple, parent, g: int, h: int, dist):
        self.config, self.parent, self.g, self.h, self.f = config, parent, g, h, g + h
        self.neighbours: dict[_Node, None] = {}  # an ordered set: the rewiring visits them in a fixed order
        if parent is None:
            self.priorities = [dist[i][v] / 10_000 for i, v in enumerate(config)]
        else:
            self.neighbours[parent] = None
            parent.neighbours[self] = None
            self.priorities = [p + 1 if dist[i][v] else p - int(p)
                               for i, (v, p) in enumerate(zip(config, parent.priorities))]
        self.order = sorted(range(len(config)), key=lambda i: -self.priorities[i])
        self.tree = deque([((), ())])  # constraints: the agents pinned so far and their vertices


def solve_lacam_star(grid, starts, goals, time_limit: float | None = 10.0, *, seed: int = 0,
                     refine_iterations: int | None = None, swap: bool = True, max_iterations: int | None = None,
                     strict: bool = False) -> Plan:
    """LaCAM* with PIBT's swap: a valid plan, refined for ``refine_iterations`` or until ``time_limit``.

    Args:
        grid: 2-D array-like, 0 free / 1 block.
        starts: ``(row, col)`` per agent.
        goals: ``(row, col)`` per agent.
        time_limit: wall-clock budget in seconds, first plan and refinement together (``None``: unlimited; then
            bound ``refine_iterations``, as the refinement ends by itself only once it has exhausted the search).
        seed: PIBT's tie-breaks and the search's random choices.
        refine_iterations: search iterations after the first plan (LaCAM*); 0: the first plan; ``None``: until
            ``time_limit``.
        swap: PIBT's swap operation (off: LaCAM's plain PIBT).
        max_iterations: a cap on all search iterations, first plan included (``None``: none).
        strict: raise :class:`PlanningError` instead of warning when unsolved.

    Returns:
        A :class:`Plan` with algorithm ``"lacam_star"``, status ``"feasible"`` (the search's cost leaves an agent
        free while it waits on its goal, so even an exhausted search proves no SOC optimum); or, unsolved,
        ``"timeout"``, ``"expansion_limit"`` (``max_iterations``) or ``"infeasible"`` (the search exhausted: no
        plan exists).

    Raises:
        ValueError: invalid instance (a goal unreachable among them), ``max_iterations`` < 1 or
            ``refine_iterations`` < 0.
    """
    if max_iterations is not None and max_iterations < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
    if refine_iterations is not None and refine_iterations < 0:
        raise ValueError(f"refine_iterations must be at least 0, got {refine_iterations}")
    inst = validate_instance(grid, starts, goals)
    started = time.perf_counter()
    ids, cells, neighbours = _graph(inst.grid)
    start = tuple(int(ids[r, c]) for r, c in inst.starts)
    goal = tuple(int(ids[r, c]) for r, c in inst.goals)
    # every agent's BFS distances to its goal at once, read per vertex number
    fields = bfs_distances(torch.from_numpy(inst.grid)[None], torch.from_numpy(inst.goals)[None])[0]
    dist = fields[:, [r for r, _ in cells], [c for _, c in cells]].tolist()
    n = len(start)
    rng = random.Random(seed)
    pibt = _PIBT(neighbours, dist, goal, rng, swap)

    def cost(a, b) -> int:
        return sum(1 for u, v, g in zip(a, b, goal) if u != g or v != g)

    def heuristic(config) -> int:
        return sum(d[v] for d, v in zip(dist, config))

    root = _Node(start, None, 0, heuristic(start), dist)
    explored = {start: root}
    open_ = deque([root])
    found: _Node | None = None
    iterations = first = 0

    def rewire(frm: _Node, to: _Node) -> None:
        frm.neighbours[to] = None
        queue = deque([frm])
        while queue:
            a = queue.popleft()
            for b in a.neighbours:
                g = a.g + cost(a.config, b.config)
                if g < b.g:
                    b.g, b.f, b.parent = g, g + b.h, a
                    queue.append(b)
                    if found is not None and b.f < found.f:
                        open_.appendleft(b)

    while open_:
        if time_limit is not None and time.perf_counter() - started > time_limit:
            break
        if max_iterations is not None and iterations >= max_iterations:
            break
        if found is not None and refine_iterations is not None and iterations - first >= refine_iterations:
            break
        iterations += 1
        node = open_[0]
        if found is not None and rng.random() < _RANDOM_NODE_ODDS:
            node = open_[rng.randrange(len(open_))]
        if found is not None and node.f >= found.f:
            open_.popleft()
            continue
        if found is None and node.config == goal:
            found, first = node, iterations
            continue
        if not node.tree:
            open_.popleft()
            continue
        who, where = node.tree.popleft()
        if len(who) < n:
            i = node.order[len(who)]
            options = neighbours[node.config[i]] + [node.config[i]]
            rng.shuffle(options)
            node.tree.extend((who + (i,), where + (u,)) for u in options)
        q_to = [_NONE] * n
        for i, u in zip(who, where):
            q_to[i] = u
        if not pibt.step(node.config, q_to, node.order):
            continue
        config = tuple(q_to)
        known = explored.get(config)
        if known is not None:
            rewire(node, known)
            open_.appendleft(known if rng.random() >= _RESTART_ODDS else root)
        else:
            child = _Node(config, node, node.g + cost(node.config, config), heuristic(config), dist)
            explored[config] = child
            open_.appendleft(child)

    runtime = time.perf_counter() - started
    if found is None:
        if not open_:
            status, reason = "infeasible", f"lacam_star exhausted the configuration space after {iterations} iterations"
        elif max_iterations is not None and iterations >= max_iterations:
            status = "expansion_limit"
            reason = f"lacam_star hit its limit of {max_iterations} iterations without a plan"
        else:
            status, reason = "timeout", f"lacam_star hit its time limit of {time_limit:g} s without a plan"
        return _finish(Plan(status, "lacam_star", reason, runtime), strict, "solve_lacam_star")
    configs = []
    node = found
    while node is not None:
        configs.append(node.config)
        node = node.parent
    configs.reverse()
    paths = [[cells[c[i]] for c in configs] for i in range(n)]
    try:
        _validate_plan(inst, paths)
    except ValueError as error:
        raise PlanningError(f"lacam_star returned an invalid plan: {error}") from None
    settled = "until the search exhausted" if not open_ else f"for {iterations - first} iterations"
    reason = f"lacam_star found a valid plan after {first} iterations, refined {settled}"
    return _solved_plan("feasible", "lacam_star", reason, runtime, paths, len(explored))
