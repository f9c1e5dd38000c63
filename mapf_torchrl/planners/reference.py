"""Reference plans: a chain of planners, each tried where the ones before it found no plan.

The one home of "try CBS, fall back": :func:`reference_plan` serves one instance (greedy evaluation's
:class:`~mapf_torchrl.evaluation.OptimumCache`: CBS, then the ``reference_fallback``), :func:`chain_plans`
a whole set, one planner at a time (the POGEMA protocol's ``reference=auto`` of
:mod:`mapf_torchrl.benchmark`: the exact search, CBS or LaCAM, then LaCAM, through its disk cache and
worker processes). :func:`solve` runs any planner by name; :func:`cached_plan_path` is where the plan cache
that both share keeps a plan (by instance hash, planner and limit).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .exact import exhaustive_optimal
from .lacam import LACAM_STAR_ITERATIONS, solve_lacam_star
from .plan import Plan
from .pymapf import solve_lacam_restarts, solve_optimal, solve_prioritized_farthest, solve_suboptimal


def solve(grid, starts, goals, algorithm: str, time_limit: float | None = 10.0, *, max_steps: int = 64,
          max_configurations: int = 20_000) -> Plan:
    """``algorithm``'s plan, its :class:`~mapf_torchrl.planners.plan.PlanningWarning` silenced.

    ``cbs``: :func:`~mapf_torchrl.planners.pymapf.solve_optimal` within ``time_limit``; ``exhaustive``:
    :func:`~mapf_torchrl.planners.exact.exhaustive_optimal` (``max_steps``, ``max_configurations``; no time
    limit); ``prioritized_farthest``: :func:`~mapf_torchrl.planners.pymapf.solve_prioritized_farthest`;
    ``lacam_restarts``: :func:`~mapf_torchrl.planners.pymapf.solve_lacam_restarts` (each search within
    ``time_limit``); ``lacam_star``: :func:`~mapf_torchrl.planners.lacam.solve_lacam_star`, refined for
    :data:`~mapf_torchrl.planners.lacam.LACAM_STAR_ITERATIONS` iterations after its first plan, within
    ``time_limit``; any other name: that pymapf solver by :func:`~mapf_torchrl.planners.pymapf.solve_suboptimal`.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if algorithm == "cbs":
            return solve_optimal(grid, starts, goals, time_limit=time_limit)
        if algorithm == "exhaustive":
            return exhaustive_optimal(grid, starts, goals, max_steps=max_steps, max_configurations=max_configurations)
        if algorithm == "prioritized_farthest":
            return solve_prioritized_farthest(grid, starts, goals, time_limit)
        if algorithm == "lacam_restarts":
            return solve_lacam_restarts(grid, starts, goals, time_limit)
        if algorithm == "lacam_star":
            return solve_lacam_star(grid, starts, goals, time_limit, refine_iterations=LACAM_STAR_ITERATIONS)
        return solve_suboptimal(grid, starts, goals, algorithm=algorithm, time_limit=time_limit)


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/mapf_torchrl/plans`` (``~/.cache/…``): the plan cache of the benchmark and the evaluations."""
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mapf_torchrl" / "plans"


def plan_cache_key(inst) -> str:
    """The plan cache's file name of an instance: a sha256 of its map, starts and goals (stable across runs)."""
    h = hashlib.sha256()
    for part in (np.asarray(inst.grid.shape), inst.grid.astype(np.uint8), inst.starts, inst.goals):
        h.update(np.ascontiguousarray(part, dtype=np.int64 if part.dtype != np.uint8 else np.uint8).tobytes())
    return h.hexdigest()[:32]


def cached_plan_path(folder, inst, algorithm: str, time_limit: float | None, max_steps: int) -> Path:
    """Where the cache in ``folder`` keeps ``algorithm``'s plan of ``inst`` (the exact search's by ``max_steps``)."""
    limit = f"{max_steps}steps" if algorithm == "exhaustive" else f"{time_limit:g}s"
    return Path(folder) / f"{algorithm}-{limit}" / f"{plan_cache_key(inst)}.json"


def goes_on(plan: Plan | None) -> bool:
    """Whether a chain tries its next planner after ``plan``: none yet, or no plan and none proven impossible."""
    return plan is None or (not plan.solved and plan.status != "infeasible")


def chain_plans(chains: Sequence[Sequence[str]],
                solve_group: Callable[[list[int], str, int], list[Plan]]) -> list[Plan | None]:
    """Each item's plan by its own chain of planner names, one step of every chain at a time.

    Step ``s`` hands ``solve_group(items, algorithm, s)`` the items whose chain goes on (:func:`goes_on`) and
    names ``algorithm`` ``s``-th, all of them at once (so a caller can cache and parallelise by planner); it
    returns their plans in that order. An item ends with its chain's last plan (``None`` for an empty chain).
    """
    out: list[Plan | None] = [None] * len(chains)
    for step in range(max(map(len, chains), default=0)):
        groups: dict[str, list[int]] = {}
        for k, chain in enumerate(chains):
            if step < len(chain) and goes_on(out[k]):
                groups.setdefault(chain[step], []).append(k)
        for algorithm, items in groups.items():
            for k, plan in zip(items, solve_group(items, algorithm, step), strict=True):
                out[k] = plan
    return out


def reference_plan(grid, starts, goals, chain: Sequence[str], time_limit: float | Sequence[float] = 10.0, *,
                   max_steps: int = 64, max_configurations: int = 20_000) -> Plan:
    """The first plan of ``chain``'s planners (:func:`solve`), each tried where those before it found none.

    ``time_limit``: one for every planner, or one per planner of ``chain``. The chain stops at a plan, or at a
    proof that there is none; otherwise the last planner's unsolved plan says why there is none.
    """
    if not chain:
        raise ValueError("reference_plan needs at least one planner in chain")
    one = time_limit is None or isinstance(time_limit, (int, float))
    limits = [time_limit] * len(chain) if one else list(time_limit)
    if len(limits) != len(chain):
        raise ValueError(f"time_limit: {len(limits)} limits for the {len(chain)} planners of {list(chain)}")
    solve_one = lambda items, algorithm, step: [solve(grid, starts, goals, algorithm, limits[step],  # noqa: E731
                                                      max_steps=max_steps, max_configurations=max_configurations)]
    return chain_plans([chain], solve_one)[0]
