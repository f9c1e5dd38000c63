"""Classical MAPF planners: optimal CBS, fast suboptimal solvers, an exact joint-space search, reference chains.

The package owns planning without learning, in five modules:

* :mod:`~mapf_torchrl.planners.plan`: :class:`Plan` (what every planner returns), its statuses, the
  failure policy (:class:`PlanningWarning` / :class:`PlanningError`) and the plan utilities (costs,
  replay actions, validation);
* :mod:`~mapf_torchrl.planners.pymapf`: the pymapf adapters, :func:`solve_optimal` (CBS) and
  :func:`solve_suboptimal` (LaCAM, LNS, PIBT, …), :func:`solve_prioritized_farthest`,
  :func:`solve_lacam_restarts`;
* :mod:`~mapf_torchrl.planners.lacam`: :func:`solve_lacam_star`, a port of LaCAM3's search (PIBT with swap,
  LaCAM*'s refinement): the planner that solves crowded mazes;
* :mod:`~mapf_torchrl.planners.exact`: :func:`exhaustive_optimal`, the exact search on the project's
  own dynamics;
* :mod:`~mapf_torchrl.planners.reference`: :func:`reference_plan` / :func:`chain_plans`, the chain of
  planners that gives evaluation and the benchmark their reference plans.
"""

from .exact import EXHAUSTIVE_MAX_AGENTS, exhaustive_fits, exhaustive_optimal, joint_configurations
from .lacam import LACAM_STAR_ITERATIONS, solve_lacam_star
from .plan import (STATUSES, Plan, PlanningError, PlanningWarning, path_costs, plan_to_actions, plan_to_joint_actions,
                   trim_path, validate_plan)
from .pymapf import (DEFAULT_CBS_EXPANSIONS, LACAM_RESTARTS, farthest_first, solve_lacam_restarts, solve_optimal,
                     solve_prioritized_farthest, solve_suboptimal, suboptimal_solvers)
from .reference import (cached_plan_path, chain_plans, default_cache_dir, goes_on, plan_cache_key, reference_plan,
                        solve)

__all__ = [
    "DEFAULT_CBS_EXPANSIONS",
    "EXHAUSTIVE_MAX_AGENTS",
    "LACAM_RESTARTS",
    "LACAM_STAR_ITERATIONS",
    "STATUSES",
    "Plan",
    "PlanningError",
    "PlanningWarning",
    "cached_plan_path",
    "chain_plans",
    "default_cache_dir",
    "exhaustive_fits",
    "exhaustive_optimal",
    "farthest_first",
    "goes_on",
    "joint_configurations",
    "path_costs",
    "plan_cache_key",
    "plan_to_actions",
    "plan_to_joint_actions",
    "reference_plan",
    "solve",
    "solve_lacam_restarts",
    "solve_lacam_star",
    "solve_optimal",
    "solve_prioritized_farthest",
    "solve_suboptimal",
    "suboptimal_solvers",
    "trim_path",
    "validate_plan",
]
