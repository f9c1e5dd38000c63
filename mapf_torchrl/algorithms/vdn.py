"""``algo=vdn``: value decomposition, Q_tot = Σᵢ Qᵢ (TorchRL ``VDNMixer``), one TD target on the team reward."""

from __future__ import annotations

from tensordict.nn import TensorDictModule
from torchrl.modules.models.multiagent import VDNMixer
from torchrl.objectives.multiagent import QMixerLoss

from .common import Algorithm


def mixer_loss(cfg, actor, mixer, env, extra_in_keys=()) -> QMixerLoss:
    """TorchRL's ``QMixerLoss``: ``mixer`` of the agents' chosen values, one TD target on the team reward.

    No double DQN here: QMixerLoss bootstraps with the target network's per-agent maxima.
    """
    group = env.action_key[:-1]
    module = TensorDictModule(mixer, in_keys=[(*group, "chosen_action_value"), *extra_in_keys],
                              out_keys=["chosen_action_value"])
    loss = QMixerLoss(actor, module, loss_function=cfg.loss_function, delay_value=True, action_space="categorical")
    loss.set_keys(action_value=(*group, "action_value"), local_value=(*group, "chosen_action_value"),
                  action=env.action_key)
    return loss


class VDN(Algorithm):
    name, action_mode = "vdn", "factored"

    def loss_module(self, actor, env):
        return mixer_loss(self.cfg, actor, VDNMixer(n_agents=env.num_agents, device=None), env)
