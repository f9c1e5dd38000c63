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

``fov`` (:class:`FovObservation`, factored mode only) is the one whose per-agent shape depends on
neither the map nor the number of agents: an ``(8, 2r + 1, 2r + 1)`` window centred on each agent
(blocks, the others, cost-to-go fields, goal, the previous positions) plus 4 scalars per agent,
gathered from whole-map planes with one indexing op per step.
"""

from __future__ import annotations

import functools

import torch

from .dynamics import action_deltas

#: Seed Table 1 values of the ``seed`` observation.
FREE, BLOCK, GOAL, AGENT = 1.0, 2.0, 5.0, 100.0
#: ``distance`` planes: one step of BFS distance reads this much. Small steps (e.g. 1 / (H + W))
#: leave the slope an agent must descend too faint to learn from quickly.
DISTANCE_STEP = 0.25
#: What the ``distance`` planes read on blocks, and the cap of far (or unreachable) cells: 16 steps.
#: A tighter cap keeps blocks and far cells close to the scale of the slope (cap 8.0 learnt 3x slower).
BLOCKED_DISTANCE = 4.0
#: The seed codes of up to this many agents (100 + i) fit a uint8, so their replay may be compact.
MAX_COMPACT_AGENTS = 156


class Observation:
    """One encoding: its shape, its per-instance part and how the agents enter it."""

    name: str
    static_dtype: torch.dtype
    #: Every value is a whole multiple of ``1 / replay_scale`` in [0, 255] (for up to :data:`MAX_COMPACT_AGENTS`
    #: agents), so the replay buffer may store ``value × replay_scale`` as uint8, exactly; ``None``: it may not.
    replay_scale: float | None = None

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
    replay_scale = 1.0  # the codes themselves, agents' 100 + i included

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
        self.replay_scale = 1 / DISTANCE_STEP if distance else 1.0  # 0/1 planes; BFS steps up to the cap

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


def get_observation(name: str, fov_radius: int | None = None) -> Observation:
    """``OBSERVATIONS[name]`` (for the ``fov`` family, of radius ``fov_radius`` when given); ``ValueError`` for unknown
    names."""
    if name not in OBSERVATIONS:
        raise ValueError(f"unknown observation {name!r}; choose one of {sorted(OBSERVATIONS)}")
    if isinstance(OBSERVATIONS[name], FovObservation) and fov_radius is not None:
        return type(OBSERVATIONS[name])(fov_radius)
    return OBSERVATIONS[name]


def is_local_view(name: str) -> bool:
    """Whether observation ``name`` is an agent-centric window of the ``fov`` family (``fov``, ``fov_priority``)."""
    return isinstance(OBSERVATIONS.get(name), FovObservation)


# --------------------------------------------------------------------------- fov: local views


#: Default ``fov_radius`` of :class:`~mapf_torchrl.envs.MAPFEnv`: an 11×11 window.
DEFAULT_FOV_RADIUS = 5
#: The channels of one agent's ``fov`` window, in order (see :class:`FovObservation`).
FOV_CHANNELS = ("blocks", "others", "cost_to_go", "goal", "others_cost_to_go", "others_move_row",
                "others_move_col", "previous")
#: The per-agent scalars of ``observation=fov``, in order (see :class:`FovObservation`).
FOV_SCALARS = ("distance_to_go", "at_goal", "goal_row", "goal_col")
#: ``cost_to_go`` of cells with a difference of more than this many radii, blocks and cells off the map.
FOV_FAR = 2.0


def log_distance(d: torch.Tensor) -> torch.Tensor:
    """``log1p(d) / 4``: a distance to go that tells 30 steps from 300 on any map (about 1.0 at 54 steps)."""
    return torch.log1p(d) / 4


@functools.lru_cache(maxsize=None)
def window_offsets(radius: int, device: torch.device) -> torch.Tensor:
    """``((2r + 1)², 2)`` long (d_row, d_col) of a window's cells, row-major; the centre is at index ``K // 2``."""
    span = torch.arange(-radius, radius + 1, device=device)
    return torch.cartesian_prod(span, span)


def window_cells(positions: torch.Tensor, radius: int, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The cells of the ``(2r + 1)×(2r + 1)`` window around each of ``positions`` ``(..., 2)`` (row, col).

    Returns:
        ``(flat, inside)``, both ``(..., (2r + 1)²)``: the row-major flat cell id (row · W + col; clamped onto
        the map where the cell is off it) and whether the cell is on the ``height × width`` map.
    """
    cells = positions.unsqueeze(-2) + window_offsets(radius, positions.device)
    row, col = cells.unbind(-1)
    inside = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    return row.clamp(0, height - 1) * width + col.clamp(0, width - 1), inside


class FovObservation(SeedObservation):
    """Agent-centric ``(8, 2r + 1, 2r + 1)`` windows and 4 scalars per agent; the size of neither depends on H, W, n.

    Factored mode only: the joint ``"observation"`` stays the seed encoding (for renderers and logs), and the
    per-agent entries are ``("agents", "observation")`` and ``("agents", "scalars")``. The window of agent
    ``i`` is centred on ``i``; cells off the map read as blocks. Its channels (:data:`FOV_CHANNELS`):

    0. ``blocks``: 1 on blocks and off the map.
    1. ``others``: 1 on the other agents.
    2. ``cost_to_go``: ``i``'s BFS distance to its goal relative to its own cell, ``(d(cell) − d(i)) / r``,
       clipped to ``[−FOV_FAR, FOV_FAR]``; blocks, cells off the map and unreachable ones read :data:`FOV_FAR`.
       Relative, so the slope is the same 1/r per step however far the goal is.
    3. ``goal``: 1 on ``i``'s goal, or, when the goal is outside the window, on the window's border cell
       towards it (the offset scaled onto the border).
    4. ``others_cost_to_go``: on each other agent ``j``, ``log_distance`` of ``j``'s BFS distance to its goal.
    5. 6. ``others_move_row``, ``others_move_col``: on each other agent ``j``, the (d_row, d_col) of ``j``'s
       shortest-path move (the first of up, down, right, left, stay that lowers its distance; stay on its goal).
    7. ``previous``: 1 on the cells the agents (``i`` included) stood on one step before (at reset, where they stand).

    Scalars (:data:`FOV_SCALARS`): ``log_distance`` of ``i``'s distance to go, whether ``i`` is on its goal,
    and the unit vector (row, col) from ``i`` towards its goal (0, 0 on it).
    """

    name = "fov"
    replay_scale = None  # cost-to-go and log-distances are not whole steps (the root seed codes would be)
    channels = FOV_CHANNELS

    def __init__(self, radius: int = DEFAULT_FOV_RADIUS):
        if int(radius) < 1:
            raise ValueError(f"fov_radius must be >= 1, got {radius}")
        self.radius = int(radius)

    def agent_shape(self, height, width):
        size = 2 * self.radius + 1
        return (len(self.channels), size, size)

    def views(
        self, blocked: torch.Tensor, dist: torch.Tensor, goals: torch.Tensor, positions: torch.Tensor,
        previous: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Every agent's window and scalars.

        Args:
            blocked: ``(N, H, W)`` bool.
            dist: ``(N, n, H·W)`` float BFS distance of each agent's goal (``UNREACHABLE`` on blocks).
            goals, positions, previous: ``(N, n, 2)`` long (row, col): goals, cells now, cells one step before.

        Returns:
            ``(N, n, 8, 2r + 1, 2r + 1)`` float32 windows and ``(N, n, 4)`` float32 scalars.
        """
        N, n = positions.shape[:2]
        H, W = blocked.shape[-2:]
        r, size = self.radius, 2 * self.radius + 1
        K, centre = size * size, size * size // 2
        flat, inside = window_cells(positions, r, H, W)  # (N, n, K)
        # Own distance field over the own window: one gather.
        d = torch.where(inside, dist.gather(2, flat), float("inf"))
        here = d[..., centre]
        cost = ((d - here.unsqueeze(-1)) / r).clamp(-FOV_FAR, FOV_FAR).nan_to_num(FOV_FAR)
        # Each agent's shortest-path move, read off the 4 neighbours of its window centre (r >= 1).
        deltas = action_deltas(d.device)
        best = d[..., centre + deltas[:, 0] * size + deltas[:, 1]].argmin(-1)  # ties: the first; stay if none lower
        move = deltas[best].to(torch.float32)  # (N, n, 2)
        # Planes over the whole map, then every agent's window from them: one gather.
        planes = torch.zeros(N, 6, H * W, device=d.device)
        planes[:, 0] = blocked.reshape(N, -1)
        values = torch.stack([torch.ones_like(here), log_distance(here), move[..., 0], move[..., 1]], 1)
        planes[:, 1:5].scatter_(2, (positions[..., 0] * W + positions[..., 1]).unsqueeze(1).expand(N, 4, n), values)
        planes[:, 5].scatter_(1, previous[..., 0] * W + previous[..., 1], 1.0)
        seen = planes.gather(2, flat.reshape(N, 1, n * K).expand(N, 6, n * K)).reshape(N, 6, n, K).transpose(1, 2)
        seen = seen * inside.unsqueeze(2)
        seen[:, :, 0] += (~inside).to(torch.float32)
        seen[:, :, 1:5, centre] = 0.0  # the agent itself is no other
        # The own goal, or its projection onto the window's border.
        offset = goals - positions
        reach = offset.abs().amax(-1, keepdim=True).clamp(min=1)
        shown = torch.where(reach > r, torch.round(offset * r / reach).long(), offset)
        goal = torch.zeros(N, n, K, device=d.device)
        goal.scatter_(2, ((shown[..., 0] + r) * size + shown[..., 1] + r).unsqueeze(-1), 1.0)
        window = torch.cat([seen[:, :, :1], seen[:, :, 1:2], cost.unsqueeze(2), goal.unsqueeze(2), seen[:, :, 2:]], 2)
        direction = offset.to(torch.float32)
        direction = direction / direction.norm(dim=-1, keepdim=True).clamp(min=1e-6)
        at_goal = (offset == 0).all(-1, keepdim=True).to(torch.float32)
        scalars = torch.cat([log_distance(here).unsqueeze(-1), at_goal, direction], -1)
        return window.reshape(N, n, len(FOV_CHANNELS), size, size), scalars


class FovPriorityObservation(FovObservation):
    """``fov`` and a 9th channel, ``others_first``: 1 on each other agent in the window with a lower index.

    The index is a tie-break every agent can read (PIBT's and prioritized planning's fixed priorities): two
    agents in a symmetric standoff see different windows, so a deterministic policy can let one of them pass.
    Scalars as ``fov``.
    """

    name = "fov_priority"
    channels = FOV_CHANNELS + ("others_first",)

    def views(self, blocked, dist, goals, positions, previous):
        """:meth:`FovObservation.views` with ``others_first`` appended: ``(N, n, 9, 2r + 1, 2r + 1)`` windows."""
        window, scalars = super().views(blocked, dist, goals, positions, previous)
        N, n = positions.shape[:2]
        H, W = blocked.shape[-2:]
        flat, inside = window_cells(positions, self.radius, H, W)  # (N, n, K)
        rank = torch.arange(1, n + 1, device=positions.device, dtype=torch.float32)  # index + 1; 0: no agent
        ids = torch.zeros(N, H * W, device=positions.device).scatter_(
            1, positions[..., 0] * W + positions[..., 1], rank.expand(N, n))
        seen = ids.gather(1, flat.reshape(N, -1)).reshape(flat.shape) * inside
        first = ((seen > 0) & (seen < rank.unsqueeze(-1))).to(torch.float32)  # the centre (its own rank) reads 0
        return torch.cat([window, first.reshape(window.shape[:2] + (1,) + window.shape[-2:])], 2), scalars


OBSERVATIONS["fov"] = FovObservation()
OBSERVATIONS["fov_priority"] = FovPriorityObservation()
