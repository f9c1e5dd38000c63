"""Classical MAPF baselines: optimal CBS, fast suboptimal solvers, an exact joint-space search.

Every solver takes the project's instance format (a 0/1 grid and ``(row, col)``
starts and goals, validated by :func:`~mapf_torchrl.envs.grid.validate_instance`)
and returns a :class:`Plan`. Costs follow the standard MAPF definitions, the same
ones :mod:`mapf_torchrl.metrics` reads off the environment:

* an agent's cost is the last timestep at which it arrives at its goal (waiting
  on the goal is free unless the agent leaves it again later);
* ``sum_of_costs`` sums that over agents, ``makespan`` is its maximum.

Plans are replayable in :class:`~mapf_torchrl.envs.MAPFEnv` with
:func:`plan_to_actions` / :func:`plan_to_joint_actions`.

Failure policy: a solver that runs out of time (or another budget) does **not**
raise. It returns a :class:`Plan` with ``solved == False``, a ``status`` naming
the budget (``"timeout"``, ``"expansion_limit"``, …) and a ``reason`` naming the
limit, and emits a :class:`PlanningWarning`. That keeps batch evaluation going
while still being loud; pass ``strict=True`` to get a :class:`PlanningError`
instead, or filter :class:`PlanningWarning` to silence it.
"""

from __future__ import annotations

import dataclasses
import heapq
import inspect
import math
import re
import time
import warnings
from itertools import count
from typing import Sequence

import torch

from .envs.dynamics import (
    ACTION_DELTAS,
    NUM_ACTIONS,
    STAY,
    encode_joint_action,
    joint_action_table,
    resolve_moves,
)
from .envs.grid import Instance, bfs_distance_map, validate_instance

__all__ = [
    "STATUSES",
    "Plan",
    "PlanningError",
    "PlanningWarning",
    "exhaustive_optimal",
    "path_costs",
    "plan_to_actions",
    "plan_to_joint_actions",
    "solve_optimal",
    "solve_suboptimal",
    "validate_plan",
]

Cell = tuple[int, int]

#: Every ``Plan.status``. The first two carry a plan; the others explain why there is none.
#: ``optimal``: proven SOC-optimal; ``feasible``: valid, not proven optimal;
#: ``timeout``: the time limit ran out; ``expansion_limit``: the node budget ran out;
#: ``step_limit``: :func:`exhaustive_optimal` could not prove the optimum within ``max_steps``;
#: ``infeasible``: a complete search proved there is no plan; ``failed``: an incomplete solver gave up.
STATUSES = ("optimal", "feasible", "timeout", "expansion_limit", "step_limit", "infeasible", "failed")
_SOLVED = ("optimal", "feasible")

#: Default CBS node budget: large enough that ``time_limit`` is the cap that binds in practice.
DEFAULT_CBS_EXPANSIONS = 10**9

_ACTION_OF_DELTA = {delta: action for action, delta in enumerate(ACTION_DELTAS)}


class PlanningWarning(UserWarning):
    """A solver returned without a plan (time limit, node budget, infeasible instance)."""


class PlanningError(RuntimeError):
    """An unsolved plan under ``strict=True``, or a solver whose output fails validation (a solver bug)."""


@dataclasses.dataclass(frozen=True)
class Plan:
    """A solver's result.

    Attributes:
        status: one of :data:`STATUSES`.
        algorithm: ``"cbs"``, ``"lacam"``, ``"exhaustive"``, …
        reason: human-readable account of the status (names the limit on failure).
        runtime_s: wall-clock seconds spent solving.
        sum_of_costs: Σ over agents of its last arrival step; ``None`` without a plan.
        makespan: the largest last arrival step; ``None`` without a plan.
        paths: ``paths[i][t]`` is agent ``i``'s ``(row, col)`` at step ``t``, in agent
            order; index 0 is the start, each path ends on its goal at the agent's
            cost (the agent waits there afterwards). ``None`` without a plan.
        expansions: search nodes expanded (solver-specific; 0 if unknown).
    """

    status: str
    algorithm: str
    reason: str
    runtime_s: float
    sum_of_costs: int | None = None
    makespan: int | None = None
    paths: list[list[Cell]] | None = dataclasses.field(default=None, hash=False)
    expansions: int = 0

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"unknown plan status {self.status!r}; expected one of {STATUSES}")

    @property
    def solved(self) -> bool:
        """True when the plan carries valid paths (status ``optimal`` or ``feasible``)."""
        return self.status in _SOLVED

    @property
    def optimal(self) -> bool:
        """True when the plan is proven sum-of-costs optimal."""
        return self.status == "optimal"

    @property
    def num_agents(self) -> int:
        return len(self.paths) if self.paths is not None else 0

    def actions(self) -> torch.Tensor:
        """Per-agent action ids ``(makespan, n)``; see :func:`plan_to_actions`."""
        return plan_to_actions(self._require_paths())

    def joint_actions(self) -> torch.Tensor:
        """Joint action ids ``(makespan,)`` for :class:`~mapf_torchrl.envs.MAPFEnv`."""
        return plan_to_joint_actions(self._require_paths())

    def _require_paths(self) -> list[list[Cell]]:
        if self.paths is None:
            raise ValueError(f"plan has no paths (status {self.status!r}: {self.reason})")
        return self.paths


# --------------------------------------------------------------------------- plan utilities


def _trim(path: list[Cell]) -> list[Cell]:
    """Drop trailing waits on the final cell (the agent parks there anyway)."""
    end = len(path) - 1
    while end > 0 and path[end] == path[end - 1]:
        end -= 1
    return path[: end + 1]


def path_costs(paths: Sequence[Sequence[Cell]]) -> list[int]:
    """Each agent's MAPF cost: the last step it arrives at its final cell (trailing waits free)."""
    return [len(_trim([tuple(c) for c in p])) - 1 for p in paths]


def _check_paths(paths) -> list[list[Cell]]:
    if isinstance(paths, Plan):
        paths = paths._require_paths()
    out = []
    for i, p in enumerate(paths):
        cells = [tuple(int(v) for v in c) for c in p]
        if not cells:
            raise ValueError(f"agent {i} has an empty path")
        if any(len(c) != 2 for c in cells):
            raise ValueError(f"agent {i}: path cells must be (row, col) pairs")
        for t in range(len(cells) - 1):
            (r0, c0), (r1, c1) = cells[t], cells[t + 1]
            if abs(r1 - r0) + abs(c1 - c0) > 1:
                raise ValueError(
                    f"agent {i}: step {t} -> {t + 1} goes {cells[t]} -> {cells[t + 1]}, "
                    f"which is neither a wait nor a 4-connected move"
                )
        out.append(cells)
    if not out:
        raise ValueError("a plan needs at least one agent path")
    return out


def plan_to_actions(paths) -> torch.Tensor:
    """Per-agent action ids that replay a plan.

    Args:
        paths: a :class:`Plan` or one sequence of ``(row, col)`` cells per agent.

    Returns:
        LongTensor ``(T, n)`` with ``T`` = the longest path minus one (the
        makespan of a trimmed plan); shorter paths are padded with stay (4).

    Raises:
        ValueError: a path is empty or has consecutive cells that are neither
            equal nor 4-adjacent.
    """
    cells = _check_paths(paths)
    T = max(len(p) for p in cells) - 1
    actions = torch.full((T, len(cells)), STAY, dtype=torch.long)
    for i, p in enumerate(cells):
        for t in range(len(p) - 1):
            actions[t, i] = _ACTION_OF_DELTA[(p[t + 1][0] - p[t][0], p[t + 1][1] - p[t][1])]
    return actions


def plan_to_joint_actions(paths) -> torch.Tensor:
    """Joint action ids ``(T,)`` (agent 0 least significant) that replay a plan in ``MAPFEnv``."""
    return encode_joint_action(plan_to_actions(paths))


def validate_plan(grid, starts, goals, paths) -> None:
    """Check a plan against its instance under the classic MAPF rules.

    Paths are padded by waiting on their last cell. Checked: one path per agent,
    starts and goals, free in-grid cells, unit moves, no vertex conflicts and no
    swaps (following and rotations are allowed, as in
    :mod:`mapf_torchrl.envs.dynamics`).

    Raises:
        ValueError: naming the first problem found.
    """
    _validate_plan(validate_instance(grid, starts, goals), paths)


def _validate_plan(inst: Instance, paths) -> None:
    cells = _check_paths(paths)
    n = inst.num_agents
    if len(cells) != n:
        raise ValueError(f"plan has {len(cells)} paths for {n} agents")
    H, W = inst.shape
    for i, p in enumerate(cells):
        if p[0] != tuple(inst.starts[i].tolist()):
            raise ValueError(f"agent {i} path starts at {p[0]}, not at its start {tuple(inst.starts[i].tolist())}")
        if p[-1] != tuple(inst.goals[i].tolist()):
            raise ValueError(f"agent {i} path ends at {p[-1]}, not at its goal {tuple(inst.goals[i].tolist())}")
        for t, (r, c) in enumerate(p):
            if not (0 <= r < H and 0 <= c < W) or inst.grid[r, c]:
                raise ValueError(f"agent {i} is on a block or off the grid at step {t}: {(r, c)}")
    T = max(len(p) for p in cells)
    at = lambda p, t: p[t] if t < len(p) else p[-1]  # noqa: E731
    for t in range(T):
        now = {}
        for i, p in enumerate(cells):
            cell = at(p, t)
            if cell in now:
                raise ValueError(f"vertex conflict: agents {now[cell]} and {i} both at {cell} at step {t}")
            now[cell] = i
        if t + 1 < T:
            for i, p in enumerate(cells):
                nxt = at(p, t + 1)
                j = now.get(nxt)
                if j is not None and j != i and at(cells[j], t + 1) == at(p, t) and nxt != at(p, t):
                    raise ValueError(f"swap conflict: agents {i} and {j} exchange {at(p, t)} and {nxt} at step {t + 1}")


def _finish(plan: Plan, strict: bool, caller: str) -> Plan:
    if not plan.solved:
        message = f"{caller}: {plan.status}: {plan.reason}"
        if strict:
            raise PlanningError(message)
        warnings.warn(message, PlanningWarning, stacklevel=3)
    return plan


def _solved_plan(status: str, algorithm: str, reason: str, runtime: float, paths, expansions: int) -> Plan:
    paths = [_trim(p) for p in _check_paths(paths)]
    costs = [len(p) - 1 for p in paths]
    return Plan(status, algorithm, reason, runtime, sum(costs), max(costs), paths, int(expansions))


# --------------------------------------------------------------------------- pymapf solvers


def _pymapf_problem(inst: Instance):
    import pymapf

    grid = pymapf.GridMap(inst.grid.astype(int).tolist())
    agents = [
        pymapf.Agent(f"a{i}", (int(s[0]), int(s[1])), (int(g[0]), int(g[1])))
        for i, (s, g) in enumerate(zip(inst.starts, inst.goals))
    ]
    return pymapf.MAPFProblem(grid, agents)


class _FailureRecorder:
    """pymapf observer keeping only the solver's ``failed`` reason (pymapf returns bare ``None``)."""

    def __init__(self):
        self.reason: str | None = None

    def __call__(self, event) -> None:
        if event.kind == "failed":
            self.reason = str(event.get("reason", ""))


def _failure_status(reason: str | None, runtime: float, time_limit, max_expansions, complete: bool) -> str:
    text = (reason or "").lower()
    if "time limit" in text or (reason is None and time_limit is not None and runtime >= time_limit):
        return "timeout"
    if "expansion limit" in text:
        return "expansion_limit"
    found = re.search(r"exhausted after (\d+) expansions", text)
    if found and isinstance(max_expansions, int) and int(found.group(1)) >= max_expansions:
        return "expansion_limit"
    if complete and ("exhausted" in text or "no individual path" in text or "cannot reach" in text):
        return "infeasible"
    return "failed"


def _run_pymapf(inst: Instance, algorithm: str, solver_kwargs: dict):
    import pymapf

    solver = pymapf.get_solver(algorithm, **solver_kwargs)
    recorder = _FailureRecorder()
    started = time.perf_counter()
    solution = solver.solve(_pymapf_problem(inst), observer=recorder)
    runtime = time.perf_counter() - started
    paths = None if solution is None else [solution.paths[f"a{i}"] for i in range(inst.num_agents)]
    return solution, paths, recorder.reason, runtime


def solve_optimal(
    grid,
    starts,
    goals,
    time_limit: float | None = 30.0,
    max_expansions: int = DEFAULT_CBS_EXPANSIONS,
    *,
    strict: bool = False,
) -> Plan:
    """Sum-of-costs optimal plan by pymapf's Conflict-Based Search.

    Args:
        grid: 2-D array-like, 0 free / 1 block.
        starts: ``(row, col)`` per agent.
        goals: ``(row, col)`` per agent.
        time_limit: wall-clock budget in seconds (``None``: unlimited). CBS is
            exponential in the number of conflicts; this is the cap that binds.
        max_expansions: constraint-tree node budget (generous by default).
        strict: raise :class:`PlanningError` instead of warning when unsolved.

    Returns:
        A :class:`Plan`: status ``"optimal"``; or, without raising, ``"timeout"``
        (reason names the limit), ``"expansion_limit"`` or ``"infeasible"`` with
        ``solved == False`` and a :class:`PlanningWarning`. CBS cannot prove
        infeasibility in general (its constraint tree is unbounded), so a jointly
        unsolvable instance runs to the time limit and reports ``"timeout"``;
        :func:`exhaustive_optimal` decides such tiny instances exactly.

    Raises:
        ValueError: invalid instance (from :func:`validate_instance`).
    """
    inst = validate_instance(grid, starts, goals)
    kwargs = dict(max_expansions=int(max_expansions), time_limit=time_limit)
    solution, paths, why, runtime = _run_pymapf(inst, "cbs", kwargs)
    if solution is not None:
        _validate_plan(inst, paths)
        reason = f"CBS proved optimality after {solution.expansions} expansions"
        plan = _solved_plan("optimal", "cbs", reason, runtime, paths, solution.expansions)
        if plan.sum_of_costs != solution.sum_of_costs:
            raise PlanningError(f"CBS reported SOC {solution.sum_of_costs}, its paths cost {plan.sum_of_costs}")
        return plan
    status = _failure_status(why, runtime, time_limit, max_expansions, complete=True)
    if status == "timeout":
        reason = f"CBS hit its time limit of {time_limit:g} s before proving an optimal plan ({why})"
    elif status == "expansion_limit":
        reason = f"CBS hit its expansion limit of {max_expansions} nodes ({why})"
    else:
        reason = f"CBS found no plan: {why}"
    return _finish(Plan(status, "cbs", reason, runtime), strict, "solve_optimal")


def suboptimal_solvers() -> list[str]:
    """The pymapf solvers :func:`solve_suboptimal` accepts: all but CBS, sorted."""
    import pymapf

    return sorted(set(pymapf.available_solvers()) - {"cbs"})


def solve_suboptimal(
    grid,
    starts,
    goals,
    algorithm: str = "lacam",
    time_limit: float | None = 10.0,
    *,
    strict: bool = False,
    **solver_kwargs,
) -> Plan:
    """A fast, valid but not necessarily optimal plan, for when CBS cannot finish.

    Args:
        grid: 2-D array-like, 0 free / 1 block.
        starts: ``(row, col)`` per agent.
        goals: ``(row, col)`` per agent.
        algorithm: a pymapf solver name: ``"lacam"`` (complete, fast), ``"lns"``,
            ``"pibt"``, ``"prioritized"``, ``"wcbs"``.
        time_limit: wall-clock budget in seconds (``None``: unlimited), passed on
            when the solver takes one (``"prioritized"`` does not).
        strict: raise :class:`PlanningError` instead of warning when unsolved.
        **solver_kwargs: forwarded to the pymapf solver (e.g. ``seed``, ``anytime``).

    Returns:
        A :class:`Plan` with status ``"feasible"``, or an unsolved one
        (``"timeout"``, ``"expansion_limit"``, ``"infeasible"``, ``"failed"``)
        with a :class:`PlanningWarning`.

    Raises:
        ValueError: invalid instance or unknown algorithm.
        PlanningError: the solver returned an invalid plan (a solver bug).
    """
    import pymapf

    inst = validate_instance(grid, starts, goals)
    name = algorithm.lower()
    if name == "cbs":
        raise ValueError("CBS is optimal: use solve_optimal")
    if name not in suboptimal_solvers():
        raise ValueError(f"unknown algorithm {algorithm!r}; available: {suboptimal_solvers()}")
    params = inspect.signature(type(pymapf.get_solver(name)).__init__).parameters
    if "time_limit" in params:
        solver_kwargs.setdefault("time_limit", time_limit)
    solution, paths, why, runtime = _run_pymapf(inst, name, solver_kwargs)
    if solution is not None:
        try:
            _validate_plan(inst, paths)
        except ValueError as error:
            raise PlanningError(f"{name} returned an invalid plan: {error}") from None
        reason = f"{name} found a valid plan (optimality not proven)"
        return _solved_plan("feasible", name, reason, runtime, paths, solution.expansions)
    limit = solver_kwargs.get("time_limit")
    budget = solver_kwargs.get("max_expansions", getattr(params.get("max_expansions"), "default", None))
    status = _failure_status(why, runtime, limit, budget, complete=name == "lacam")
    if status == "timeout":
        reason = f"{name} hit its time limit of {limit:g} s without a plan ({why})"
    elif status == "expansion_limit":  # pymapf's LaCAM words this as "exhausted after N expansions"
        reason = f"{name} hit its expansion limit of {budget} nodes without a plan ({why})"
    else:
        reason = f"{name} found no plan: {why}"
    return _finish(Plan(status, name, reason, runtime), strict, "solve_suboptimal")


# --------------------------------------------------------------------------- exact joint-space search

#: Largest agent count :func:`exhaustive_optimal` accepts (5ⁿ joint actions per expansion).
EXHAUSTIVE_MAX_AGENTS = 4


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
    configurations = math.perm(free, n)
    if n > EXHAUSTIVE_MAX_AGENTS or configurations > max_configurations:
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
