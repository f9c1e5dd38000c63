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
