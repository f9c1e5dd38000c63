"""DQfD (Hester et al., 2018) on top of any algorithm's loss: ``demos.ratio > 0`` with ``demos.path``.

Each update's batch mixes the agent's own replay with planner demonstrations (a fraction ``demos.ratio``,
flagged by the ``"demo"`` key). :class:`LargeMarginLoss` keeps the algorithm's TD loss (TorchRL's ``DQNLoss``,
``QMixerLoss``, …) on the whole batch and adds, on the demonstrations only, the large-margin term

    J_E = max_a [Q(s, a) + l(a_E, a)] − Q(s, a_E),   l(a_E, a) = margin for a ≠ a_E, 0 for a = a_E,

per agent in the factored layout and over the 5ⁿ joint actions for ``dqn``, plus an L2 penalty on the
network's weights: ``loss = TD + weight · J_E + l2 · ||θ||²``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

DEMO_KEY = "demo"  #: bool ``(B,)``: the transition is a demonstration


def margin_term(logits: torch.Tensor, expert: torch.Tensor, margin: float) -> torch.Tensor:
    """``(M,)`` large-margin losses of Q-values ``(M, A)`` against expert actions ``(M,)``: 0 once the expert's
    action leads every other by at least ``margin``."""
    lifted = logits + margin * (1.0 - F.one_hot(expert, logits.shape[-1]).to(logits.dtype))
    return lifted.max(-1).values - logits.gather(-1, expert.unsqueeze(-1)).squeeze(-1)


class LargeMarginLoss(LossModule):
    """An algorithm's TD loss plus DQfD's large-margin term on the demonstrations of the batch, and L2.

    Args:
        td_loss: the algorithm's own loss (its keys, target network and value estimator unchanged).
        actor: the Q-value actor ``td_loss`` trains (the margin reads its Q-values).
        margin: ``l`` for a non-expert action.
        weight: of the margin term.
        l2: of the squared weights of ``actor``.

    Writes ``loss`` (the sum), ``loss_td``, ``loss_margin`` and ``loss_l2``.
    """

    def __init__(self, td_loss: LossModule, actor, margin: float = 0.8, weight: float = 1.0, l2: float = 1e-5):
        super().__init__()
        self.td_loss, self.actor = td_loss, actor
        self.margin, self.weight, self.l2 = float(margin), float(weight), float(l2)

    @property
    def in_keys(self):
        return self.td_loss.in_keys

    @property
    def tensor_keys(self):
        return self.td_loss.tensor_keys

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        from ..pretrain import action_logits

        out = self.td_loss(tensordict)
        td_term = out["loss"]
        demo = tensordict.get(DEMO_KEY, None)
        margin = td_term.new_zeros(())
        if demo is not None and bool(demo.any()):
            logits, expert = action_logits(self.actor, tensordict[demo.reshape(-1)])
            margin = margin_term(logits, expert, self.margin).mean()
        l2 = sum(p.pow(2).sum() for p in self.actor.parameters())
        out.set("loss_td", td_term.detach())
        out.set("loss_margin", margin.detach())
        out.set("loss_l2", l2.detach())
        out.set("loss", td_term + self.weight * margin + self.l2 * l2)
        return out
