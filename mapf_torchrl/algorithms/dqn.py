"""``algo=dqn``: the seed's centralized DQN, one Q-network over the 5ⁿ joint actions (TorchRL ``DQNLoss``)."""

from __future__ import annotations

from torchrl.objectives import DQNLoss

from .common import Algorithm


class DQN(Algorithm):
    """One TD target per joint transition on the team reward; double DQN when ``cfg.double_dqn``."""

    name, action_mode = "dqn", "joint"

    def loss_module(self, actor, env):
        return DQNLoss(actor, loss_function=self.cfg.loss_function, delay_value=True, double_dqn=self.cfg.double_dqn)
