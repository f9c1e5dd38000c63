"""What the policy sees: the ``observation`` entry of :class:`~mapf_torchrl.envs.MAPFEnv` (one registry).

* ``seed``: the seed's flat encoding ``(H·W,)`` (free 1, block 2, goal 5, agent ``100 + i``).
  Every goal shows as 5, so with random goals no agent can tell its goal from another's.
* ``channels``: stacked planes ``(1 + 2n, H, W)``: blocks; agent ``i``'s position for each ``i``;
  agent ``i``'s goal for each ``i``.
* ``distance``: as ``channels``, with agent ``i``'s goal plane replaced by the BFS distance field
  of that goal, :data:`DISTANCE_STEP` per step (0 on the goal; blocks, and cells further than
  the cap, read :data:`BLOCKED_DISTANCE`).

Each kind splits into a per-instance part made once at reset (:meth:`Observation.static`) and
the agents, scattered in at every step (:meth:`Observation.observe`), so a step costs a copy and
a scatter whatever the encoding.

The factored action mode of :class:`~mapf_torchrl.envs.MAPFEnv` also emits
``("agents", "observation")``, agent-centric planes ``(n, 5, H, W)`` built from the same
static part (:meth:`Observation.agent_static`, :meth:`Observation.agent_observe`): for agent ``i``,
``[blocks, i's position, i's goal plane (channels) or distance field (distance), the other agents'
positions, the other agents' goals]``. Agent ``i``'s own position is always channel 1, as in the
joint planes, so the window readout of :class:`~mapf_torchrl.models.AgentConvFeatures` finds it.
The seed encoding has no agent-centric form.
"""

from __future__ import annotations

import functools

import torch

#: Seed Table 1 values of the ``seed`` observation.
FREE, BLOCK, GOAL, AGENT = 1.0, 2.0, 5.0, 100.0
#: ``distance`` planes: one step of BFS distance reads this much. Small steps (e.g. 1 / (H + W))
#: leave the slope an agent must descend too faint to learn from quickly.
DISTANCE_STEP = 0.25
#: What the ``distance`` planes read on blocks, and the cap of far (or unreachable) cells: 16 steps.
#: A tighter cap keeps blocks and far cells close to the scale of the slope (cap 8.0 learnt 3x slower).
BLOCKED_DISTANCE = 4.0


class Observation:
    """One encoding: its shape, its per-instance part and how the agents enter it."""

    name: str
    static_dtype: torch.dtype

    def shape(self, num_agents: int, height: int, width: int) -> tuple[int, ...]:
        raise NotImplementedError

    def static(self, blocked: torch.Tensor, goals: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
        """The agent-free part of ``k`` instances: ``blocked (k, H, W)``, ``goals (k, n, 2)``, ``dist (k, n, H·W)``."""
        raise NotImplementedError

    def observe(self, static: torch.Tensor, cells: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
        """float32 ``(N, *shape)`` with the agents on flat cells ``cells (N, n)`` (row · W + col)."""
        raise NotImplementedError

    def agent_shape(self, height: int, width: int) -> tuple[int, ...]:
        """Shape of one agent's agent-centric observation (factored mode)."""
        raise ValueError(
            f"observation={self.name} has no agent-centric form (factored action mode): "
            "use observation=channels or observation=distance"
        )

    def agent_static(self, static: torch.Tensor, goals: torch.Tensor, width: int) -> torch.Tensor:
        """The agent-free part of each agent's view ``(k, n, 3, H·W)``: blocks, own goal or distance, others' goals.

        Made from :meth:`static` of the same instances and their ``goals (k, n, 2)`` on a grid ``width`` wide.
        """
        raise NotImplementedError

    def agent_observe(self, agent_static: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
        """float32 ``(N, n, 5, H·W)``: every agent's view with the agents on flat cells ``cells (N, n)``."""
        raise NotImplementedError


@functools.lru_cache(maxsize=16)
def _agent_codes(num_envs: int, num_agents: int, device: torch.device) -> torch.Tensor:
    # Materialised rather than expanded: scatter from an expanded source is slower.
    return (AGENT + torch.arange(num_agents, dtype=torch.float32, device=device)).repeat(num_envs, 1)


class SeedObservation(Observation):
    name, static_dtype = "seed", torch.uint8  # every code below 100 fits; a quarter of float32's reads

    def shape(self, num_agents, height, width):
        return (height * width,)

    def static(self, blocked, goals, dist):
        k, H, W = blocked.shape
        obs = torch.where(blocked.reshape(k, -1), BLOCK, FREE)
        obs = obs.scatter(1, goals[..., 0] * W + goals[..., 1], GOAL)
        return obs.to(self.static_dtype)

    def observe(self, static, cells, shape):
        return static.to(torch.float32).scatter_(1, cells, _agent_codes(*cells.shape, cells.device))


class ChannelObservation(Observation):
    """Planes ``[blocks, position_0 … position_{n-1}, goal_0 … goal_{n-1}]``; ``distance=True`` uses BFS fields."""

    static_dtype = torch.float32

    def __init__(self, name: str, distance: bool):
        self.name, self.distance = name, distance

    def shape(self, num_agents, height, width):
        return (1 + 2 * num_agents, height, width)

    def static(self, blocked, goals, dist):
        k, H, W = blocked.shape
        n = goals.shape[1]
        walls = blocked.reshape(k, 1, H * W).to(torch.float32)
        if self.distance:
            scaled = (dist.to(torch.float32) * DISTANCE_STEP).clamp(max=BLOCKED_DISTANCE)  # unreachable cells too
            targets = torch.where(walls.bool(), BLOCKED_DISTANCE, scaled)
        else:
            targets = torch.zeros(k, n, H * W, device=blocked.device)
            targets.scatter_(2, (goals[..., 0] * W + goals[..., 1]).unsqueeze(-1), 1.0)
        return torch.cat([walls, targets], 1)

    def observe(self, static, cells, shape):
        N, n = cells.shape
        agents = torch.zeros(N, n, static.shape[-1], device=cells.device)
        agents.scatter_(2, cells.unsqueeze(-1), 1.0)
        return torch.cat([static[:, :1], agents, static[:, 1:]], 1).reshape(N, *shape)

    def agent_shape(self, height, width):
        return (5, height, width)

    def agent_static(self, static, goals, width):
        k, n, HW = goals.shape[0], goals.shape[1], static.shape[-1]
        mine = torch.zeros(k, n, HW, device=static.device)
        mine.scatter_(2, (goals[..., 0] * width + goals[..., 1]).unsqueeze(-1), 1.0)
        walls = static[:, :1].expand(k, n, HW)
        return torch.stack([walls, static[:, 1:], mine.sum(1, keepdim=True) - mine], 2)

    def agent_observe(self, agent_static, cells):
        N, n = cells.shape
        mine = torch.zeros(N, n, agent_static.shape[-1], device=cells.device)
        mine.scatter_(2, cells.unsqueeze(-1), 1.0)
        walls, target, others_goals = agent_static.unbind(2)
        return torch.stack([walls, mine, target, mine.sum(1, keepdim=True) - mine, others_goals], 2)


OBSERVATIONS: dict[str, Observation] = {
    o.name: o
    for o in (SeedObservation(), ChannelObservation("channels", False), ChannelObservation("distance", True))
}


def get_observation(name: str) -> Observation:
    """``OBSERVATIONS[name]``; ``ValueError`` naming the known encodings otherwise."""
    if name not in OBSERVATIONS:
        raise ValueError(f"unknown observation {name!r}; choose one of {sorted(OBSERVATIONS)}")
    return OBSERVATIONS[name]
