"""``algo=qmix``: monotonic mixing (TorchRL ``QMixer``) of the per-agent values on the env's compact global state."""

from __future__ import annotations

from torchrl.modules.models.multiagent import QMixer

from .common import Algorithm
from .vdn import mixer_loss


class QMIX(Algorithm):
    """The mixer's hypernetworks read the env's ``"state"`` (positions, goals, distances to go), not the joint planes."""

    name, action_mode = "qmix", "factored"

    @classmethod
    def check(cls, cfg) -> None:
        super().check(cfg)
        if cfg.algo.mixing_embed_dim < 1:
            raise ValueError(f"algo.mixing_embed_dim must be >= 1, got {cfg.algo.mixing_embed_dim}")

    def loss_module(self, actor, env):
        state_shape = env.observation_spec["state"].shape[len(env.batch_size):]
        mixer = QMixer(state_shape=state_shape, mixing_embed_dim=self.cfg.algo.mixing_embed_dim,
                       n_agents=env.num_agents, device=env.device)
        return mixer_loss(self.cfg, actor, mixer, env, extra_in_keys=("state",))
