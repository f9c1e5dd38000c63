"""The exact joint-space search: :func:`exhaustive_optimal`, an independent SOC-optimal reference on tiny instances.

Built on the project's own dynamics (:func:`~mapf_torchrl.envs.dynamics.resolve_moves`), not on pymapf,
so it checks CBS rather than repeating it; it also decides infeasibility, which CBS cannot.
"""

from __future__ import annotations

import heapq
import math
import time
from itertools import count

import torch

from ..envs.dynamics import NUM_ACTIONS, joint_action_table, resolve_moves
from ..envs.grid import bfs_distance_map, validate_instance
from .plan import Plan, PlanningError, _finish, _solved_plan

#: Largest agent count :func:`exhaustive_optimal` accepts (5ⁿ joint actions per expansion).
EXHAUSTIVE_MAX_AGENTS = 4


def joint_configurations(grid, num_agents: int) -> int:
    """The joint configurations of ``num_agents`` agents on ``grid`` (bool, True = block): free cells permute n."""
    return math.perm(int((~grid).sum()), num_agents)


def exhaustive_fits(grid, num_agents: int, max_configurations: int) -> bool:
    """Whether :func:`exhaustive_optimal` takes an instance: at most :data:`EXHAUSTIVE_MAX_AGENTS` agents and
    ``max_configurations`` joint configurations."""
    return num_agents <= EXHAUSTIVE_MAX_AGENTS and joint_configurations(grid, num_agents) <= max_configurations


def exhaustive_optimal(
    grid,
    starts,
    goals,
    max_steps: int = 64,
    *,
    max_configurations: int = 20_000,
    use_heuristic: bool = True,
    strict: bool = False,
) -> Plan:
    """Exact SOC-optimal plan by best-first search of the joint state space.

    An independent reference for CBS on tiny instances, built on the project's
    own dynamics: the successors of a configuration are the distinct outcomes of
    :func:`~mapf_torchrl.envs.dynamics.resolve_moves` over all 5ⁿ joint actions.

    A state is ``(positions, deferred)`` where ``deferred[i]`` counts agent
    ``i``'s waits on its goal since its last arrival. A step costs 1 per agent
    that does not stay on its goal; an agent leaving its goal also pays its
    deferred waits. The path cost to a state with every agent home is then
    exactly Σ last arrival steps. The search is A* with Σ BFS distances to goals,
    a consistent heuristic (``use_heuristic=False`` gives plain Dijkstra).

    Args:
        grid: 2-D array-like, 0 free / 1 block.
        starts: ``(row, col)`` per agent.
        goals: ``(row, col)`` per agent.
        max_steps: depth bound. Every step before all agents are home costs at
            least 1, so the bound never cuts a plan of SOC ≤ ``max_steps``; a
            plan found above it is returned only if nothing was cut.
        max_configurations: refuse instances with more joint configurations
            (free cells permute n) than this.
        use_heuristic: A* (True) or Dijkstra (False); the optimal SOC is the same.
        strict: raise :class:`PlanningError` instead of warning when unsolved.

    Returns:
        A :class:`Plan` with status ``"optimal"`` (algorithm ``"exhaustive"``), or
        ``"infeasible"`` (the goal configuration is unreachable, proven by
        exhausting the configuration graph) / ``"step_limit"`` (optimum not proven
        within ``max_steps``), unsolved, with a :class:`PlanningWarning`.

    Raises:
        ValueError: invalid instance, or one too large for this search.
    """
    inst = validate_instance(grid, starts, goals)
    n, (H, W) = inst.num_agents, inst.shape
    free = int((~inst.grid).sum())
    configurations = joint_configurations(inst.grid, n)
    if not exhaustive_fits(inst.grid, n, max_configurations):
        raise ValueError(
            f"exhaustive_optimal is for tiny instances: {n} agents on {free} free cells make "
            f"{configurations} joint configurations (limit {max_configurations}, at most "
            f"{EXHAUSTIVE_MAX_AGENTS} agents); use solve_optimal"
        )
    if max_steps < 0:
        raise ValueError(f"max_steps must be >= 0, got {max_steps}")
    started = time.perf_counter()

    goal = tuple(int(r) * W + int(c) for r, c in inst.goals)
    start = tuple(int(r) * W + int(c) for r, c in inst.starts)
    dist = [bfs_distance_map(inst.grid, g).reshape(-1) for g in inst.goals]
    h = (lambda cfg: sum(int(dist[i][cell]) for i, cell in enumerate(cfg))) if use_heuristic else (lambda cfg: 0)

    joint = joint_action_table(n)
    blocked = torch.as_tensor(inst.grid).unsqueeze(0).expand(NUM_ACTIONS**n, H, W)
    successors_of: dict[tuple[int, ...], list[tuple[int, ...]]] = {}

    def successors(cfg: tuple[int, ...]) -> list[tuple[int, ...]]:
        if cfg not in successors_of:
            pos = torch.tensor([(c // W, c % W) for c in cfg], dtype=torch.long)
            new, _ = resolve_moves(pos.expand(len(joint), n, 2), joint, blocked)
            flat = (new[..., 0] * W + new[..., 1]).tolist()
            successors_of[cfg] = sorted(set(map(tuple, flat)))
        return successors_of[cfg]

    root = (start, (0,) * n)
    best = {root: 0}
    depth = {root: 0}
    parent: dict = {root: None}
    tie = count()
    heap = [(h(start), 0, next(tie), root)]
    cut = False
    expansions = 0
    found = None
    while heap:
        f, g, _, state = heapq.heappop(heap)
        if g > best[state]:
            continue
        cfg, deferred = state
        if cfg == goal:
            found = (state, g)
            break
        expansions += 1
        if depth[state] >= max_steps:
            cut = True
            continue
        for nxt in successors(cfg):
            cost, new_deferred = 0, []
            for i in range(n):
                home_before, home_after = cfg[i] == goal[i], nxt[i] == goal[i]
                if home_before and home_after:
                    new_deferred.append(deferred[i] + 1)
                else:
                    cost += 1 + (deferred[i] if home_before else 0)
                    new_deferred.append(0)
            child = (nxt, tuple(new_deferred))
            ng = g + cost
            if ng < best.get(child, math.inf):
                best[child], depth[child], parent[child] = ng, depth[state] + 1, state
                heapq.heappush(heap, (ng + h(nxt), ng, next(tie), child))
    runtime = time.perf_counter() - started

    if found is not None and (found[1] <= max_steps or not cut):
        state, soc = found
        configs = []
        while state is not None:
            configs.append(state[0])
            state = parent[state]
        configs.reverse()
        paths = [[(cfg[i] // W, cfg[i] % W) for cfg in configs] for i in range(n)]
        reason = f"exhaustive joint-space search proved optimality after {expansions} expansions"
        plan = _solved_plan("optimal", "exhaustive", reason, runtime, paths, expansions)
        if plan.sum_of_costs != soc:  # the accounting above and the path definition must agree
            raise PlanningError(f"exhaustive search cost {soc} but its paths cost {plan.sum_of_costs}")
        return plan
    if found is None and cut:
        # Cut by the depth bound: tell "no plan at all" from "plan too long" by
        # plain reachability of the goal configuration (finite, so it ends).
        seen, frontier = {start}, [start]
        while frontier and goal not in seen:
            frontier = [nxt for cfg in frontier for nxt in successors(cfg) if nxt not in seen and not seen.add(nxt)]
        cut = goal in seen
        runtime = time.perf_counter() - started
    if cut:
        plan = Plan("step_limit", "exhaustive",
                    f"no plan proven optimal within max_steps={max_steps} joint steps; raise max_steps", runtime,
                    expansions=expansions)
    else:
        plan = Plan("infeasible", "exhaustive",
                    f"no joint plan exists: all {len(successors_of)} reachable configurations explored", runtime,
                    expansions=expansions)
    return _finish(plan, strict, "exhaustive_optimal")
