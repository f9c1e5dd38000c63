"""A gymnasium view of one MAPF instance, backed by an unbatched :class:`MAPFEnv`.

The rules live once, in :class:`MAPFEnv` and :mod:`.dynamics`; this adapter
only converts tensors to numpy. Importing this module registers:

- ``mapf_torchrl/MAPF-v0``: the seed instance with 2 agents;
- ``mapf_torchrl/MAPF-seed3-v0``, ``mapf_torchrl/MAPF-seed4-v0``: 3 and 4 agents.

Usage::

    import gymnasium
    import mapf_torchrl.envs.gym_env  # registers the ids
    env = gymnasium.make("mapf_torchrl/MAPF-v0", render_mode="rgb_array")

or, without the import, ``gymnasium.make("mapf_torchrl.envs.gym_env:mapf_torchrl/MAPF-v0")``.
Gymnasium 1.x has no plugin entry points, so nothing registers on ``import gymnasium``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from .dynamics import num_joint_actions
from .instances import seed_instance
from .mapf_env import AGENT, FREE, REWARD_KEYS, MAPFEnv

NAMESPACE = "mapf_torchrl"
ENV_IDS = {
    f"{NAMESPACE}/MAPF-v0": dict(num_agents=2),
    f"{NAMESPACE}/MAPF-seed3-v0": dict(num_agents=3),
    f"{NAMESPACE}/MAPF-seed4-v0": dict(num_agents=4),
}


class MAPFGymEnv(gymnasium.Env):
    """Centralized MAPF as a single-instance ``gymnasium.Env``.

    Args:
        grid: 0/1 grid (1 = block); ``None`` uses the seed instance with ``num_agents`` agents.
        starts: ``(row, col)`` per agent (with ``grid``).
        goals: ``(row, col)`` per agent (with ``grid``).
        num_agents: agents of the seed instance when ``grid`` is ``None``.
        max_steps: episode length before ``truncated``.
        heuristic: shaping heuristic name (see :mod:`.rewards`).
        render_mode: ``None`` or ``"rgb_array"``.
        **mapf_kwargs: further :class:`MAPFEnv` arguments (``heuristic_weight``, ``rewards``,
            ``source``, ...); a ``source`` replaces ``grid``/``starts``/``goals``.

    Spaces:
        observation: ``Box(1, 100 + n - 1, (H*W,), float32)``, the seed encoding of
        :class:`MAPFEnv`. action: ``Discrete(5**n)`` joint ids (agent 0 least significant).

    ``step`` returns the team reward as a float and ``info`` with numpy ``positions``,
    ``goals``, ``at_goal``, ``collided``, ``step_count``, ``collisions`` and
    ``reward_components`` (a dict of ``(n,)`` arrays); ``reset`` returns the same info.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        grid=None,
        starts=None,
        goals=None,
        *,
        num_agents: int = 2,
        max_steps: int = 64,
        heuristic: str = "none",
        render_mode: str | None = None,
        **mapf_kwargs: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        if grid is None and starts is None and goals is None and "source" not in mapf_kwargs:
            inst = seed_instance(num_agents)
            grid, starts, goals = inst.grid.astype(np.int64), inst.starts, inst.goals
        if "batch_size" in mapf_kwargs:
            raise ValueError("MAPFGymEnv is one unbatched instance; use gymnasium's vector envs or a batched MAPFEnv")
        self.mapf = MAPFEnv(grid, starts, goals, max_steps=max_steps, heuristic=heuristic, **mapf_kwargs)
        self.render_mode = render_mode
        self.num_agents, self.height, self.width = self.mapf.num_agents, self.mapf.height, self.mapf.width
        self.observation_space = spaces.Box(
            low=FREE, high=AGENT + self.num_agents - 1, shape=(self.height * self.width,), dtype=np.float32
        )
        self.action_space = spaces.Discrete(num_joint_actions(self.num_agents))
        self._td = None

    # ------------------------------------------------------------------ helpers
    def _obs(self) -> np.ndarray:
        return self._td["observation"].numpy().astype(np.float32, copy=True)

    def _info(self) -> dict[str, Any]:
        td = self._td
        return {
            "positions": td["positions"].numpy().copy(),
            "goals": td["goals"].numpy().copy(),
            "at_goal": td["at_goal"].numpy().copy(),
            "collided": td["collided"].numpy().copy(),
            "step_count": int(td["step_count"].item()),
            "collisions": int(td["collisions"].item()),
            "reward_components": {k: td["reward_components", k].numpy().copy() for k in REWARD_KEYS},
        }

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` seeds both ``np_random`` and the inner env's generator."""
        super().reset(seed=seed)
        if seed is not None:
            self.mapf.set_seed(int(seed))
        self._td = self.mapf.reset()
        return self._obs(), self._info()

    def step(self, action):
        """Apply joint action ``action`` (an int in ``[0, 5**n)``)."""
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        action = int(np.asarray(action).reshape(()))
        if not 0 <= action < self.action_space.n:
            raise ValueError(f"action {action} outside Discrete({self.action_space.n})")
        td = self._td.clone(False)
        td["action"] = torch.tensor(action, dtype=torch.long)
        self._td = self.mapf.step(td)["next"]
        reward = float(self._td["reward"].item())
        terminated = bool(self._td["terminated"].item())
        truncated = bool(self._td["truncated"].item())
        return self._obs(), reward, terminated, truncated, self._info()

    def render(self):
        """The current state as an RGB array (``render_mode="rgb_array"``), else ``None``."""
        if self.render_mode != "rgb_array" or self._td is None:
            return None
        from ..render import render_frame

        td = self._td
        return render_frame(td["observation"], td["positions"], td["goals"], self.height, self.width)


def register_envs() -> None:
    """Register :data:`ENV_IDS` with gymnasium (idempotent)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=f"{__name__}:MAPFGymEnv", kwargs=kwargs)


register_envs()

__all__ = ["ENV_IDS", "MAPFGymEnv", "register_envs"]
