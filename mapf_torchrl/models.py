"""Q-networks over the joint action space, one registry (the ``model`` Hydra group).

Every network reads the seed's flat encoding unchanged (free 1, block 2,
goal 5, agent 100 + i) and turns it into features inside the model:

* ``input="scale"``: divide by the largest code, ``100 + n - 1`` (the seed's raw input, normalised);
* ``input="onehot"``: one plane for blocks, one for goals, one per agent — the
  agent planes tell agents apart, which the scaled values (1.00 vs 0.99) hardly do.
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import nn

from .envs.mapf_env import AGENT, BLOCK, GOAL

MODELS: dict[str, Callable[..., nn.Module]] = {}


def register_model(name: str):
    """Register a Q-network factory ``(num_cells, num_agents, num_actions, **cfg) -> nn.Module``."""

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


class QNetwork(nn.Module):
    """``SeedEncoding`` → MLP (ReLU) → one Q-value per joint action (no output activation).

    With ``dueling=True`` the head is split into a state value and advantages,
    ``Q = V + A − mean(A)`` (Wang et al., 2016): the value of a MAPF state is large
    next to the differences between joint actions, which a plain head blurs.
    """

    def __init__(
        self,
        num_cells: int,
        num_agents: int,
        num_actions: int,
        hidden: Sequence[int] = (256, 256),
        input: str = "onehot",
        init_std: float | None = None,
        dueling: bool = False,
    ):
        super().__init__()
        self.encoding = SeedEncoding(num_cells, num_agents, input)
        layers: list[nn.Module] = []
        width = self.encoding.out_features
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.mlp = nn.Sequential(*layers)
        self.head = nn.Linear(width, num_actions)
        self.value = nn.Linear(width, 1) if dueling else None
        if init_std is not None:
            for m in self.modules():
                if isinstance(m, nn.Linear):
                    nn.init.normal_(m.weight, 0.0, init_std)
                    nn.init.normal_(m.bias, 0.0, init_std)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        features = self.mlp(self.encoding(obs))
        q = self.head(features)
        if self.value is not None:
            q = self.value(features) + q - q.mean(-1, keepdim=True)
        return q


@register_model("seed")
def seed_qnet(num_cells, num_agents, num_actions, hidden=(20, 40), input="scale", init_std=0.1, dueling=False):
    """Seed §3.1: H·W → 20 → 40 → 5ⁿ, ReLU, weights N(0, 0.1)."""
    return QNetwork(num_cells, num_agents, num_actions, hidden, input, init_std, dueling)


@register_model("mlp")
def mlp_qnet(num_cells, num_agents, num_actions, hidden=(256, 256), input="onehot", init_std=None, dueling=True):
    """A wider dueling MLP on one-hot planes (the default: see the README's model comparison)."""
    return QNetwork(num_cells, num_agents, num_actions, hidden, input, init_std, dueling)


def make_qnet(name: str, num_cells: int, num_agents: int, num_actions: int, **kwargs) -> nn.Module:
    """Build ``MODELS[name]``; ``ValueError`` naming the known models otherwise."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    return MODELS[name](num_cells, num_agents, num_actions, **kwargs)
