"""Q-networks over the joint action space, one registry (the ``model`` Hydra group).

A network is ``features → MLP (ReLU) → one Q-value per joint action`` (no output
activation). The features depend on the env's observation
(:mod:`mapf_torchrl.envs.observations`):

* the seed's flat encoding (``observation=seed``, values up to 100 + n) is turned into
  features inside the model, so the encoding itself stays the observation:
  ``input="scale"`` divides by the largest code (the seed's raw input, normalised);
  ``input="onehot"`` makes one plane for blocks, one for goals, one per agent — the
  agent planes tell agents apart, which the scaled values (1.00 vs 0.99) hardly do;
* stacked planes (``channels``, ``distance``) are flattened (``mlp``) or convolved (``cnn``).

The per-agent algorithms (``algo=iql|vdn|qmix``) build the same networks on one agent's
agent-centric planes ``(5, H, W)`` (:func:`make_agent_qnet`) with ``5`` outputs: the
parameters are shared by all agents, applied over the ``(*B, n)`` leading dimensions, so
the network does not depend on ``n`` (unless ``agent_id`` appends the agent's one-hot index).
"""

from __future__ import annotations

import inspect
import math
from typing import Callable, Sequence

import torch
from torch import nn

from .envs.dynamics import (NUM_ACTIONS, framed_cell_positions, framed_cells, framed_free_cells, joint_action_table,
                             joint_successors, table_lookup)
from .envs.observations import AGENT, BLOCK, DISTANCE_STEP, GOAL

MODELS: dict[str, Callable[..., nn.Module]] = {}


def register_model(name: str):
    """Register a factory ``(obs_shape, num_agents, num_actions, observation, **cfg) -> nn.Module``."""

    def deco(fn):
        MODELS[name] = fn
        return fn

    return deco


class SeedEncoding(nn.Module):
    """Features of the seed's encoding ``(..., H·W)``: scaled values or one-hot planes."""

    def __init__(self, num_cells: int, num_agents: int, mode: str = "onehot"):
        super().__init__()
        if mode not in ("scale", "onehot"):
            raise ValueError(f"model input must be 'scale' or 'onehot', got {mode!r}")
        self.mode, self.num_agents = mode, num_agents
        self.out_features = num_cells if mode == "scale" else num_cells * (2 + num_agents)
        codes = torch.tensor([BLOCK, GOAL, *[AGENT + i for i in range(num_agents)]])
        self.register_buffer("codes", codes, persistent=False)
        self.scale = AGENT + num_agents - 1

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.mode == "scale":
            return obs / self.scale
        # As in the seed's encoding, an agent standing on its goal hides that goal.
        planes = (obs.unsqueeze(-2) == self.codes.unsqueeze(-1)).to(obs.dtype)
        return planes.flatten(-2)


def _check_planes(obs_shape: Sequence[int]) -> None:
    if len(obs_shape) != 3:
        raise ValueError(
            f"this model reads stacked planes (C, H, W), the observation is {tuple(obs_shape)}: "
            "use observation=channels or observation=distance"
        )


class PlaneFeatures(nn.Module):
    """Stacked planes ``(..., C, H, W)`` flattened."""

    def __init__(self, obs_shape: Sequence[int]):
        super().__init__()
        _check_planes(obs_shape)
        self.out_features = math.prod(obs_shape)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.flatten(-3)


class AgentConvFeatures(nn.Module):
    """3×3 convolutions (ReLU, same size) over the planes, read out in a window around each agent.

    Agent ``i``'s features are the ``(2r + 1)²`` cells around its position (found through its
    position plane, channel ``1 + i``) of every input plane and of every convolution feature:
    its neighbourhood — blocks, other agents, the slope of each distance field — wherever it is.
    A window readout of a stack of convolutions is the CNN evaluated only at the agents' cells,
    so it costs a gather, not a dense layer over the whole grid; ``channels=[]`` reads the raw planes.
    Output: ``n · (C + Σ channels) · (2r + 1)²`` features.
    """

    def __init__(self, obs_shape: Sequence[int], num_agents: int, channels: Sequence[int] = (), radius: int = 2):
        super().__init__()
        _check_planes(obs_shape)
        if radius < 0:
            raise ValueError(f"model.radius must be >= 0, got {radius}")
        C, H, W = obs_shape
        self.convs = nn.ModuleList()
        width = C
        for c in channels:
            self.convs.append(nn.Conv2d(C, c, 3, padding=1))
            C, width = c, width + c
        self.num_agents, self.radius, self.grid = num_agents, radius, (H, W)
        side = 2 * radius + 1
        rows, cols = torch.meshgrid(torch.arange(side), torch.arange(side), indexing="ij")
        # Offsets of the window's cells in the padded grid, relative to its top-left corner.
        self.register_buffer("window", (rows * (W + 2 * radius) + cols).flatten(), persistent=False)
        self.out_features = num_agents * width * side * side

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.flat(self.patches(obs), obs.shape[:-3])

    def flat(self, patches: torch.Tensor, lead: Sequence[int]) -> torch.Tensor:
        """The features ``(*lead, out_features)`` of :meth:`patches` of observations with batch shape ``lead``."""
        return patches.reshape(*lead, self.out_features)

    def patches(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, n, C', (2r + 1)²)``: every plane and feature map in each agent's window (``B`` = flat lead)."""
        n, r = self.num_agents, self.radius
        (_, W), x = self.grid, obs.reshape(-1, *obs.shape[-3:])
        planes = [x]
        for conv in self.convs:
            planes.append(torch.relu(conv(planes[-1])))
        f = nn.functional.pad(torch.cat(planes, 1), (r, r, r, r)).flatten(-2)  # (B, C', (H+2r)(W+2r))
        cell = x[:, 1 : 1 + n].flatten(-2).argmax(-1)  # (B, n): flat cell of each agent
        corner = (cell // W) * (W + 2 * r) + cell % W  # the window's top-left cell, padded coordinates
        index = (corner.unsqueeze(-1) + self.window).flatten(1)  # (B, n·K)
        patches = f.gather(2, index.unsqueeze(1).expand(-1, f.shape[1], -1))  # (B, C', n·K)
        return patches.reshape(len(x), f.shape[1], n, -1).transpose(1, 2)  # (B, n, C', K)


class AgentBranches(nn.Module):
    """Per-agent advantages ``(B, n, 5)`` from each agent's own window, one network shared by all agents.

    Reads the windows of :meth:`AgentConvFeatures.patches` ``(B, n, C', K)`` made agent-centric:
    blocks, agent ``i``'s own position, its own goal plane, the other agents' positions (summed).
    Weight sharing learns the single-agent skill — descend your own distance field, keep off
    blocks — once for all agents.
    """

    def __init__(self, num_agents: int, radius: int, hidden: int = 128):
        super().__init__()
        n, side = num_agents, 2 * radius + 1
        self.num_agents = n
        agent = torch.arange(n)
        self.register_buffer("agent", agent, persistent=False)
        self.register_buffer("own", 1 + agent, persistent=False)  # channel of agent i's position
        self.register_buffer("goal", 1 + n + agent, persistent=False)  # channel of agent i's goal plane
        self.mlp = nn.Sequential(nn.Linear(4 * side * side, hidden), nn.ReLU(), nn.Linear(hidden, NUM_ACTIONS))

    def forward(self, p: torch.Tensor) -> torch.Tensor:
        """Advantages ``(B, n, 5)`` from :meth:`AgentConvFeatures.patches` ``p`` ``(B, n, C', K)``."""
        own, goal = p[:, self.agent, self.own], p[:, self.agent, self.goal]  # (B, n, K)
        others = p[:, :, 1 : 1 + self.num_agents].sum(2) - own
        return self.mlp(torch.stack([p[:, :, 0], own, goal, others], 2).flatten(-2))


class QNetwork(nn.Module):
    """``features`` → MLP (ReLU) → one Q-value per joint action.

    With ``agent_ids = n > 0`` the input is per agent, ``(*B, n, ...)``, and agent ``i``'s
    one-hot index is appended to its features. With ``dueling=True`` the head is split into a state value and
    advantages, ``Q = V + A − mean(A)`` (Wang et al., 2016): the value of a MAPF state is large
    next to the differences between joint actions, which a plain head blurs.

    With ``branches`` (an :class:`AgentBranches` over ``features``, an :class:`AgentConvFeatures`,
    whose windows both read: one gather per call) the joint advantage gets a per-agent part,
    ``A(s, a) = A_joint(s, a) + Σᵢ Aᵢ(s, aᵢ)`` (action branching, Tavakoli et al., 2018): what
    agent ``i``'s move is worth is learnt once for the ``5ⁿ⁻¹`` joint actions that share it,
    while ``A_joint`` keeps every joint action its own value (collisions). Still ``5ⁿ`` outputs.
    """

    def __init__(
        self,
        features: nn.Module,
        num_actions: int,
        hidden: Sequence[int] = (256, 256),
        init_std: float | None = None,
        dueling: bool = False,
        agent_ids: int = 0,
        branches: nn.Module | None = None,
    ):
        super().__init__()
        self.encoding = features
        self.agent_ids = agent_ids
        if agent_ids:
            self.register_buffer("ids", torch.eye(agent_ids), persistent=False)
        layers: list[nn.Module] = []
        width = features.out_features + agent_ids
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.mlp = nn.Sequential(*layers)
        self.head = nn.Linear(width, num_actions)
        self.value = nn.Linear(width, 1) if dueling else None
        self.branches = branches
        if branches is not None:
            n = branches.num_agents
            if num_actions != NUM_ACTIONS**n:
                raise ValueError(f"model.branching: {num_actions} outputs are not the 5**{n} joint actions")
            # (n·5, 5ⁿ) one-hot: row i·5 + aᵢ is 1 at every joint action in which agent i takes aᵢ.
            table = joint_action_table(n)
            member = torch.zeros(n * NUM_ACTIONS, num_actions)
            member.scatter_(0, (torch.arange(n) * NUM_ACTIONS + table).T, 1.0)
            self.register_buffer("member", member, persistent=False)
        if init_std is not None:
            for m in self.modules():
                if isinstance(m, (nn.Linear, nn.Conv2d)):
                    nn.init.normal_(m.weight, 0.0, init_std)
                    nn.init.normal_(m.bias, 0.0, init_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.branches is not None:
            lead = obs.shape[:-3]
            patches = self.encoding.patches(obs)  # the windows, gathered once for both heads
            features = self.encoding.flat(patches, lead)
            per_agent = self.branches(patches).reshape(*lead, -1)  # (..., n·5)
        else:
            features = self.encoding(obs)
        if self.agent_ids:  # per-agent input (*B, n, ...): append agent i's one-hot index to its features
            features = torch.cat([features, self.ids.expand(*features.shape[:-1], self.agent_ids)], -1)
        features = self.mlp(features)
        q = self.head(features)
        if self.branches is not None:
            q = q + per_agent @ self.member
        if self.value is not None:
            q = self.value(features) + q - q.mean(-1, keepdim=True)
        return q


def input_features(obs_shape: Sequence[int], num_agents: int, observation: str, input: str) -> nn.Module:
    """The features an MLP reads: :class:`SeedEncoding` of the seed's encoding, else the flattened planes."""
    if observation == "seed":
        return SeedEncoding(math.prod(obs_shape), num_agents, input)
    return PlaneFeatures(obs_shape)


def _no_branching(branching: bool) -> None:
    if branching:
        raise ValueError("model.branching reads each agent's window: use model=cnn")


@register_model("seed")
def seed_qnet(obs_shape, num_agents, num_actions, observation="seed", hidden=(20, 40), input="scale",
              init_std=0.1, dueling=False, agent_ids=0, branching=False):
    """Seed §3.1: H·W → 20 → 40 → 5ⁿ, ReLU, weights N(0, 0.1)."""
    _no_branching(branching)
    features = input_features(obs_shape, num_agents, observation, input)
    return QNetwork(features, num_actions, hidden, init_std, dueling, agent_ids)


@register_model("mlp")
def mlp_qnet(obs_shape, num_agents, num_actions, observation="seed", hidden=(256, 256), input="onehot",
             init_std=None, dueling=True, agent_ids=0, branching=False):
    """A wider dueling MLP (the default on the seed instances: see the README's model comparison)."""
    _no_branching(branching)
    features = input_features(obs_shape, num_agents, observation, input)
    return QNetwork(features, num_actions, hidden, init_std, dueling, agent_ids)


@register_model("cnn")
def cnn_qnet(obs_shape, num_agents, num_actions, observation="distance", hidden=(256, 256), channels=(),
             radius=2, init_std=None, dueling=True, agent_ids=0, branching=False):
    """3×3 convolutions over stacked planes read out around the agents' cells, then a dueling MLP head."""
    features = AgentConvFeatures(obs_shape, num_agents, channels, radius)
    branches = AgentBranches(num_agents, radius) if branching else None
    return QNetwork(features, num_actions, hidden, init_std, dueling, agent_ids, branches)


@register_model("comm")
def comm_qnet(obs_shape, num_agents, num_actions, observation="fov", hidden=(64,), comm_rounds=2, comm_radius=None,
              max_neighbours=8, heads=4, conv_channels=32, ensemble=1, agent_ids=0, branching=False):
    """Per-agent views, attention over neighbours, Q-head (:class:`~mapf_torchrl.comm.CommQNet`).

    It reads several keys (view, scalars, positions), so the per-agent algorithms build it as a whole
    actor (:func:`~mapf_torchrl.comm.make_comm_actor`); this entry names it and its options.
    """
    raise ValueError("model=comm is a per-agent network on observation=fov: use algo=iql, vdn or qmix")


class DistancePrior(nn.Module):
    """Minus ``weight`` × the agents' BFS steps to their goals after an action, read off distance planes.

    On planes ``[blocks, position_0 … position_{n-1}, distance_0 … distance_{n-1}, …]`` (the
    ``distance`` observation, and its agent-centric form with ``n = 1``), the prior of a joint
    action is ``−weight / DISTANCE_STEP × Σᵢ dᵢ`` over the cells the agents reach under the env's
    rules (:func:`~mapf_torchrl.envs.dynamics.joint_successors`: blocked and conflicting moves
    cancelled); an agent-centric network sees only its own agent, so its prior ignores the others.
    Added to a Q-network's output, the untrained network plays
    :class:`~mapf_torchrl.policies.ShortestPathPolicy` and learning fits the residual.
    """

    def __init__(self, obs_shape: Sequence[int], num_agents: int, num_actions: int, weight: float):
        super().__init__()
        C, H, W = obs_shape
        if C < 1 + 2 * num_agents or num_actions != NUM_ACTIONS**num_agents:
            raise ValueError(f"model.distance_prior reads distance planes (1 + 2n, H, W) and scores the 5^n joint "
                             f"actions, got planes {tuple(obs_shape)} and {num_actions} actions")
        self.n, self.grid, self.weight = num_agents, (H, W), weight
        self.register_buffer("joint", joint_action_table(num_agents), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        (H, W), n, x = self.grid, self.n, obs.reshape(-1, *obs.shape[-3:])
        cell = x[:, 1 : 1 + n].flatten(-2).argmax(-1)  # (B, n) flat cells
        here = framed_cells(torch.stack([cell // W, cell % W], -1), W)
        successors = joint_successors(here, framed_free_cells(x[:, 0] > 0.5), W, self.joint)  # (B, J, n)
        rc = table_lookup(framed_cell_positions(H, W, obs.device), successors)
        flat = rc[..., 0] * W + rc[..., 1]
        fields = x[:, 1 + n : 1 + 2 * n].flatten(-2)  # (B, n, H·W)
        dist = fields.unsqueeze(1).expand(*flat.shape, H * W).gather(3, flat.unsqueeze(-1)).squeeze(-1)
        return (-self.weight / DISTANCE_STEP * dist.sum(-1)).reshape(*obs.shape[:-3], -1)


class WithPrior(nn.Module):
    """``net(obs) + prior(obs)``: a Q-network learning the residual over a fixed prior."""

    def __init__(self, net: nn.Module, prior: nn.Module):
        super().__init__()
        self.net, self.prior = net, prior

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs) + self.prior(obs)


#: The ``model`` config fields a factory may read (the others are the algorithm's: agent_id, distance_prior).
NETWORK_FIELDS = ("hidden", "input", "init_std", "dueling", "channels", "radius", "branching", "comm_rounds",
                  "comm_radius", "max_neighbours", "heads", "conv_channels", "ensemble")


def model_kwargs(model_cfg) -> dict:
    """The ``model`` config's values that ``MODELS[model_cfg.name]`` reads, as keyword arguments.

    Raises:
        ValueError: an unknown model, or a value changed from its default that this model does not read
            (``model=mlp model.channels=[8]`` would otherwise be silently ignored).
    """
    from .config import ModelConfig

    name = model_cfg.name
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    reads = inspect.signature(MODELS[name]).parameters
    default = ModelConfig()
    kwargs = {}
    for key in NETWORK_FIELDS:
        value = getattr(model_cfg, key)
        value = list(value) if isinstance(value, Sequence) and not isinstance(value, str) else value
        if key in reads:
            kwargs[key] = value
        elif value != getattr(default, key):
            readers = sorted(m for m, f in MODELS.items() if key in inspect.signature(f).parameters)
            raise ValueError(f"model.{key}={value}: model={name} does not read it (model={'|'.join(readers)} does)")
    return kwargs


def make_qnet(name: str, obs_shape: Sequence[int], num_agents: int, num_actions: int, distance_prior: float = 0.0,
              **kwargs) -> nn.Module:
    """Build ``MODELS[name]`` (plus a :class:`DistancePrior` of weight ``distance_prior`` when > 0);
    ``ValueError`` naming the known models otherwise."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    if distance_prior < 0:
        raise ValueError(f"model.distance_prior must be >= 0, got {distance_prior}")
    net = MODELS[name](tuple(obs_shape), num_agents, num_actions, **kwargs)
    if distance_prior > 0:
        net = WithPrior(net, DistancePrior(obs_shape, num_agents, num_actions, distance_prior))
    return net


def make_agent_qnet(name: str, agent_obs_shape: Sequence[int], num_agents: int, agent_id: bool = False,
                    **kwargs) -> nn.Module:
    """``MODELS[name]`` as one shared-parameter network per agent: agent-centric planes ``(5, H, W)`` → 5 Q-values.

    Each agent is seen as the only agent of its own planes (its position is channel 1), so ``cnn``
    reads out the window around it and ``mlp``/``seed`` flatten its planes. ``agent_id`` appends
    agent ``i``'s one-hot index among ``num_agents`` (the network then fits that ``n`` only).
    """
    if len(agent_obs_shape) != 3:
        raise ValueError(f"per-agent Q-networks read agent-centric planes (C, H, W), got {tuple(agent_obs_shape)}")
    kwargs = {**kwargs, "observation": "agent"}  # planes, never the seed encoding
    return make_qnet(name, agent_obs_shape, 1, NUM_ACTIONS, agent_ids=num_agents if agent_id else 0, **kwargs)
