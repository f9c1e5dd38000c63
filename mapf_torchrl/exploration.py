"""ε-greedy schedules as TorchRL ``EGreedyModule`` subclasses (the ``exploration`` Hydra group).

TorchRL's ε is the probability of a *random* action. The seed's §3.3 "ε" is the
probability of acting greedily, raised by 0.1 every K episodes; the staircase
below is that schedule written in TorchRL's convention (ε = 1 − greedy probability).
Both schedules are functions of counters kept in buffers, so they checkpoint
with ``state_dict`` and resume exactly.
"""

from __future__ import annotations

import torch
from torchrl.modules import EGreedyModule


class LinearEGreedyModule(EGreedyModule):
    """ε annealed linearly from ``eps_init`` to ``eps_end`` over ``annealing_num_steps`` frames.

    Computes ε in closed form from a frame counter, instead of the base class's
    one update per frame.
    """

    def __init__(self, spec, eps_init=1.0, eps_end=0.05, annealing_num_steps=100_000, **kwargs):
        super().__init__(spec, float(eps_init), float(eps_end), int(annealing_num_steps), **kwargs)
        self.register_buffer("frames", torch.zeros((), dtype=torch.long, device=self.eps.device))

    def step(self, frames: int = 1, episodes: int = 0) -> None:
        self.frames += frames
        frac = min(1.0, float(self.frames) / max(1, self.annealing_num_steps))
        self.eps.fill_(float(self.eps_init) + frac * (float(self.eps_end) - float(self.eps_init)))


class StaircaseEGreedyModule(EGreedyModule):
    """Seed §3.3: greedy probability ``1 − eps_init`` raised by 0.1 every ``every_episodes`` episodes, floored at
    ``eps_end``."""

    def __init__(self, spec, eps_init=1.0, eps_end=0.05, every_episodes=100, **kwargs):
        super().__init__(spec, float(eps_init), float(eps_end), 1, **kwargs)
        self.every_episodes = int(every_episodes)
        self.register_buffer("episodes", torch.zeros((), dtype=torch.long, device=self.eps.device))

    def step(self, frames: int = 1, episodes: int = 0) -> None:
        self.episodes += int(episodes)
        stairs = int(self.episodes) // max(1, self.every_episodes)
        self.eps.fill_(max(float(self.eps_end), float(self.eps_init) - 0.1 * stairs))


#: ``(action spec, exploration config, action-mask key or None, action key) -> EGreedyModule``.
#: With ``("agents", "action")`` every agent draws its own random action with probability ε.
EXPLORATIONS = {
    "linear": lambda spec, c, mask, key="action": LinearEGreedyModule(
        spec, c.eps_init, c.eps_end, c.annealing_frames, action_mask_key=mask, action_key=key
    ),
    "staircase": lambda spec, c, mask, key="action": StaircaseEGreedyModule(
        spec, c.eps_init, c.eps_end, c.every_episodes, action_mask_key=mask, action_key=key
    ),
}
