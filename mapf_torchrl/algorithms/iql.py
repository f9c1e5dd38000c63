"""``algo=iql``: independent Q-learning, one shared per-agent network, each agent's DQN on its own reward."""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.objectives import DQNLoss

from .common import Algorithm, key_order


class IndependentDQNLoss(DQNLoss):
    """TorchRL's ``DQNLoss`` on the agents' keys: every agent its own TD target on its own reward.

    Independent Q-learning (Tan, 1993) with one shared network: agent ``i`` regresses
    ``Q(o_i, a_i)`` on ``r_i + γ·max Q_target(o'_i, ·)`` (double DQN if set). Each agent learns
    from its own ``("agents", "reward")`` rather than from the team reward: with the team reward
    and no mixer, an agent's target would carry the other agents' rewards, noise it cannot
    attribute. The env's shared ``done``/``terminated`` (:attr:`shared_done_keys`) are broadcast
    over the agents, and the replay priority of a transition is its largest per-agent squared TD error.
    """

    def __init__(self, *args, shared_done_keys: dict, **kwargs):
        super().__init__(*args, **kwargs)
        #: the loss's per-agent done keys → the env's shared ones, both under "next"
        self.shared_done_keys = shared_done_keys

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        nxt = tensordict.get("next")
        agents = nxt.get(self.tensor_keys.action[:-1])  # the group, batch (B, n)
        for agent_key, shared in self.shared_done_keys.items():
            nxt.set(agent_key, nxt.get(shared).unsqueeze(-2).expand(*agents.batch_size, 1))
        weight_key = self.tensor_keys.priority_weight
        weights = tensordict.get(weight_key, None)
        if weights is not None and weights.dim() == tensordict.batch_dims:  # (B,) → (B, n), as the loss
            tensordict.set(weight_key, weights.unsqueeze(-1).expand(agents.batch_size))
        out = super().forward(tensordict)
        tensordict.set(self.tensor_keys.priority, tensordict.get(self.tensor_keys.priority).amax(-2))
        return out


class IQL(Algorithm):
    name, action_mode = "iql", "factored"

    def loss_module(self, actor, env):
        group = env.action_key[:-1]
        reward = next(k for k in env.reward_keys if isinstance(k, tuple) and k[:-1] == group)
        # The env's done keys are shared; the loss reads them per agent (see IndependentDQNLoss).
        done = {(*group, k): k for k in ("done", "terminated")}
        loss = IndependentDQNLoss(actor, loss_function=self.cfg.loss_function, delay_value=True,
                                  double_dqn=self.cfg.double_dqn, action_space="categorical", shared_done_keys=done)
        loss.set_keys(action_value=(*group, "action_value"), action=env.action_key,
                      value=(*group, "chosen_action_value"), reward=reward,
                      done=(*group, "done"), terminated=(*group, "terminated"))
        return loss

    def replay_keys(self, loss, actor):
        # The per-agent done keys are made from the shared ones at loss time: store those.
        shared = {("next", *k): ("next", v) for k, v in loss.shared_done_keys.items()}
        return key_order(shared.get(k, k) for k in super().replay_keys(loss, actor))
