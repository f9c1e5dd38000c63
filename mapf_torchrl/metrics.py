"""Episode metrics with the standard MAPF definitions (and POGEMA's names).

All functions read the env's own keys at the end of an episode, i.e. the
``("next", …)`` entries of the step on which ``done`` was set:

* ``success`` / ``csr`` (cooperative success rate): all agents on their goals at once;
* ``isr`` (individual success rate): fraction of agents on their goals;
* ``sum_of_costs``: Σ over agents of the last step it arrived at its goal (meaningful on success);
* ``makespan``: the largest of those arrival steps;
* ``collisions``: cancelled moves during the episode.

:func:`pogema_metrics` gives POGEMA's own versions, which count unsolved episodes too. Why an episode
failed: :func:`move_outcomes` (what each agent's move runs into) and :func:`loop_period` (whether the
episode ended in a loop its deterministic policy can never leave); what yielding rule a plan's waits follow:
:func:`wait_conventions`.
"""

from __future__ import annotations

import math
import statistics

import torch
from tensordict import TensorDictBase

from .envs.dynamics import STAY, action_deltas


def episode_metrics(final: TensorDictBase) -> dict[str, torch.Tensor]:
    """Per-episode metrics ``(*B,)`` from the env's final state of each episode."""
    at_goal = final.get("at_goal")
    arrival = final.get("arrival_step")
    success = at_goal.all(-1)
    return {
        "success": success,
        "isr": at_goal.float().mean(-1),
        "sum_of_costs": arrival.sum(-1),
        "makespan": arrival.max(-1).values,
        "collisions": final.get("collisions").squeeze(-1),
        "episode_length": final.get("step_count").squeeze(-1),
    }


def pogema_metrics(final: TensorDictBase) -> dict[str, torch.Tensor]:
    """POGEMA's per-episode ``CSR``, ``ISR``, ``SoC``, ``makespan`` and ``ep_length`` ``(*B,)``.

    As POGEMA's ``SumOfCostsAndMakespanMetric`` (on_target="nothing") counts them: an agent on its goal
    at the end costs the step of its last arrival (at least 1, even if it never left its start), any
    other agent the episode's length; makespan is the largest cost. On a solved episode SoC equals
    :func:`episode_metrics`' ``sum_of_costs`` unless an agent started on its goal.
    """
    at_goal = final.get("at_goal")
    length = final.get("step_count")
    cost = torch.where(at_goal, final.get("arrival_step").clamp(min=1), length)
    return {
        "CSR": at_goal.all(-1).float(),
        "ISR": at_goal.float().mean(-1),
        "SoC": cost.sum(-1),
        "makespan": cost.max(-1).values,
        "ep_length": length.squeeze(-1),
    }


#: What an agent's chosen move runs into (:func:`move_outcomes`), in order of precedence.
MOVE_OUTCOMES = ("stays", "into a block", "swap", "same cell", "into an agent on its goal", "into a staying agent",
                 "into a moving agent", "free")


def move_outcomes(positions: torch.Tensor, actions: torch.Tensor, at_goal: torch.Tensor,
                  blocked: torch.Tensor) -> torch.Tensor:
    """``(*B, n)`` long indices into :data:`MOVE_OUTCOMES`: what each agent's move in one step runs into.

    The first that holds: it stays; its target is a block or off the map; it swaps cells with another agent;
    another agent targets the same cell; the target holds an agent that stays, on its goal or not; the
    target holds an agent that moves (under a collision that agent is blocked too: a chain or a cycle); else
    its target is free.

    Args:
        positions: ``(*B, n, 2)`` long (row, col) before the step.
        actions: ``(*B, n)`` long action ids.
        at_goal: ``(*B, n)`` bool.
        blocked: ``(*B, H, W)`` bool, the env's ``"grid"``.
    """
    H, W = blocked.shape[-2:]
    target = positions + action_deltas(positions.device)[actions]
    inside = (target >= 0).all(-1) & (target[..., 0] < H) & (target[..., 1] < W)
    flat = (target[..., 0] * W + target[..., 1]).clamp(0, H * W - 1)
    into_block = ~inside | blocked.flatten(-2).gather(-1, flat)
    other = ~torch.eye(positions.shape[-2], dtype=torch.bool, device=positions.device)  # (n, n): j != i
    stays = actions == STAY
    # [i, j]: i and a moving j target one cell; i targets j's cell
    same = (target.unsqueeze(-2) == target.unsqueeze(-3)).all(-1) & other & ~stays.unsqueeze(-2)
    occupied = (target.unsqueeze(-2) == positions.unsqueeze(-3)).all(-1) & other
    swap = (occupied & occupied.transpose(-1, -2)).any(-1)
    by_staying = occupied & stays.unsqueeze(-2)
    tests = (stays, into_block, swap, same.any(-1), (by_staying & at_goal.unsqueeze(-2)).any(-1),
             by_staying.any(-1), occupied.any(-1), torch.ones_like(stays))
    return torch.stack(tests, -1).to(torch.uint8).argmax(-1)  # the first test that holds


def loop_period(positions: torch.Tensor) -> torch.Tensor:
    """``(*B,)`` long: how many steps back an episode last stood where it ends, with the same previous cells.

    ``positions`` ``(*B, T + 1, n, 2)`` holds the start and every step's configuration. A policy whose
    observation is a function of the configuration and the one before it (``observation=fov``) and that acts
    greedily repeats such a period forever: 1 is a deadlock (nobody moves), more a livelock; 0: the last pair
    of configurations is new, so the episode was still going somewhere.
    """
    cur, prev = positions[..., 1:, :, :], positions[..., :-1, :, :]  # pairs (configuration, the one before)
    seen = ((cur == cur[..., -1:, :, :]).flatten(-2).all(-1) & (prev == prev[..., -1:, :, :]).flatten(-2).all(-1))
    seen = seen[..., :-1]  # the earlier pairs only
    steps = torch.arange(1, seen.shape[-1] + 1, device=positions.device)
    last = (seen * steps).amax(-1)  # the latest earlier pair (1-based), 0 where none
    return torch.where(last > 0, seen.shape[-1] + 1 - last, 0)


#: The counts of :func:`wait_conventions`, in order.
WAIT_COUNTS = ("waits", "neighbour_lower_index", "neighbour_higher_index", "waiter_further", "waiter_nearer",
               "equal_distance")


def wait_conventions(positions: torch.Tensor, actions: torch.Tensor, at_goal: torch.Tensor, to_go: torch.Tensor,
                     radius: int = 2) -> dict[str, int]:
    """Who waits beside whom: the yielding conventions a set of joint steps carries.

    A wait is an agent not on its goal whose action is ``stay`` with another agent within ``radius`` (Manhattan);
    its neighbour is the nearest such agent, the lowest index among equals. Counts (:data:`WAIT_COUNTS`) the waits,
    those whose neighbour has a lower / higher index, and those where the waiter has further / less far / as far
    to go.

    Args:
        positions: ``(T, n, 2)`` long (row, col); actions: ``(T, n)``; at_goal: ``(T, n)`` bool.
        to_go: ``(T, n)`` any increasing function of each agent's distance to go.
    """
    n = positions.shape[1]
    gap = (positions.unsqueeze(2) - positions.unsqueeze(1)).abs().sum(-1)  # (T, n, n)
    gap = gap.masked_fill(torch.eye(n, dtype=torch.bool, device=gap.device), radius + 1)
    near, other = gap.min(-1)
    w = (actions == STAY) & ~at_goal & (near <= radius)
    me = torch.arange(n, device=gap.device).expand_as(other)
    theirs = to_go.gather(-1, other)
    counts = (w, (other < me) & w, (other > me) & w, (to_go > theirs) & w, (to_go < theirs) & w,
              (to_go == theirs) & w)
    return {k: int(c.sum()) for k, c in zip(WAIT_COUNTS, counts)}


# Summaries over runs or seeds (the benchmarks' tables): None and NaN (no solved episode; JSON null) are skipped.


def finite(values) -> list[float]:
    """The values that are numbers, as floats: ``None`` and NaN dropped."""
    return [float(v) for v in values if v is not None and not math.isnan(v)]


def mean_std(values) -> tuple[float, float, int]:
    """Mean, sample standard deviation (0 for a single value) and count of the finite ``values``; NaNs and 0 if none."""
    xs = finite(values)
    if not xs:
        return math.nan, math.nan, 0
    return statistics.mean(xs), statistics.stdev(xs) if len(xs) > 1 else 0.0, len(xs)


def format_mean_std(values, digits: int = 3) -> str:
    """``"m ± s"`` over the finite ``values`` (``"m"`` for one, ``"–"`` for none)."""
    mean, std, n = mean_std(values)
    if n == 0:
        return "–"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if n > 1 else f"{mean:.{digits}f}"


def median(values) -> float:
    """Median of the finite ``values`` (NaN if none)."""
    xs = finite(values)
    return statistics.median(xs) if xs else math.nan


def first_reaching(curve: list[dict], success: float = 1.0, max_soc_ratio: float = math.inf) -> dict | None:
    """The first point of a learning curve (``eval.json``'s ``curve``) with greedy success ≥ ``success`` and
    SOC / optimal ≤ ``max_soc_ratio``; ``None`` if the run never got there."""
    for p in curve:
        soc = p.get("soc_ratio")
        if p["success_rate"] >= success and (max_soc_ratio == math.inf or (soc is not None and soc <= max_soc_ratio)):
            return p
    return None
