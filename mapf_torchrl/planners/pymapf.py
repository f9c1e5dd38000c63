"""The pymapf adapters: optimal CBS (:func:`solve_optimal`) and its fast suboptimal solvers (:func:`solve_suboptimal`).

:func:`solve_prioritized_farthest` is pymapf's prioritized planning in another fixed order: the agent with
the furthest to go first.

Each runs one pymapf solver on a validated instance, checks the paths it returns
(:func:`~mapf_torchrl.planners.plan.validate_plan`) and reports the result, or the budget it ran out of,
as a :class:`~mapf_torchrl.planners.plan.Plan` (see that module for the failure policy).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import time
import warnings

import numpy as np

from ..envs.grid import Instance, bfs_distance_map, validate_instance
from .plan import Plan, PlanningError, PlanningWarning, _finish, _solved_plan, _validate_plan

#: Default CBS node budget: large enough that ``time_limit`` is the cap that binds in practice.
DEFAULT_CBS_EXPANSIONS = 10**9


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


#: the seeded LaCAM searches :func:`solve_lacam_restarts` keeps the cheapest of
LACAM_RESTARTS = 16


def solve_lacam_restarts(grid, starts, goals, time_limit: float | None = 10.0, *, restarts: int = LACAM_RESTARTS,
                         strict: bool = False) -> Plan:
    """The cheapest of ``restarts`` LaCAM plans, one per PIBT seed ``0 … restarts - 1``.

    LaCAM's first plan is a depth-first path through the configuration graph and can cost many times the
    optimum (long detours in crowded mazes). pymapf's ``anytime=True`` restarts until a wall-clock budget is
    spent, so its plan depends on the machine's speed; a fixed number of seeded restarts gives the same
    plan on any machine (unless one search hits ``time_limit``, each search's own limit). On random mazes with
    16 to 48 agents, 16 restarts cut the sum of costs by a fifth to a third (``benchmarks/lacam_restarts.py``).

    Returns:
        A :class:`Plan` with algorithm ``"lacam_restarts"``: the cheapest feasible one (its runtime all the
        searches'), or the first search's unsolved one.
    """
    if restarts < 1:
        raise ValueError(f"restarts must be at least 1, got {restarts}")
    with warnings.catch_warnings():  # one warning for the whole, not one per search
        warnings.simplefilter("ignore", PlanningWarning)
        found = [solve_suboptimal(grid, starts, goals, "lacam", time_limit, seed=seed) for seed in range(restarts)]
    solved = [p for p in found if p.solved]
    plan = min(solved, key=lambda p: p.sum_of_costs) if solved else found[0]
    reason = (f"the cheapest of {len(solved)} LaCAM plans (PIBT seeds 0-{restarts - 1})" if solved
              else plan.reason.replace("lacam", "lacam_restarts", 1))
    plan = dataclasses.replace(plan, algorithm="lacam_restarts", reason=reason,
                               runtime_s=sum(p.runtime_s for p in found), expansions=sum(p.expansions for p in found))
    return _finish(plan, strict, "solve_lacam_restarts")


def farthest_first(inst: Instance) -> np.ndarray:
    """The agents by decreasing BFS distance from start to goal, ties by index (a stable sort)."""
    to_go = [bfs_distance_map(inst.grid, goal)[tuple(start)] for start, goal in zip(inst.starts, inst.goals)]
    return np.argsort(-np.asarray(to_go), kind="stable")


def solve_prioritized_farthest(grid, starts, goals, time_limit: float | None = None, *, strict: bool = False) -> Plan:
    """Prioritized planning with the furthest to go first: each agent plans around those further from their goals.

    A fixed priority an agent's view can show (the ``fov`` windows carry each neighbour's distance to go), where
    pymapf's ``"prioritized"`` plans in index order. The agents are renumbered by :func:`farthest_first`,
    planned, and the paths handed back in the instance's order. ``time_limit`` is unused (as ``"prioritized"``).

    Returns:
        A :class:`Plan` with algorithm ``"prioritized_farthest"``, status ``"feasible"`` or unsolved.
    """
    inst = validate_instance(grid, starts, goals)
    order = farthest_first(inst)
    plan = solve_suboptimal(inst.grid, inst.starts[order], inst.goals[order], "prioritized", time_limit,
                            strict=strict)
    paths = None if plan.paths is None else [plan.paths[k] for k in np.argsort(order)]
    reason = plan.reason.replace("prioritized", "prioritized_farthest", 1)
    return dataclasses.replace(plan, algorithm="prioritized_farthest", reason=reason, paths=paths)
