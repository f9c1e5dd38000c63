"""What every planner returns: :class:`Plan`, its statuses and errors, and the plan utilities.

Every solver of :mod:`mapf_torchrl.planners` takes the project's instance format (a 0/1 grid and
``(row, col)`` starts and goals, validated by :func:`~mapf_torchrl.envs.grid.validate_instance`)
and returns a :class:`Plan`. Costs follow the standard MAPF definitions, the same
ones :mod:`mapf_torchrl.metrics` reads off the environment:

* an agent's cost is the last timestep at which it arrives at its goal (waiting
  on the goal is free unless the agent leaves it again later);
* ``sum_of_costs`` sums that over agents, ``makespan`` is its maximum.

Plans are replayable in :class:`~mapf_torchrl.envs.MAPFEnv` with
:func:`plan_to_actions` / :func:`plan_to_joint_actions`, and checked against their instance by
:func:`validate_plan`.

Failure policy: a solver that runs out of time (or another budget) does **not**
raise. It returns a :class:`Plan` with ``solved == False``, a ``status`` naming
the budget (``"timeout"``, ``"expansion_limit"``, …) and a ``reason`` naming the
limit, and emits a :class:`PlanningWarning`. That keeps batch evaluation going
while still being loud; pass ``strict=True`` to get a :class:`PlanningError`
instead, or filter :class:`PlanningWarning` to silence it.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Sequence

import torch

from ..envs.dynamics import ACTION_DELTAS, STAY, encode_joint_action
from ..envs.grid import Instance, validate_instance

Cell = tuple[int, int]

#: Every ``Plan.status``. The first two carry a plan; the others explain why there is none.
#: ``optimal``: proven SOC-optimal; ``feasible``: valid, not proven optimal;
#: ``timeout``: the time limit ran out; ``expansion_limit``: the node budget ran out;
#: ``step_limit``: :func:`exhaustive_optimal` could not prove the optimum within ``max_steps``;
#: ``infeasible``: a complete search proved there is no plan; ``failed``: an incomplete solver gave up.
STATUSES = ("optimal", "feasible", "timeout", "expansion_limit", "step_limit", "infeasible", "failed")
_SOLVED = ("optimal", "feasible")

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


def trim_path(path: list[Cell]) -> list[Cell]:
    """Drop trailing waits on the final cell (the agent parks there anyway)."""
    end = len(path) - 1
    while end > 0 and path[end] == path[end - 1]:
        end -= 1
    return path[: end + 1]


def path_costs(paths: Sequence[Sequence[Cell]]) -> list[int]:
    """Each agent's MAPF cost: the last step it arrives at its final cell (trailing waits free)."""
    return [len(trim_path([tuple(c) for c in p])) - 1 for p in paths]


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
    paths = [trim_path(p) for p in _check_paths(paths)]
    costs = [len(p) - 1 for p in paths]
    return Plan(status, algorithm, reason, runtime, sum(costs), max(costs), paths, int(expansions))
