"""Pure tensor dynamics of MAPF on a 4-connected grid: the classic rule and POGEMA's.

No TorchRL in here: every function takes and returns plain tensors with a
leading flat batch dimension ``B``, so the environment, the gymnasium adapter,
the exhaustive search in :mod:`mapf_torchrl.planners.exact` and the tests all share
one implementation of the rules.

Conflict rules (a cancelled move leaves the agent where it was):

* a move into a block or off the grid is cancelled;
* two agents entering the same cell are both cancelled (vertex conflict);
* two agents swapping cells are both cancelled (edge conflict);
* entering a cell whose occupant stays, or whose own move was cancelled, is
  cancelled; cancellations cascade until nothing conflicts;
* following an agent that leaves its cell, and rotations of three or more
  agents, are allowed.

``collisions="pogema"`` is POGEMA 1.4.0's ``collision_system="soft"`` instead (its
``Pogema.move_agents``): the same rules except the vertex conflict, where the
lowest-index agent entering a cell moves and the others wait. Swaps, blocks, the
frame and entering a cell whose occupant stays still cancel, and cancellations
cascade. ``tests/test_pogema.py`` replays episodes recorded in POGEMA itself.
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F

#: Seed table 2, in its order: up, down, right, left, stay, as (d_row, d_col).
ACTION_DELTAS = ((-1, 0), (1, 0), (0, 1), (0, -1), (0, 0))
ACTION_NAMES = ("up", "down", "right", "left", "stay")
NUM_ACTIONS = len(ACTION_DELTAS)
STAY = 4
#: Conflict rules: ``classic`` (every agent of a vertex conflict waits) and ``pogema`` (the lowest index moves).
COLLISION_RULES = ("classic", "pogema")


def check_collisions(collisions: str) -> str:
    """``collisions`` itself if it names a rule of :data:`COLLISION_RULES`; otherwise a ``ValueError``."""
    if collisions not in COLLISION_RULES:
        raise ValueError(f"collisions={collisions!r}: must be one of {', '.join(COLLISION_RULES)}")
    return collisions


def action_deltas(device: torch.device | str | None = None) -> torch.Tensor:
    """The ``(5, 2)`` long tensor of action displacements, in action-id order."""
    return torch.tensor(ACTION_DELTAS, dtype=torch.long, device=device)


def num_joint_actions(num_agents: int) -> int:
    """Size of the joint action space, ``5 ** num_agents``."""
    return NUM_ACTIONS**num_agents


def encode_joint_action(actions: torch.Tensor) -> torch.Tensor:
    """Per-agent actions ``(..., n)`` to joint ids ``(...)``: Σ aᵢ·5ⁱ, agent 0 least significant."""
    actions = torch.as_tensor(actions, dtype=torch.long)
    n = actions.shape[-1]
    powers = NUM_ACTIONS ** torch.arange(n, device=actions.device)
    return (actions * powers).sum(-1)


def decode_joint_action(joint: torch.Tensor, num_agents: int) -> torch.Tensor:
    """Joint ids ``(...)`` to per-agent actions ``(..., num_agents)``; inverse of :func:`encode_joint_action`."""
    joint = torch.as_tensor(joint, dtype=torch.long)
    powers = NUM_ACTIONS ** torch.arange(num_agents, device=joint.device)
    return torch.div(joint.unsqueeze(-1), powers, rounding_mode="floor") % NUM_ACTIONS


def joint_action_table(num_agents: int, device: torch.device | str | None = None) -> torch.Tensor:
    """``(5ⁿ, n)``: the per-agent actions of every joint id, in id order."""
    return decode_joint_action(torch.arange(num_joint_actions(num_agents), device=device), num_agents)


def resolve_moves(
    positions: torch.Tensor, actions: torch.Tensor, blocked: torch.Tensor, collisions: str = "classic"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply one joint move under the MAPF conflict rules.

    Args:
        positions: ``(B, n, 2)`` long (row, col) cells, pairwise distinct and free.
        actions: ``(B, n)`` long per-agent action ids in ``[0, 5)``.
        blocked: ``(B, H, W)`` bool, True on blocks.
        collisions: a rule of :data:`COLLISION_RULES`.

    Returns:
        ``(new_positions, collided)``: ``(B, n, 2)`` long and ``(B, n)`` bool,
        where ``collided`` marks agents whose chosen move was cancelled
        (choosing stay never collides).
    """
    H, W = blocked.shape[-2:]
    here = framed_cells(positions, W)
    new_cells, collided = resolve_framed_moves(here, actions, framed_free_cells(blocked), W, collisions)
    return table_lookup(framed_cell_positions(H, W, positions.device), new_cells), collided


# The implementation works on cell ids of the *framed* grid: the ``H×W`` grid inside a
# one-cell wall, ``(H + 2)·(W + 2)`` cells in row-major order. A move off the grid then
# lands on the wall, so "off the grid" and "into a block" are one lookup, and every
# rule below compares integers. MAPFEnv keeps its instances in this form between steps.


def framed_free_cells(blocked: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)`` blocks to ``(B, (H + 2)·(W + 2))`` bool: True on the free cells of the framed grid."""
    return F.pad(~blocked, (1, 1, 1, 1), value=False).flatten(1)


def framed_cells(positions: torch.Tensor, width: int) -> torch.Tensor:
    """``(..., 2)`` (row, col) cells of a grid ``width`` wide to framed cell ids ``(...)``."""
    # (row + 1)·(W + 2) + (col + 1), in two kernels.
    return torch.add(positions[..., 1], positions[..., 0], alpha=width + 2) + (width + 3)


@functools.lru_cache(maxsize=None)
def framed_cell_positions(height: int, width: int, device: torch.device) -> torch.Tensor:
    """``((H + 2)·(W + 2), 2)`` long: the (row, col) of every framed cell id (the wall at -1, H or W)."""
    rows = torch.arange(-1, height + 1, device=device)
    cols = torch.arange(-1, width + 1, device=device)
    return torch.cartesian_prod(rows, cols)


@functools.lru_cache(maxsize=None)
def _framed_steps(width: int, device: torch.device) -> torch.Tensor:
    """``(5,)`` long: how far each action moves a framed cell id."""
    return (action_deltas(device) * torch.tensor([width + 2, 1], device=device)).sum(-1)


def table_lookup(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``table[index]`` through ``index_select``, which is several times faster on CPU than advanced indexing."""
    return table.index_select(0, index.reshape(-1)).reshape(*index.shape, *table.shape[1:])


@functools.lru_cache(maxsize=None)
def _others(num_agents: int, device: torch.device) -> torch.Tensor:
    """``(n, n, 1)`` bool, True off the diagonal: pairs of distinct agents."""
    return ~torch.eye(num_agents, dtype=torch.bool, device=device).unsqueeze(-1)


def resolve_framed_moves(
    here: torch.Tensor, actions: torch.Tensor, free: torch.Tensor, width: int, collisions: str = "classic"
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`resolve_moves` on framed cell ids.

    Args:
        here: ``(B, n)`` long framed cell ids (:func:`framed_cells`), pairwise distinct and free.
        actions: ``(B, n)`` long per-agent action ids in ``[0, 5)``.
        free: ``(B, (H + 2)·(W + 2))`` bool, from :func:`framed_free_cells`.
        width: the grid's ``W``.
        collisions: a rule of :data:`COLLISION_RULES`.

    Returns:
        ``(new_cells, collided)``: ``(B, n)`` long framed cell ids and ``(B, n)`` bool.
    """
    target = here + table_lookup(_framed_steps(width, here.device), actions)
    moving = actions != STAY
    # A move into a block or off the grid (onto the frame) is cancelled.
    going = moving & free.gather(1, target)
    going = _cancel_conflicts(here, target, going, collisions == "pogema")
    return torch.where(going, target, here), moving & ~going


def joint_successors(
    here: torch.Tensor, free: torch.Tensor, width: int, joint_actions: torch.Tensor, collisions: str = "classic"
) -> torch.Tensor:
    """``(B, J, n)`` framed cells reached from ``here`` ``(B, n)`` by each of the ``J`` joint actions ``(J, n)``.

    :func:`resolve_framed_moves` applied to every joint action at once (``free`` and ``collisions`` as there).
    """
    return joint_outcomes(here, free, width, joint_actions, collisions)[0]


def joint_outcomes(
    here: torch.Tensor, free: torch.Tensor, width: int, joint_actions: torch.Tensor, collisions: str = "classic"
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`joint_successors` and, ``(B, J, n)`` bool, which agents' moves each joint action has cancelled."""
    B, n = here.shape
    J = joint_actions.shape[0]
    cells, collided = resolve_framed_moves(
        here.repeat_interleave(J, 0), joint_actions.repeat(B, 1), free.repeat_interleave(J, 0), width, collisions
    )
    return cells.reshape(B, J, n), collided.reshape(B, J, n)


def configuration_key(cells: torch.Tensor, num_cells: int) -> torch.Tensor:
    """One int64 per joint configuration of framed cell ids ``(..., n)``: Σ cᵢ·Cⁱ with ``C = num_cells``.

    Distinct configurations get distinct keys while ``Cⁿ < 2⁶³`` (8 agents on a 10×10 grid).
    """
    n = cells.shape[-1]
    if n * math.log2(num_cells) >= 63:
        raise ValueError(f"{n} agents on {num_cells} framed cells do not fit one int64 configuration key")
    powers = num_cells ** torch.arange(n, device=cells.device)
    return (cells * powers).sum(-1)


def framed_valid_moves(here: torch.Tensor, free: torch.Tensor, width: int) -> torch.Tensor:
    """``(B, n, 5)`` bool: which actions of each agent on framed cells ``here`` do not run into a block or off the grid.

    Stay is always valid. Conflicts with other agents are not known before the joint move is chosen.
    """
    return _valid_targets(here, free, width)[1]


def solo_successors(here: torch.Tensor, free: torch.Tensor, width: int) -> torch.Tensor:
    """``(B, n, 5)`` framed cells each agent on ``here`` reaches by each of its actions, the others ignored.

    A move into a block or off the grid leaves the agent where it was, as in :func:`resolve_framed_moves`.
    """
    target, valid = _valid_targets(here, free, width)
    return torch.where(valid, target, here.unsqueeze(-1))


def _valid_targets(here: torch.Tensor, free: torch.Tensor, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    target = here.unsqueeze(-1) + _framed_steps(width, here.device)
    return target, free.gather(1, target.flatten(1)).reshape(target.shape)


def joint_action_mask(valid: torch.Tensor, joint_actions: torch.Tensor) -> torch.Tensor:
    """``(B, 5ⁿ)`` bool: joint actions whose every per-agent action is valid in ``valid`` ``(B, n, 5)``.

    ``joint_actions`` is the ``(5ⁿ, n)`` table of :func:`decode_joint_action` over all joint ids.
    """
    mask = valid[:, 0, joint_actions[:, 0]]
    for i in range(1, valid.shape[1]):
        mask = mask & valid[:, i, joint_actions[:, i]]
    return mask


@functools.lru_cache(maxsize=None)
def _lower(num_agents: int, device: torch.device) -> torch.Tensor:
    """``(n, n, 1)`` bool, True where the first index is below the second: agent j outranks agent i at ``[j, i]``."""
    return torch.ones(num_agents, num_agents, dtype=torch.bool, device=device).triu(1).unsqueeze(-1)


def _cancel_conflicts(here: torch.Tensor, target: torch.Tensor, going: torch.Tensor,
                      by_index: bool = False) -> torch.Tensor:
    """The agents of ``going`` ``(B, n)`` whose moves ``here -> target`` survive the conflict rules.

    With ``by_index`` (POGEMA's rule) a going agent yields only to an agent that ends in its target
    cell and either waits there or has a lower index; otherwise to any agent ending there.
    """
    n, on_cuda = here.shape[1], here.is_cuda
    # Agent-major (n, B) copies: the pairwise (n, n, B) comparisons below then run over
    # contiguous batch rows; on (B, n, n) their innermost dimension would be n, which the
    # CPU kernels handle several times slower.
    here, target, going = (x.t().contiguous() for x in (here, target, going))

    # Edge conflicts: i enters j's cell while j enters i's cell. (An agent that goes
    # never targets its own cell, so i == j never matches.)
    swap = (target.unsqueeze(1) == here) & (here.unsqueeze(1) == target) & going.unsqueeze(1) & going
    going = going & ~swap.any(1)

    # Vertex conflicts cascade: a cancelled agent stays put and may block
    # whoever was entering its cell. A round that cancels nobody changes nothing
    # more, and n - 1 rounds always suffice: if some agent stays from the start,
    # at most n - 1 agents can be cancelled, at least one per round; if all n go,
    # the first cancellation is a clash of two of them, then at least one per round.
    # On CUDA all rounds run rather than asking the host whether to stop early.
    # With by_index a clash may cancel only one of the two, so all n may fall one per round: n rounds
    # (tests/test_pogema.py has a case of 5). Two agents need one: the loser of a clash waits in a
    # cell the winner does not enter.
    others = _others(n, here.device)
    lower = _lower(n, here.device) if by_index else None
    for _ in range(n if by_index and n > 2 else n - 1):
        final = torch.where(going, target, here)
        same = (final.unsqueeze(1) == final) & others  # [j, i]: agent j ends where agent i ends
        if by_index:
            same = same & (lower | ~going.unsqueeze(1))
        clash = going & same.any(0)
        if not on_cuda and not bool(clash.any()):
            break
        going = going & ~clash
    return going.t().contiguous()
