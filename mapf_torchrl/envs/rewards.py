"""Reward components of the seed (§4) and the heuristic-shaping registry.

Per agent and per step, exactly one of the seed's three terms applies:

* ``collision``: ``RewardConfig.collision`` (−5) when the agent's chosen move was cancelled;
* ``arrival``: ``RewardConfig.arrival`` (+100) when the agent steps onto its goal, and
  −100 / γ when it steps off again. Arriving and leaving at the next step is then worth
  100 − γ · 100 / γ = 0 in discounted return, so the bonus cannot be farmed (taking back only
  100 would pay 100 · (1 − γ) per on-off cycle, and learnt policies found that and oscillated
  on their goals); leaving first and coming back costs 100 · (1 / γ − γ). Unlike a
  once-per-episode bonus it depends only on the move itself: the reward stays Markov in the
  seed's observation, which does not show whether a bonus was paid;
* ``step``: ``RewardConfig.step`` (−0.5) otherwise, while the agent is not on its goal.

A fourth component, ``heuristic``, is ``heuristic_weight × shaping`` where
``shaping`` comes from :data:`HEURISTICS`. The team reward is the sum of all
components over agents. Adding a heuristic is one function plus its
``@register_heuristic`` line.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import torch


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The seed's reward values (§4.1)."""

    collision: float = -5.0
    arrival: float = 100.0
    step: float = -0.5


@dataclasses.dataclass(frozen=True)
class ShapingInputs:
    """What a heuristic may look at, per agent ``(B, n)`` float: distances to its goal before and after the move."""

    manhattan_before: torch.Tensor
    manhattan_after: torch.Tensor
    bfs_before: torch.Tensor
    bfs_after: torch.Tensor
    gamma: float


Heuristic = Callable[[ShapingInputs], torch.Tensor]
HEURISTICS: dict[str, Heuristic] = {}


def register_heuristic(name: str) -> Callable[[Heuristic], Heuristic]:
    """Register a shaping function under ``name`` (the ``heuristic=<name>`` Hydra option)."""

    def deco(fn: Heuristic) -> Heuristic:
        HEURISTICS[name] = fn
        return fn

    return deco


def get_heuristic(name: str) -> Heuristic:
    """The registered heuristic ``name``; ``ValueError`` listing the known ones otherwise."""
    try:
        return HEURISTICS[name]
    except KeyError:
        raise ValueError(f"unknown heuristic {name!r}; choose one of {sorted(HEURISTICS)}") from None


@register_heuristic("none")
def no_shaping(x: ShapingInputs) -> torch.Tensor:
    """No shaping: the seed's plain reward."""
    return torch.zeros_like(x.manhattan_after)


@register_heuristic("manhattan")
def manhattan(x: ShapingInputs) -> torch.Tensor:
    """Seed §4.2: Manhattan distance to the goal before the move minus after it (+1 per step closer)."""
    return x.manhattan_before - x.manhattan_after


@register_heuristic("inverse")
def inverse(x: ShapingInputs) -> torch.Tensor:
    """Seed §4.3, the 1/x fine-tune: ``1/(1 + d′) − 1/(1 + d)`` with Manhattan ``d``.

    Small far from the goal (10→9 gives +0.009) and large near it (1→0 gives +0.5),
    so the signal grows as the agent approaches its goal.
    """
    return 1.0 / (1.0 + x.manhattan_after) - 1.0 / (1.0 + x.manhattan_before)


@register_heuristic("bfs")
def bfs(x: ShapingInputs) -> torch.Tensor:
    """Like ``manhattan`` with true obstacle-aware shortest-path distances (BFS per goal)."""
    return x.bfs_before - x.bfs_after


@register_heuristic("potential")
def potential(x: ShapingInputs) -> torch.Tensor:
    """Potential-based shaping ``γΦ(s′) − Φ(s)`` with ``Φ = −d_bfs`` (Ng et al., 1999): leaves the optimal policy
    unchanged."""
    return x.bfs_before - x.gamma * x.bfs_after


def _seed_terms(collided, at_goal, was_at_goal, config: RewardConfig, gamma: float, dtype) -> torch.Tensor:
    """The seed's terms ``(4, ...)``: collision, arrival (or leaving), step, and their sum; elementwise on bools."""
    arrived, left = (at_goal & ~was_at_goal).to(dtype), (was_at_goal & ~at_goal).to(dtype)
    departure = config.arrival / gamma if gamma > 0 else config.arrival
    collision = collided.to(dtype) * config.collision
    arrival = arrived * config.arrival - left * departure
    step = (~collided & ~at_goal).to(dtype) * config.step
    return torch.stack([collision, arrival, step, collision + arrival + step])


#: Weights of ``(collided, at_goal, was_at_goal)`` in a move's case number, in ``[0, 8)``.
_CASE_BITS = (1, 2, 4)


@functools.lru_cache(maxsize=None)
def _case_weights(device: torch.device) -> torch.Tensor:
    return torch.tensor(_CASE_BITS, device=device)


@functools.lru_cache(maxsize=16)
def _term_table(config: RewardConfig, gamma: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``(4, 8)``: :func:`_seed_terms` of each case, so that a step looks its terms up with one gather."""
    case = torch.arange(8, device=device)
    collided, at_goal, was_at_goal = ((case // bit) % 2 == 1 for bit in _CASE_BITS)
    return _seed_terms(collided, at_goal, was_at_goal, config, gamma, dtype)


def reward_terms(
    collided: torch.Tensor,
    at_goal: torch.Tensor,
    was_at_goal: torch.Tensor,
    shaping: torch.Tensor,
    config: RewardConfig,
    heuristic_weight: float,
    gamma: float = 1.0,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """The four per-agent components ``(B, n)`` float and their sum, each agent's reward.

    Summed over agents, that is the team reward. ``gamma`` is the learner's discount: stepping off
    the goal costs ``config.arrival / gamma`` (``config.arrival`` when ``gamma`` is 0: a myopic
    learner sees no cycle to farm). The seed's terms depend only on the three flags, so they are
    looked up in a table of the 8 cases (a step is a few tensor ops, whatever the batch).
    """
    table = _term_table(config, float(gamma), shaping.dtype, shaping.device)
    case = (torch.stack([collided, at_goal, was_at_goal], -1) * _case_weights(shaping.device)).sum(-1)
    collision, arrival, step, seed = table.index_select(1, case.reshape(-1)).reshape(4, *case.shape).unbind(0)
    heuristic = shaping * heuristic_weight
    components = {"collision": collision, "arrival": arrival, "step": step, "heuristic": heuristic}
    return components, seed + heuristic
