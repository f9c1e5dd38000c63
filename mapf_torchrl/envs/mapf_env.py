"""MAPFEnv: the seed's centralized MAPF task as a batched TorchRL environment."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .dynamics import (
    NUM_ACTIONS,
    check_collisions,
    framed_cell_positions,
    framed_cells,
    framed_free_cells,
    framed_valid_moves,
    joint_action_mask,
    joint_action_table,
    num_joint_actions,
    resolve_framed_moves,
    table_lookup,
)
from .grid import validate_instance
from .instances import InstancePool, InstanceSource, RandomInstances, movingai_pool
from .observations import (  # noqa: F401  (AGENT, BLOCK, FREE, GOAL re-exported)
    AGENT, BLOCK, DEFAULT_FOV_RADIUS, FOV_SCALARS, FREE, GOAL, FovObservation, get_observation,
)
from .rewards import RewardConfig, ShapingInputs, get_heuristic, no_shaping, reward_terms

REWARD_KEYS = ("collision", "arrival", "step", "heuristic")
DEFAULT_MAX_JOINT_ACTIONS = 5**6
ACTION_MODES = ("joint", "factored")


#: Features per agent of the factored mode's global ``"state"`` (see :func:`agent_state`).
STATE_FEATURES = 5


def agent_state(positions: torch.Tensor, goals: torch.Tensor, distance: torch.Tensor, height: int, width: int):
    """The factored mode's global state ``(..., n, 5)``: position, goal and distance to go, each about [0, 1].

    A mixer (QMIX's hypernetworks) conditions on it. With the joint planes instead, ``(1 + 2n)·H·W``
    inputs up to 4.0, the hypernetworks started with gains of about 10 on each agent's Q: the
    mixer's ``V(s)`` absorbed the value, the agents' Qs collapsed to near zero and nothing was learnt.
    """
    scale = torch.tensor([max(height - 1, 1), max(width - 1, 1)], dtype=torch.float32, device=positions.device)
    return torch.cat([positions / scale, goals / scale, (distance / (height + width)).unsqueeze(-1)], dim=-1)


def _write_rows(new: TensorDictBase, rows: torch.Tensor, kept: TensorDictBase | None, last: TensorDictBase,
                whole: dict | None = None) -> TensorDictBase:
    """``kept`` (for the keys it lacks, ``last``) with the batch elements ``rows`` written from ``new``.

    ``new`` holds only those elements; ``whole`` gives entries that already hold all of them.
    Out of place, so that the tensors of earlier outputs stay as they were handed out.
    """
    items, whole = {}, whole or {}
    batch = torch.Size([last.batch_size[0], *new.batch_size[1:]])  # new's, with every element
    for key, value in new.items():
        old = None if kept is None else kept.get(key, None)
        if key in whole:
            items[key] = whole[key]
        elif isinstance(value, TensorDictBase):
            items[key] = _write_rows(value, rows, old, last.get(key))
        else:
            items[key] = (last.get(key) if old is None else old).index_copy(0, rows, value)
    return TensorDict._new_unsafe(items, batch_size=batch, device=new.device)


class MAPFEnv(EnvBase):
    """Centralized multi-agent path finding on a 4-connected grid (seed §2–4).

    One joint action per step moves all ``n`` agents under the classic MAPF
    rules of :mod:`mapf_torchrl.envs.dynamics` (or POGEMA's, with ``collisions="pogema"``); with
    ``action_mode="factored"`` each agent chooses its own action instead, under TorchRL's multi-agent
    conventions (an ``"agents"`` group), and the same dynamics apply. ``B`` instances step together
    in one vectorized call; each batch element may hold a different instance
    (random or MovingAI sources), redrawn on its reset.

    Args:
        grid: 2-D array-like, 0 = free, 1 = block (explicit instance).
        starts: ``(row, col)`` per agent; agent ``i`` starts at ``starts[i]``.
        goals: ``(row, col)`` per agent.
        batch_size: ``()`` or ``(B,)``.
        max_steps: episode length before ``truncated``.
        heuristic: name in :data:`~mapf_torchrl.envs.rewards.HEURISTICS`.
        heuristic_weight: scale of the shaping term.
        gamma: the learner's discount: used by the ``potential`` heuristic, and stepping off a goal costs
            ``arrival / gamma``.
        rewards: the seed's reward values.
        max_joint_actions: refuse joint action spaces larger than this.
        source: an :class:`InstanceSource` instead of ``grid/starts/goals``.
        device: torch device of every tensor.
        seed: seeds the env's ``torch.Generator`` (see :meth:`set_seed`).
        observation: encoding of ``"observation"``, a name in
            :data:`~mapf_torchrl.envs.observations.OBSERVATIONS` (``seed``, ``channels``, ``distance``, ``fov``).
        action_mask: also emit ``"action_mask"``, the joint actions in which no agent
            moves into a block or off the grid (factored: ``("agents", "action_mask")``, per agent).
        action_mode: ``"joint"`` (one action id over ``5ⁿ`` joint actions) or ``"factored"``
            (one ``Categorical(5)`` action per agent; no ``max_joint_actions`` limit).
        collisions: ``"classic"`` (every agent of a vertex conflict waits) or ``"pogema"``
            (POGEMA 1.4.0's ``collision_system="soft"``: the lowest-index agent enters);
            :data:`~mapf_torchrl.envs.dynamics.COLLISION_RULES`.
        fov_radius: ``observation="fov"``: the window's radius ``r`` (``2r + 1`` cells a side), at least 1.

    Specs:
        With ``n`` agents on an ``H×W`` grid and batch ``*B``:

        - observation_spec (Composite):
            - ``"observation"``: float32. ``observation="seed"`` (default): ``(*B, H·W)``,
              row-major seed encoding: free 1, block 2, goal 5, agent ``i`` as ``100 + i``
              (0-based, so agent 0 is the seed's 100); an agent on its goal shows as the agent.
              ``"channels"`` / ``"distance"``: ``(*B, 1 + 2n, H, W)`` planes (blocks, each
              agent's position, each agent's goal or goal distance field).
            - ``"grid"``: bool ``(*B, H, W)``, the blocks of the instance.
            - ``"action_mask"`` (with ``action_mask=True``): bool ``(*B, 5ⁿ)``.
            - ``"positions"``, ``"goals"``: int64 ``(*B, n, 2)`` as (row, col).
            - ``"at_goal"``: bool ``(*B, n)``, agent on its goal now.
            - ``"reached"``: bool ``(*B, n)``, the agent has stood on its goal this episode.
            - ``"arrival_step"``: int64 ``(*B, n)``, last step the agent arrived at its goal.
            - ``"collided"``: bool ``(*B, n)``, the agent's move was cancelled this step.
            - ``"collisions"``: int64 ``(*B, 1)``, cancelled moves so far this episode.
            - ``"step_count"``: int64 ``(*B, 1)``.
            - ``"reward_components"``: Composite of float32 ``(*B, n)``:
              ``collision``, ``arrival``, ``step``, ``heuristic``.
        - action_spec: Categorical(5ⁿ) int64 ``(*B,)``; joint id Σ aᵢ·5ⁱ, agent 0 least
          significant, aᵢ in seed Table 2 order (0 up, 1 down, 2 right, 3 left, 4 stay).
        - reward_spec: float32 ``(*B, 1)``, team reward = sum of ``reward_components``.
        - done_spec: bool ``(*B, 1)`` ``done``, ``terminated`` (all agents on their
          goals at once), ``truncated`` (``step_count == max_steps`` and not terminated).

        With ``action_mode="factored"`` (observation ``channels`` or ``distance``) the
        specs above stay, except the action, and an ``"agents"`` group of batch ``(*B, n)`` is added:

        - ``("agents", "observation")``: float32 ``(*B, n, 5, H, W)``, agent ``i``'s view
          ``[blocks, own position, own goal plane or distance field, others' positions,
          others' goals]`` (:mod:`mapf_torchrl.envs.observations`);
        - ``"state"``: float32 ``(*B, n, 5)``, the compact global state a mixer reads
          (:func:`agent_state`): per agent its row and column, its goal's row and column,
          each over ``H − 1`` / ``W − 1``, and its BFS distance to its goal over ``H + W``;
        - ``("agents", "action_mask")`` (with ``action_mask=True``): bool ``(*B, n, 5)``;
        - action: ``("agents", "action")``, Categorical(5) int64 ``(*B, n)``, seed Table 2 order;
        - reward: ``("agents", "reward")`` float32 ``(*B, n, 1)``, each agent's summed
          components, and the team ``"reward"`` ``(*B, 1)``, their sum (what the mixers learn);
        - done, terminated, truncated: shared, at the root, as above.

        With ``observation="fov"`` (factored mode only; radius ``r = fov_radius``) the root
        ``"observation"`` is the seed encoding ``(*B, H·W)`` and the agents' entries are
        (:class:`~mapf_torchrl.envs.observations.FovObservation`), shaped by ``r`` alone:

        - ``("agents", "observation")``: float32 ``(*B, n, 8, 2r + 1, 2r + 1)``, agent ``i``'s window
          centred on it, off-map cells as blocks: blocks, other agents, own cost-to-go relative to
          its cell, own goal (or its direction on the border), the others' cost-to-go and
          shortest-path moves on their cells, everyone's previous positions;
        - ``("agents", "scalars")``: float32 ``(*B, n, 4)``: ``log1p(distance to go) / 4``, on its
          goal, and the unit vector towards the goal.
    """

    batch_locked = True

    def __init__(
        self,
        grid=None,
        starts=None,
        goals=None,
        *,
        batch_size: Sequence[int] | torch.Size = (),
        max_steps: int = 64,
        heuristic: str = "none",
        heuristic_weight: float = 1.0,
        gamma: float = 0.99,
        rewards: RewardConfig = RewardConfig(),
        max_joint_actions: int = DEFAULT_MAX_JOINT_ACTIONS,
        source: InstanceSource | None = None,
        device: torch.device | str | None = None,
        seed: int | None = None,
        observation: str = "seed",
        action_mask: bool = False,
        action_mode: str = "joint",
        collisions: str = "classic",
        fov_radius: int = DEFAULT_FOV_RADIUS,
    ):
        if source is None:
            if grid is None or starts is None or goals is None:
                raise ValueError("pass grid, starts and goals, or an instance source")
            source = InstancePool([validate_instance(grid, starts, goals)])
        elif grid is not None or starts is not None or goals is not None:
            raise ValueError("pass either grid/starts/goals or source, not both")
        batch_size = torch.Size(batch_size)
        if len(batch_size) > 1:
            raise ValueError(f"batch_size must be () or (B,), got {tuple(batch_size)}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        n = source.num_agents
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.factored = action_mode == "factored"
        self.collisions = check_collisions(collisions)
        if not self.factored and num_joint_actions(n) > max_joint_actions:
            raise ValueError(
                f"{n} agents make a joint action space of 5**{n} = {num_joint_actions(n)} actions, above "
                f"max_joint_actions={max_joint_actions}: one Q-network output per joint action does not scale; "
                f"use fewer agents, action_mode='factored', or raise max_joint_actions deliberately"
            )
        self._heuristic = get_heuristic(heuristic)
        if int(fov_radius) < 1:
            raise ValueError(f"fov_radius must be >= 1, got {fov_radius}")
        self._obs_kind = get_observation(observation, fov_radius=int(fov_radius))
        self._fov = isinstance(self._obs_kind, FovObservation)
        if self._fov and not self.factored:
            raise ValueError(f"observation={observation} is a per-agent view: it needs action_mode='factored' "
                             "(iql, vdn, qmix), not the joint action space")
        super().__init__(device=device, batch_size=batch_size)
        if self.device is None:
            self._device = torch.device("cpu")
        self.source, self.num_agents = source, n
        self.height, self.width = source.height, source.width
        self.max_steps = int(max_steps)
        self.heuristic_weight, self.gamma, self.rewards = float(heuristic_weight), float(gamma), rewards
        self.observation, self.action_mask, self.action_mode = observation, bool(action_mask), action_mode
        self.fov_radius = int(fov_radius)
        self._obs_shape = self._obs_kind.shape(n, self.height, self.width)
        self._agent_obs_shape = self._obs_kind.agent_shape(self.height, self.width) if self.factored else None
        self._num_envs = batch_size.numel()
        self._make_specs()
        self._alloc_instances()
        self._set_seed(seed)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def random(cls, height=10, width=10, num_agents=2, density=0.15, **kwargs) -> "MAPFEnv":
        """Random walled instances, redrawn for each batch element on each of its resets."""
        return cls(source=RandomInstances(height, width, num_agents, density), **kwargs)

    @classmethod
    def movingai(cls, map_path, scen_paths, num_agents, **kwargs) -> "MAPFEnv":
        """MovingAI instances: the first ``num_agents`` agents of each ``.scen`` file on the ``.map``."""
        if isinstance(scen_paths, (str, bytes)) or hasattr(scen_paths, "__fspath__"):
            scen_paths = [scen_paths]
        return cls(source=movingai_pool(map_path, scen_paths, num_agents), **kwargs)

    # ------------------------------------------------------------------ specs and buffers
    def _make_specs(self) -> None:
        B, n = self.batch_size, self.num_agents
        cell = dict(low=0, high=max(self.height, self.width) - 1, shape=(*B, n, 2), dtype=torch.long)
        per_agent = lambda: Binary(shape=(*B, n), dtype=torch.bool)  # noqa: E731
        extra, agents = {}, {}
        if self.factored:
            agents["observation"] = Unbounded(shape=(*B, n, *self._agent_obs_shape), dtype=torch.float32)
            if self._fov:
                agents["scalars"] = Unbounded(shape=(*B, n, len(FOV_SCALARS)), dtype=torch.float32)
            if self.action_mask:
                agents["action_mask"] = Binary(shape=(*B, n, NUM_ACTIONS), dtype=torch.bool)
            extra["agents"] = Composite(agents, shape=(*B, n))
            extra["state"] = Unbounded(shape=(*B, n, STATE_FEATURES), dtype=torch.float32)
        elif self.action_mask:
            extra["action_mask"] = Binary(shape=(*B, num_joint_actions(n)), dtype=torch.bool)
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*B, *self._obs_shape), dtype=torch.float32),
            grid=Binary(shape=(*B, self.height, self.width), dtype=torch.bool),
            **extra,
            positions=Bounded(**cell),
            goals=Bounded(**cell),
            at_goal=per_agent(),
            reached=per_agent(),
            collided=per_agent(),
            arrival_step=Unbounded(shape=(*B, n), dtype=torch.long),
            collisions=Unbounded(shape=(*B, 1), dtype=torch.long),
            step_count=Unbounded(shape=(*B, 1), dtype=torch.long),
            reward_components=Composite(
                {k: Unbounded(shape=(*B, n), dtype=torch.float32) for k in REWARD_KEYS}, shape=B
            ),
            shape=B,
        )
        team_reward = Unbounded(shape=(*B, 1), dtype=torch.float32)
        if self.factored:
            self.full_action_spec = Composite(
                agents=Composite(action=Categorical(NUM_ACTIONS, shape=(*B, n), dtype=torch.long), shape=(*B, n)),
                shape=B,
            )
            self.full_reward_spec = Composite(
                reward=team_reward,
                agents=Composite(reward=Unbounded(shape=(*B, n, 1), dtype=torch.float32), shape=(*B, n)),
                shape=B,
            )
        else:
            self.action_spec = Categorical(num_joint_actions(n), shape=B, dtype=torch.long)
            self.reward_spec = team_reward
        flag = lambda: Categorical(2, shape=(*B, 1), dtype=torch.bool)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=B)

    def _alloc_instances(self) -> None:
        N, n, H, W, dev = self._num_envs, self.num_agents, self.height, self.width, self.device
        self._blocked = torch.zeros(N, H, W, dtype=torch.bool, device=dev)
        self._starts = torch.zeros(N, n, 2, dtype=torch.long, device=dev)
        self._goals = torch.zeros(N, n, 2, dtype=torch.long, device=dev)
        self._dist = torch.zeros(N, n, H * W, dtype=torch.float32, device=dev)
        # The observation without agents (see mapf_torchrl.envs.observations), per instance.
        empty = self._obs_kind.static(
            torch.zeros(1, H, W, dtype=torch.bool, device=dev), torch.zeros(1, n, 2, dtype=torch.long, device=dev),
            torch.zeros(1, n, H * W, device=dev),
        )
        self._static_obs = torch.zeros(N, *empty.shape[1:], dtype=empty.dtype, device=dev)
        self._last: TensorDictBase | None = None
        # The step works on framed cell ids (see mapf_torchrl.envs.dynamics): per instance the
        # free cells of its framed grid and its agents' goal cells, plus constant tables.
        self._free = torch.zeros(N, (H + 2) * (W + 2), dtype=torch.bool, device=dev)
        self._goal_cells = torch.zeros(N, n, dtype=torch.long, device=dev)
        self._cell_positions = framed_cell_positions(H, W, dev)
        row, col = self._cell_positions.unbind(-1)
        inside = (row >= 0) & (row < H) & (col >= 0) & (col < W)
        #: framed cell id -> index into the flat observation of its batch element (-1 on the frame).
        self._obs_index = torch.where(inside, row * W + col, -1)
        if self._fov:  # the windows read _blocked and _dist; the positions one step before:
            self._previous = torch.zeros(N, n, 2, dtype=torch.long, device=dev)
        elif self.factored:
            self._agent_static = torch.zeros(N, n, 3, H * W, device=dev)
        else:  # the (5ⁿ, n) table of per-agent actions of every joint id
            self._num_joint_actions = num_joint_actions(n)
            self._joint_actions = joint_action_table(n, dev)

    def _set_seed(self, seed: int | None) -> None:
        self._rng = torch.Generator(device=self.device)
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(int(seed))
        self.source.reseed()

    @property
    def grid(self) -> torch.Tensor:
        """Blocks of the current instance of every batch element, bool ``(*B, H, W)``."""
        return self._blocked.reshape(*self.batch_size, self.height, self.width)

    # ------------------------------------------------------------------ helpers
    def _flat(self, td: TensorDictBase, key, *shape) -> torch.Tensor:
        return td.get(key).reshape(self._num_envs, *shape)

    def _shaped(self, t: torch.Tensor) -> torch.Tensor:
        if len(self.batch_size) == 1:  # (N, ...) is already (*B, ...)
            return t
        return t.reshape(*self.batch_size, *t.shape[1:])

    def _goal_distance(self, flat_cells: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """BFS distance ``(N, …, n)`` of each agent, on flat cells ``(N, …, n)`` (row · W + col), to its goal.

        ``rows``: the cells are those of these batch elements only (``(k, …, n)``).
        """
        dist = self._dist if rows is None else self._dist.index_select(0, rows)
        N, n, HW = dist.shape
        fields = dist.reshape(N, *[1] * (flat_cells.dim() - 2), n, HW).expand(*flat_cells.shape, HW)
        return fields.gather(-1, flat_cells.unsqueeze(-1)).squeeze(-1)

    def goal_distances(self, cells: torch.Tensor) -> torch.Tensor:
        """BFS distance of each agent to its goal from framed cells ``cells`` ``(N, …, n)`` of this env's instances.

        Framed cells (:mod:`~mapf_torchrl.envs.dynamics`) are what :func:`joint_successors` returns,
        so this scores hypothetical configurations, not only the current one.
        """
        return self._goal_distance(table_lookup(self._obs_index, cells))

    def _distances(self, positions: torch.Tensor, cells: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        manhattan = (positions - self._goals).abs().sum(-1).to(torch.float32)
        return manhattan, self.goal_distances(cells)

    def _output(self, state: dict[str, torch.Tensor], cells: torch.Tensor, components, reward=None,
                rows: torch.Tensor | None = None) -> TensorDictBase:
        """The env's output from the agents' ``state`` and framed ``cells`` (``(N, n)``, or ``(k, n)`` with ``rows``).

        ``rows``: the output of only these batch elements (``(k,)`` long), with batch ``(k,)``: a partial reset.
        """
        if rows is None:
            pick, shaped, batch = (lambda t: t), self._shaped, self.batch_size
        else:
            pick, shaped, batch = (lambda t: t.index_select(0, rows)), (lambda t: t), torch.Size([len(rows)])
        at_goal, flat_cells = state["at_goal"], table_lookup(self._obs_index, cells)
        goals = pick(self._goals)
        terminated = at_goal.all(-1, keepdim=True)
        truncated = (state["step_count"] >= self.max_steps) & ~terminated
        out = {
            "observation": self._obs_kind.observe(pick(self._static_obs), flat_cells, self._obs_shape),
            "grid": pick(self._blocked),
            "goals": goals,
            **state,
            "reward_components": TensorDict._new_unsafe(
                {k: shaped(v) for k, v in components.items()}, batch_size=batch, device=self.device
            ),
            "done": terminated | truncated,
            "terminated": terminated,
            "truncated": truncated,
        }
        if reward is not None:
            out["reward"] = reward.sum(-1, keepdim=True)
        valid = framed_valid_moves(cells, pick(self._free), self.width) if self.action_mask else None
        if self._fov:
            window, scalars = self._obs_kind.views(
                pick(self._blocked), pick(self._dist), goals, state["positions"], pick(self._previous))
            agents = {"observation": window, "scalars": scalars}
        elif self.factored:
            agents = {"observation": self._obs_kind.agent_observe(pick(self._agent_static), flat_cells)}
            agents["observation"] = agents["observation"].reshape(len(cells), self.num_agents, *self._agent_obs_shape)
        if self.factored:
            if reward is not None:
                agents["reward"] = reward.unsqueeze(-1)
            if valid is not None:
                agents["action_mask"] = valid
            out["state"] = agent_state(state["positions"], goals, self._goal_distance(flat_cells, rows),
                                       self.height, self.width)
            out["agents"] = TensorDict._new_unsafe(
                {k: shaped(v) for k, v in agents.items()}, batch_size=(*batch, self.num_agents), device=self.device,
            )
        elif valid is not None:
            out["action_mask"] = joint_action_mask(valid, self._joint_actions)
        # Every entry is built here with its spec's shape, dtype and device: skip TensorDict's checks.
        return TensorDict._new_unsafe(
            {k: v if isinstance(v, TensorDictBase) else shaped(v) for k, v in out.items()},
            batch_size=batch,
            device=self.device,
        )

    # ------------------------------------------------------------------ EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        N, n = self._num_envs, self.num_agents
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(N)
        partial = mask is not None and self._last is not None and not bool(mask.all())
        idx = mask.nonzero().squeeze(-1) if partial else torch.arange(N, device=self.device)
        if len(idx):
            blocked, starts, goals, dist = self.source.sample(len(idx), self._rng, self.device)
            self._starts[idx] = starts
            # Out of place: earlier outputs hand out ``_goals`` and ``_blocked`` themselves, so keep theirs intact.
            self._goals = self._goals.index_copy(0, idx, goals)
            self._blocked = self._blocked.index_copy(0, idx, blocked)
            self._free[idx], self._goal_cells[idx] = framed_free_cells(blocked), framed_cells(goals, self.width)
            self._dist[idx] = dist.reshape(len(idx), n, -1).to(torch.float32)
            self._static_obs[idx] = self._obs_kind.static(blocked, goals, self._dist[idx]).to(self._static_obs.dtype)
            if self.factored and not self._fov:
                self._agent_static[idx] = self._obs_kind.agent_static(self._static_obs[idx], goals, self.width)
        k, dev = len(idx), self.device
        starts = self._starts[idx]
        at_goal = (starts == self._goals[idx]).all(-1)
        fresh = {  # the first state of the k elements being reset
            "positions": starts,
            "at_goal": at_goal,
            "reached": at_goal.clone(),
            "collided": torch.zeros(k, n, dtype=torch.bool, device=dev),
            "arrival_step": torch.zeros(k, n, dtype=torch.long, device=dev),
            "collisions": torch.zeros(k, 1, dtype=torch.long, device=dev),
            "step_count": torch.zeros(k, 1, dtype=torch.long, device=dev),
        }
        if self._fov:  # where the agents stood one step before: at reset, where they stand
            self._previous = self._previous.index_copy(0, idx, starts) if partial else starts.clone()
        if partial:
            # The others keep their data (the input's where it has it, the last output's otherwise):
            # write the k reset elements into it, one masked write per key.
            zeros = torch.zeros(k, n, dtype=torch.float32, device=dev)
            new = self._output(fresh, framed_cells(starts, self.width), {key: zeros for key in REWARD_KEYS}, rows=idx)
            kept = tensordict if "positions" in tensordict.keys() else None
            out = _write_rows(new, idx, kept, self._last, whole={"grid": self._blocked, "goals": self._goals})
        else:
            zeros = torch.zeros(N, n, dtype=torch.float32, device=dev)
            out = self._output(fresh, framed_cells(starts, self.width), {key: zeros for key in REWARD_KEYS})
        self._last = out
        return out

    def _reset_proc_data(self, tensordict, tensordict_reset):
        """TorchRL's, without its merge of a partial reset (a ``torch.where`` over every key of the state).

        :meth:`_reset` returns every batch element, those not reset as they were, so the input is only
        updated; what it holds besides the env's keys (the action, rewards) reads 0 on the reset
        elements, as after TorchRL's merge. Under a :class:`~torchrl.envs.TransformedEnv` TorchRL's own merge runs.
        """
        if tensordict is None:
            return super()._reset_proc_data(tensordict, tensordict_reset)
        self._complete_done(self.full_done_spec, tensordict_reset)
        self._reset_check_done(tensordict, tensordict_reset)
        mask = tensordict.pop("_reset", None)
        if mask is not None and not bool(mask.all()):
            rows = mask.reshape(-1).nonzero().squeeze(-1)
            for key in set(tensordict.keys(True, True)) - set(tensordict_reset.keys(True, True)):
                tensordict.set(key, tensordict.get(key).index_fill(0, rows, 0))
        return tensordict.update(tensordict_reset)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        N, n = self._num_envs, self.num_agents
        actions = self._agent_actions(tensordict)
        positions = self._flat(tensordict, "positions", n, 2)
        reached = self._flat(tensordict, "reached", n)
        step_count = self._flat(tensordict, "step_count", 1) + 1
        arrival_step = self._flat(tensordict, "arrival_step", n)

        here = framed_cells(positions, self.width)
        cells, collided = resolve_framed_moves(here, actions, self._free, self.width, self.collisions)
        new_positions = table_lookup(self._cell_positions, cells)
        was_at_goal = here == self._goal_cells
        at_goal = cells == self._goal_cells
        if self._heuristic is no_shaping:  # the plain reward: no distances to look up
            shaping = torch.zeros(N, n, dtype=torch.float32, device=self.device)
        else:
            man_before, bfs_before = self._distances(positions, here)
            man_after, bfs_after = self._distances(new_positions, cells)
            shaping = self._heuristic(ShapingInputs(man_before, man_after, bfs_before, bfs_after, self.gamma))
        components, reward = reward_terms(  # reward: per agent (N, n); _output sums it into the team reward
            collided, at_goal, was_at_goal, shaping, self.rewards, self.heuristic_weight, self.gamma
        )
        state = {
            "positions": new_positions,
            "at_goal": at_goal,
            "reached": reached | at_goal,
            "collided": collided,
            "arrival_step": torch.where(at_goal & ~was_at_goal, step_count, arrival_step),
            "collisions": self._flat(tensordict, "collisions", 1) + collided.sum(-1, keepdim=True),
            "step_count": step_count,
        }
        if self._fov:
            self._previous = positions
        out = self._output(state, cells, components, reward)
        self._last = out
        return out

    def _agent_actions(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Per-agent action ids ``(N, n)``: the factored actions as given, or the joint id decoded."""
        N, n = self._num_envs, self.num_agents
        if self.factored:
            actions, high, name = self._flat(tensordict, ("agents", "action"), n), NUM_ACTIONS, "per-agent action"
        else:
            actions, high, name = tensordict.get("action").reshape(N), self._num_joint_actions, "action id"
        lowest, highest = torch.stack(torch.aminmax(actions)).tolist()  # one host sync
        if lowest < 0 or highest >= high:
            bad = actions[(actions < 0) | (actions >= high)][0].item()
            bounds = f"[0, {high})" if self.factored else f"[0, 5**{n}) = [0, {high})"
            raise ValueError(f"{name} {bad} outside {bounds}")
        return actions if self.factored else table_lookup(self._joint_actions, actions)
