"""Pure tensor dynamics of classic MAPF on a 4-connected grid.

No TorchRL in here: every function takes and returns plain tensors with a
leading flat batch dimension ``B``, so the environment, the gymnasium adapter,
the exhaustive search in :mod:`mapf_torchrl.baselines` and the tests all share
one implementation of the rules.

Conflict rules (a cancelled move leaves the agent where it was):

* a move into a block or off the grid is cancelled;
* two agents entering the same cell are both cancelled (vertex conflict);
* two agents swapping cells are both cancelled (edge conflict);
* entering a cell whose occupant stays, or whose own move was cancelled, is
  cancelled; cancellations cascade until nothing conflicts;
* following an agent that leaves its cell, and rotations of three or more
  agents, are allowed.
"""

from __future__ import annotations

import torch

#: Seed table 2, in its order: up, down, right, left, stay, as (d_row, d_col).
ACTION_DELTAS = ((-1, 0), (1, 0), (0, 1), (0, -1), (0, 0))
ACTION_NAMES = ("up", "down", "right", "left", "stay")
NUM_ACTIONS = len(ACTION_DELTAS)
STAY = 4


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


def resolve_moves(
    positions: torch.Tensor, actions: torch.Tensor, blocked: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Apply one joint move under the classic MAPF conflict rules.

    Args:
        positions: ``(B, n, 2)`` long (row, col) cells, pairwise distinct and free.
        actions: ``(B, n)`` long per-agent action ids in ``[0, 5)``.
        blocked: ``(B, H, W)`` bool, True on blocks.

    Returns:
        ``(new_positions, collided)``: ``(B, n, 2)`` long and ``(B, n)`` bool,
        where ``collided`` marks agents whose chosen move was cancelled
        (choosing stay never collides).
    """
    B, n, _ = positions.shape
    H, W = blocked.shape[-2:]
    target = positions + action_deltas(positions.device)[actions]
    moving = actions != STAY
    row, col = target[..., 0], target[..., 1]
    inside = (row >= 0) & (row < H) & (col >= 0) & (col < W)
    flat_target = row.clamp(0, H - 1) * W + col.clamp(0, W - 1)
    hits_block = blocked.reshape(B, H * W).gather(1, flat_target)
    cancelled = moving & (~inside | hits_block)

    here = positions[..., 0] * W + positions[..., 1]
    others = ~torch.eye(n, dtype=torch.bool, device=positions.device)
    # Edge conflicts: i enters j's cell while j enters i's cell.
    swap = (flat_target.unsqueeze(2) == here.unsqueeze(1)) & (
        here.unsqueeze(2) == flat_target.unsqueeze(1)
    )
    both_move = (moving & ~cancelled).unsqueeze(2) & (moving & ~cancelled).unsqueeze(1)
    cancelled = cancelled | (swap & both_move & others).any(2)

    # Vertex conflicts cascade: a cancelled agent stays put and may block
    # whoever was entering its cell. Each round cancels at least one more
    # agent or ends the loop, so n rounds always suffice.
    for _ in range(n):
        going = moving & ~cancelled
        final = torch.where(going, flat_target, here)
        clash = ((final.unsqueeze(2) == final.unsqueeze(1)) & others).any(2)
        newly = going & clash
        if not bool(newly.any()):
            break
        cancelled = cancelled | newly

    going = moving & ~cancelled
    new_positions = torch.where(going.unsqueeze(-1), target, positions)
    return new_positions, moving & cancelled
