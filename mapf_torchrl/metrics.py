"""Episode metrics with the standard MAPF definitions (and POGEMA's names).

All functions read the env's own keys at the end of an episode, i.e. the
``("next", …)`` entries of the step on which ``done`` was set:

* ``success`` / ``csr`` (cooperative success rate): all agents on their goals at once;
* ``isr`` (individual success rate): fraction of agents on their goals;
* ``sum_of_costs``: Σ over agents of the last step it arrived at its goal (meaningful on success);
* ``makespan``: the largest of those arrival steps;
* ``collisions``: cancelled moves during the episode.

:func:`pogema_metrics` gives POGEMA's own versions, which count unsolved episodes too.
"""

from __future__ import annotations

import math
import statistics

import torch
from tensordict import TensorDictBase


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
