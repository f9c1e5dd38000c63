"""Execution-time policies: those that need no training, and those that wrap a trained actor.

This module owns what plays an episode besides the trained actor itself:

* :class:`ShortestPathPolicy`, the rule without learning (each agent, or the agents jointly, towards
  their goals by BFS distance; a trained actor may break its ties);
* :class:`LoopBreaker`, which wraps an actor's greedy joint action so that an episode never returns to a
  joint configuration it has visited (``loop_break=true``), with its limits
  (:data:`LOOP_BREAK_MAX_AGENTS`, :data:`LOOP_ESCAPES`, :func:`check_loop_break`);
* :func:`joint_action_values`, how any of these ranks the 5ⁿ joint actions from what an actor wrote
  (:data:`JOINT_VALUE_KEY`).

Every one is a module that reads a tensordict and writes its action where a Q-network's actor does, so it
plays wherever a trained actor plays (:func:`~mapf_torchrl.evaluation.greedy_rollout`,
:func:`~mapf_torchrl.evaluation.evaluate`, the benchmark). A shield that repairs a joint action
(PIBT) belongs here too.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .envs.dynamics import (configuration_key, framed_cells, framed_free_cells, joint_action_table, joint_outcomes,
                             joint_successors, solo_successors)
from .envs.mapf_env import MAPFEnv


#: :class:`LoopBreaker` enumerates the 5ⁿ joint actions of every step; beyond this it is too large.
LOOP_BREAK_MAX_AGENTS = 5
#: How :class:`LoopBreaker` picks among the joint actions whose successor is new.
LOOP_ESCAPES = ("value", "distance", "handover")


def check_loop_escape(escape: str) -> None:
    """A ``ValueError`` unless ``escape`` is one of :data:`LOOP_ESCAPES`."""
    if escape not in LOOP_ESCAPES:
        raise ValueError(f"loop_escape={escape!r}: choose one of {list(LOOP_ESCAPES)}")


def check_loop_break(num_agents: int, escape: str = "value") -> None:
    """A ``ValueError`` where :class:`LoopBreaker` cannot serve ``num_agents`` agents or ``escape``."""
    check_loop_escape(escape)
    if num_agents > LOOP_BREAK_MAX_AGENTS:
        raise ValueError(f"loop_break enumerates the 5^n joint actions: at most {LOOP_BREAK_MAX_AGENTS} agents, "
                         f"got env.num_agents={num_agents}")


#: Where a policy that ranks joint actions on a factored env writes its ``(B, 5ⁿ)`` values.
JOINT_VALUE_KEY = "joint_action_value"


def joint_action_values(td: TensorDictBase, env: MAPFEnv, joint: torch.Tensor) -> torch.Tensor:
    """``(B, 5ⁿ)`` values of the joint actions of ``joint`` ``(5ⁿ, n)`` that the actor wrote into ``td``.

    The joint Q-values; on a factored env the sum of the agents' Q-values over each joint action,
    unless the policy ranked the joint actions itself (:data:`JOINT_VALUE_KEY`).
    """
    if JOINT_VALUE_KEY in td.keys():
        return td[JOINT_VALUE_KEY]
    if not env.factored:
        return td["action_value"]
    q = td["agents", "action_value"]
    return sum(q[:, i, joint[:, i]] for i in range(env.num_agents))


class LoopBreaker(TensorDictModuleBase):
    """The greedy joint action, unless it returns to a joint configuration this episode has visited.

    A deterministic policy in a deterministic env that revisits a configuration loops until the
    step limit, and an optimal plan never revisits one (cutting the cycle out costs no agent
    anything). So where the greedy action's successor (by the env's own rules,
    :func:`~mapf_torchrl.envs.dynamics.joint_successors`) is visited, take the best-valued joint
    action whose successor is new; where every successor is visited, the greedy action.
    ``escape="value"`` takes the best-valued new successor; ``"distance"`` the one with the least
    sum of the agents' BFS distances to their goals, the value breaking ties; ``"handover"`` does
    what ``"distance"`` does at every step from an episode's first loop on (the policy has shown
    it cannot finish that one; the distance rule plays the rest). Per-agent Q-values rank joint
    actions by their sum (VDN's Q_tot; QMIX's monotonic mixer shares its arg-max, not its
    ranking).

    It runs after the actor, on the tensordict the actor wrote: it reads the positions, the grid and
    the actor's values (``in_keys``; :data:`JOINT_VALUE_KEY` first where present, see
    :func:`joint_action_values`) and overwrites the action (``out_keys``). It keeps the configurations of
    the episodes it has seen since it was made or :meth:`reset`: one rollout at a time.
    """

    def __init__(self, env: MAPFEnv, escape: str = "value"):
        super().__init__()
        n = env.num_agents
        check_loop_break(n, escape)
        if len(env.batch_size) != 1:
            raise ValueError(f"loop_break needs a batched env with one batch dimension, got {tuple(env.batch_size)}")
        self.env, self.escape, self.num_cells = env, escape, (env.height + 2) * (env.width + 2)
        self.in_keys = ["positions", "grid", ("agents", "action_value") if env.factored else "action_value"]
        self.out_keys = [("agents", "action") if env.factored else "action"]
        self.joint = joint_action_table(n, env.device)
        self.reset()

    def reset(self) -> None:
        """Forget every configuration visited: the next call starts a new rollout."""
        self.visited: list[torch.Tensor] = []
        self.handed_over = torch.zeros(self.env.batch_size, dtype=torch.bool, device=self.env.device)

    def joint_values(self, td: TensorDictBase) -> torch.Tensor:
        """``(B, 5ⁿ)``: see :func:`joint_action_values`."""
        return joint_action_values(td, self.env, self.joint)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        here = framed_cells(td["positions"], self.env.width)
        self.visited.append(configuration_key(here, self.num_cells))
        successors = joint_successors(here, framed_free_cells(td["grid"]), self.env.width, self.joint,
                                      self.env.collisions)
        keys = configuration_key(successors, self.num_cells)  # (B, 5ⁿ)
        seen = (keys.unsqueeze(-1) == torch.stack(self.visited, -1).unsqueeze(1)).any(-1)
        q = self.joint_values(td)
        allowed = ~seen
        if self.escape != "value":
            total = self.env.goal_distances(successors).sum(-1).masked_fill(seen, math.inf)
            allowed = allowed & (total == total.min(-1, keepdim=True).values)
        greedy = q.argmax(-1)
        stuck = seen.gather(1, greedy.unsqueeze(-1)).squeeze(-1)
        if self.escape == "handover":
            stuck = self.handed_over.logical_or_(stuck)
        stuck = stuck & ~seen.all(-1)
        joint = torch.where(stuck, q.masked_fill(~allowed, -math.inf).argmax(-1), greedy)
        td[self.out_keys[0]] = self.joint[joint] if self.env.factored else joint
        return td


class ShortestPathPolicy(torch.nn.Module):
    """A baseline without learning: moves that bring the agents nearest their goals (BFS distances).

    Its action values are minus the agents' summed distances to their goals after the action,
    written where a Q-network's actor writes them, so it plays wherever a trained actor does
    (:func:`~mapf_torchrl.evaluation.evaluate`, with or without ``loop_break``). ``joint=False`` (the default
    on a factored env): each agent takes its own action nearest its goal, the others ignored
    (:func:`~mapf_torchrl.envs.dynamics.solo_successors`), independent shortest paths.
    ``joint=True`` (the default on a joint env): the joint action is scored by the configuration it
    leads to under the env's conflict rules (:func:`~mapf_torchrl.envs.dynamics.joint_successors`),
    so moves the others cancel count as staying (and lose ties to the actions that arrive there
    without a cancelled move); at most 5 agents (5ⁿ successors). ``tie_break``, a trained actor
    for the same env, ranks the remaining ties by its values (implies ``joint``): how much the
    learnt values add to the rule.
    """

    def __init__(self, env: MAPFEnv, joint: bool | None = None, tie_break: torch.nn.Module | None = None):
        super().__init__()
        self.env, self.tie_break = env, tie_break
        self.joint = (not env.factored or tie_break is not None) if joint is None else joint
        if not self.joint and (tie_break is not None or not env.factored):
            raise ValueError("ShortestPathPolicy: a joint env and tie_break score joint actions (joint=True)")
        if self.joint:
            check_loop_break(env.num_agents)
            self.table = joint_action_table(env.num_agents, env.device)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        here, free = framed_cells(td["positions"], self.env.width), framed_free_cells(td["grid"])
        if not self.joint:
            cells = solo_successors(here, free, self.env.width)  # (B, n, 5)
            q = -self.env.goal_distances(cells.transpose(1, 2)).transpose(1, 2)
            td["agents", "action_value"], td["agents", "action"] = q, q.argmax(-1)
            return td
        cells, cancelled = joint_outcomes(here, free, self.env.width, self.table, self.env.collisions)
        # Distances differ by whole steps; within a tie, no cancelled move first (a bump into a block
        # or an agent lands where staying does, but counts as a collision), then the learnt values.
        q = -self.env.goal_distances(cells).sum(-1) - 0.5 * cancelled.any(-1)  # (B, 5ⁿ)
        if self.tie_break is not None:
            learnt = joint_action_values(self.tie_break(td.exclude(JOINT_VALUE_KEY)), self.env, self.table)
            q = q + 0.25 * learnt.argsort(-1).argsort(-1).to(q.dtype) / learnt.shape[-1]
        if self.env.factored:
            td[JOINT_VALUE_KEY], td["agents", "action"] = q, self.table[q.argmax(-1)]
        else:
            td["action_value"], td["action"] = q, q.argmax(-1)
        return td
