"""``algo=qmix``: monotonic mixing (TorchRL ``QMixer``) of the per-agent values on the env's compact global state."""

from __future__ import annotations

from torchrl.modules.models.multiagent import QMixer

from ..comm import COMM_STATE
from .common import Algorithm
from .vdn import mixer_loss


class QMIX(Algorithm):
    """The mixer's hypernetworks read the env's ``"state"`` (positions, goals, distances to go), not the joint planes.

    With ``model=comm`` they read the actor's pooled agent embeddings (``comm.COMM_STATE``) instead, which
    do not depend on the map size; TorchRL's ``QMixer`` still sizes its weights by the agent count.
    """

    name, action_mode, mixes_embeddings = "qmix", "factored", True

    @classmethod
    def check(cls, cfg) -> None:
        super().check(cfg)
        if cfg.algo.mixing_embed_dim < 1:
            raise ValueError(f"algo.mixing_embed_dim must be >= 1, got {cfg.algo.mixing_embed_dim}")

    def loss_module(self, actor, env):
        if self.cfg.model.name == "comm":
            state, state_shape = COMM_STATE, (2 * self.cfg.model.hidden[0],)
        else:
            state, state_shape = "state", env.observation_spec["state"].shape[len(env.batch_size):]
        mixer = QMixer(state_shape=state_shape, mixing_embed_dim=self.cfg.algo.mixing_embed_dim,
                       n_agents=env.num_agents, device=env.device)
        return mixer_loss(self.cfg, actor, mixer, env, extra_in_keys=(state,))
