"""A collision shield for per-agent Q-policies: PIBT over the agents' Q rankings (CS-PIBT).

Each agent ranks its 5 actions by its Q-values; PIBT (Okumura et al., "Priority Inheritance with
Backtracking for Iterative Multi-agent Path Finding", AIJ 2022) then picks one joint move, agents in
priority order, each taking its most preferred cell that is still free; an agent whose cell is wanted
inherits the wanting agent's priority and must move first, and backtracks when it cannot. With the Q
ranking as each agent's preference this is CS-PIBT (Veerapaneni et al., 2024).

The joint move has no vertex conflict, no swap and no move into a cell whose occupant stays, so
:func:`~mapf_torchrl.envs.dynamics.resolve_moves` cancels none of it under either collision rule
(``classic`` or ``pogema``), and when the agents' first choices already conflict with nothing they are
kept as they are. Stay is always an option, whatever an action mask says, so PIBT never fails.

pymapf's ``pymapf.algorithms.pibt.pibt_step`` ranks each agent's candidate cells by a ``distance(name,
cell)`` callable and so could be fed a Q ranking, but it works on dicts of named agents and a pymapf
``GridMap`` per instance; here the moves, validity and rankings of a whole batch come from
:mod:`~mapf_torchrl.envs.dynamics` in a few tensor ops, and only PIBT itself loops (over the envs, and
recursively over the agents).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .envs.dynamics import framed_cells, framed_free_cells, framed_valid_moves, solo_successors

ACTION_VALUE = ("agents", "action_value")


def preference_order(action_values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``(..., 5)`` action ids, most preferred first: by Q-value (ties by action id), invalid actions last."""
    by_value = action_values.nan_to_num(nan=-torch.inf).sort(dim=-1, descending=True, stable=True).indices
    # Then the valid ones ahead, keeping that order (a -inf Q-value of a valid action must not mix with invalid ones).
    ahead = valid.gather(-1, by_value).to(torch.uint8).sort(dim=-1, descending=True, stable=True).indices
    return by_value.gather(-1, ahead)


def default_priorities(distance: torch.Tensor, step: torch.Tensor | int = 0) -> torch.Tensor:
    """PIBT priorities ``(B, n)``: farther from the goal first; ties by an index that rotates with ``step`` ``(B,)``.

    The rotation stands in for PIBT's elapsed-time priority, so that no tied agent always yields.
    """
    n = distance.shape[-1]
    step = torch.as_tensor(step, device=distance.device).reshape(-1, 1)
    rotation = (torch.arange(n, device=distance.device) - step) % n
    return distance.to(torch.float32) + (n - rotation) / (n + 1)  # in (0, 1): never outweighs a step of distance


def _pibt(here: list, targets: list, prefs: list, order: list) -> list:
    """PIBT on one instance of plain lists: framed cells ``here[i]``, ``targets[i][a]``, valid actions ``prefs[i]``."""
    occupant = {c: i for i, c in enumerate(here)}
    reserved: dict[int, int] = {}
    action, nxt = [None] * len(here), [None] * len(here)
    journal: list[int] = []  # agents in the order they were assigned, to undo a failed inheritance chain whole

    def rollback(mark: int) -> None:
        while len(journal) > mark:
            i = journal.pop()
            del reserved[nxt[i]]
            action[i] = nxt[i] = None

    def plan(i: int, caller: int | None) -> bool:
        for a in prefs[i]:
            c = targets[i][a]
            if c in reserved or (caller is not None and c == here[caller]):
                continue
            j = occupant.get(c)
            if j is not None and j != i and nxt[j] == here[i]:  # j already moves into i's cell: a swap
                continue
            mark = len(journal)
            action[i], nxt[i], reserved[c] = a, c, i
            journal.append(i)
            if j is not None and j != i and nxt[j] is None and not plan(j, i):
                rollback(mark)
                continue
            return True
        return False

    for i in order:
        # An undecided agent's own cell is never reserved (whoever takes it moves the agent first),
        # so its stay always succeeds.
        if nxt[i] is None and not plan(i, None):
            raise RuntimeError("PIBT found no move for an agent: its own cell was taken")
    return action


def pibt_actions(
    action_values: torch.Tensor,
    positions: torch.Tensor,
    blocked: torch.Tensor,
    priorities: torch.Tensor | None = None,
    action_mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """The collision-free joint action PIBT chooses from each agent's Q ranking.

    Args:
        action_values: ``(B, n, 5)`` per-agent Q-values.
        positions: ``(B, n, 2)`` long (row, col) cells, pairwise distinct and free.
        blocked: ``(B, H, W)`` bool, True on blocks.
        priorities: ``(B, n)``, higher plans first (e.g. :func:`default_priorities`); None: agent 0 first.
        action_mask: ``(B, n, 5)`` bool, actions allowed besides stay; moves into blocks or off the grid never are.

    Returns:
        ``(B, n)`` long action ids that :func:`~mapf_torchrl.envs.dynamics.resolve_moves` executes
        without cancelling any, under both collision rules.
    """
    B, n = positions.shape[:2]
    W = blocked.shape[-1]
    here, free = framed_cells(positions, W), framed_free_cells(blocked)
    valid = framed_valid_moves(here, free, W)
    if action_mask is not None:
        valid = valid & action_mask.to(torch.bool)
        valid[..., 4] = True
    prefs = preference_order(action_values.detach(), valid)
    if priorities is None:
        priorities = -torch.arange(n, dtype=torch.float32, device=positions.device).expand(B, n)
    order = priorities.argsort(dim=-1, descending=True, stable=True)
    counts = valid.sum(-1)  # the valid actions lead each preference list
    here_l, targets_l = here.tolist(), solo_successors(here, free, W).tolist()
    prefs_l, counts_l, order_l = prefs.tolist(), counts.tolist(), order.tolist()
    actions = [
        _pibt(here_l[b], targets_l[b], [p[:k] for p, k in zip(prefs_l[b], counts_l[b])], order_l[b])
        for b in range(B)
    ]
    return torch.tensor(actions, dtype=torch.long, device=positions.device).reshape(B, n)


class PIBTShield(TensorDictModuleBase):
    """Replaces a per-agent Q-policy's ``("agents", "action")`` by the PIBT joint move over its Q rankings.

    Reads ``("agents", "action_value")`` ``(*B, n, 5)``, ``"positions"`` ``(*B, n, 2)`` and ``"grid"``
    ``(*B, H, W)``; also ``("agents", "action_mask")`` when present, and for the priorities
    (:func:`default_priorities`) ``"goals"`` (Manhattan distance to go; BFS-ranked ``("agents", "scalars")``
    of ``observation=fov`` instead when present) and ``"step_count"``. Writes ``("agents", "action")``.
    Put it after the actor: ``TensorDictSequential(actor, PIBTShield())``.
    """

    def __init__(self):
        super().__init__()
        self.in_keys = [ACTION_VALUE, "positions", "grid"]
        self.out_keys = [("agents", "action")]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = tensordict.keys(True)
        if ACTION_VALUE not in keys:
            raise ValueError(
                "shield=pibt ranks each agent's moves by its Q-values, ('agents', 'action_value') (*B, n, 5): "
                "this policy wrote none (the joint-action dqn and the rule-based policies give no per-agent "
                "Q-values); use a factored algorithm (iql, vdn, qmix) or no shield"
            )
        q = tensordict.get(ACTION_VALUE)
        n = q.shape[-2]
        lead = q.shape[:-2]
        flat = lambda key, *shape: tensordict.get(key).reshape(-1, *shape)  # noqa: E731
        positions, blocked = flat("positions", n, 2), tensordict.get("grid")
        blocked = blocked.reshape(-1, *blocked.shape[-2:])
        if ("agents", "scalars") in keys:
            distance = flat(("agents", "scalars"), n, tensordict.get(("agents", "scalars")).shape[-1])[..., 0]
        elif "goals" in keys:
            distance = (positions - flat("goals", n, 2)).abs().sum(-1)
        else:
            distance = torch.zeros(positions.shape[:2], device=q.device)
        step = flat("step_count").squeeze(-1) if "step_count" in keys else 0
        mask = flat(("agents", "action_mask"), n, 5) if ("agents", "action_mask") in keys else None
        actions = pibt_actions(q.reshape(-1, n, q.shape[-1]), positions, blocked,
                               default_priorities(distance, step), mask)
        tensordict.set(("agents", "action"), actions.reshape(*lead, n))
        return tensordict


#: ``shield`` values of ``evaluate`` and ``benchmark``: what executes the policy's per-agent preferences.
SHIELDS = {"pibt": PIBTShield}


def make_shield(name: str | None) -> PIBTShield | None:
    """The :data:`SHIELDS` module ``name`` (``None``: no shield, the pure policy)."""
    if name is None:
        return None
    if name not in SHIELDS:
        raise ValueError(f"shield={name!r}: choose one of {sorted(SHIELDS)}, or null")
    return SHIELDS[name]()
