"""Pretraining on planner demonstrations (the ``pretrain`` Hydra group: :data:`PRETRAINERS`).

``pretrain=bc``: behaviour cloning, the cross-entropy of the actor's Q-values, read as logits, against the
expert's actions (per agent in the factored layout, over the 5ⁿ joint actions for ``dqn``), for
``pretrain.steps`` Adam steps of the learner's own optimizer on the demonstrations of ``demos.path``
(:func:`mapf_torchrl.demos.load_demos`), at a learning rate set by ``pretrain.schedule``
(:data:`LR_SCHEDULES`). ``pretrain.time_limit_s`` stops it early, when that many seconds have passed; the
schedule then runs over whichever of the steps or the seconds runs out first, so a run on a budget still ends
at the schedule's low rate (and how many steps it takes depends on the machine). The target network is then
synced and the rate restored, so RL starts from the clone at ``lr``. ``pretrain.precision=bf16`` runs each step's
forward pass under ``torch.autocast`` in bfloat16 (:data:`PRECISIONS`; the weights, the optimizer and the loss stay
float32); on this project's CPU (AVX-512 BF16) a step is 1.3–1.7 times faster (``update_cost.py --precision bf16``).
"""

from __future__ import annotations

import math
import time

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase


def action_logits(actor, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """``(logits (M, A), expert actions (M,))`` of a batch of demonstrations: one row per agent or per joint action."""
    key = ("agents", "action") if ("agents", "action_value") in actor.out_keys else "action"
    expert = td.get(key)
    out = actor(td.clone(False))
    q = out.get(("agents", "action_value") if key != "action" else "action_value")
    if expert.shape == q.shape:  # one-hot actions
        expert = expert.long().argmax(-1)
    return q.reshape(-1, q.shape[-1]), expert.reshape(-1).long()


def bc_accuracy(actor, data: TensorDictBase | list[TensorDictBase], batch: int = 1024) -> float:
    """The fraction of expert actions (per agent, or joint) that are the actor's greedy ones.

    ``data``: demonstrations, or a list of them (one per agent count: :func:`~mapf_torchrl.demos.load_demos`).
    """
    hits, total = 0, 0
    with torch.no_grad():
        for part in data if isinstance(data, list) else [data]:
            for start in range(0, len(part), batch):
                logits, expert = action_logits(actor, part[start: start + batch])
                hits += int((logits.argmax(-1) == expert).sum())
                total += len(expert)
    return hits / max(total, 1)


#: ``pretrain.precision`` → the dtype the forward pass is autocast to (None: float32 throughout).
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}


def bc_step(learner, batch: TensorDictBase, precision: str = "fp32") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One Adam step of the learner's actor on the cross-entropy against ``batch``'s expert actions.

    ``precision``: a key of :data:`PRECISIONS`. Returns ``(loss, logits, expert)`` (:func:`action_logits`; the logits
    in float32), for the logs.
    """
    actor, optim = learner.actor, learner.optim
    dtype = PRECISIONS[precision]
    device = next(actor.parameters()).device.type
    with torch.autocast(device, dtype=dtype, enabled=dtype is not None):
        logits, expert = action_logits(actor, batch)
    logits = logits.float()
    loss = F.cross_entropy(logits, expert)
    optim.zero_grad()
    loss.backward()
    if learner.max_grad_norm is not None:
        torch.nn.utils.clip_grad_norm_(actor.parameters(), learner.max_grad_norm)
    optim.step()
    return loss, logits, expert


#: ``pretrain.schedule`` → the rate's factor (of ``lr``) at progress ``p`` ∈ [0, 1) through the cloning.
LR_SCHEDULES = {"constant": lambda p: 1.0, "cosine": lambda p: 0.5 * (1.0 + math.cos(math.pi * p))}

_clock = time.perf_counter  # a test's fake clock replaces it


def bc_pretrain(cfg, learner, demos, holdout, logger) -> dict:
    """Behaviour cloning of the learner's actor.

    Returns ``{"steps", "seconds", "loss", "accuracy", "holdout_accuracy"}``.

    ``steps`` is the number taken: ``pretrain.steps``, or fewer when ``pretrain.time_limit_s`` ran out first.
    """
    actor, optim, pre = learner.actor, learner.optim, cfg.pretrain
    start, step, stats = _clock(), 0, {}
    rates = [group["lr"] for group in optim.param_groups]
    factor = LR_SCHEDULES[pre.schedule]

    def log():
        nonlocal stats
        stats = {"loss": float(loss.detach()), "accuracy": float((logits.argmax(-1) == expert).float().mean()),
                 "lr": optim.param_groups[0]["lr"]}
        if holdout is not None:
            stats["holdout_accuracy"] = bc_accuracy(actor, holdout)
        for k, v in stats.items():
            logger.log_scalar(f"pretrain/{k}", v, step=step)

    while step < pre.steps:
        elapsed = _clock() - start
        if pre.time_limit_s is not None and elapsed >= pre.time_limit_s:
            break
        progress = max(step / pre.steps, 0.0 if pre.time_limit_s is None else elapsed / pre.time_limit_s)
        for group, rate in zip(optim.param_groups, rates):
            group["lr"] = rate * factor(progress)
        step += 1
        loss, logits, expert = bc_step(learner, demos.sample(pre.batch_size), pre.precision)
        if step % pre.log_interval == 0:
            log()
    if step % pre.log_interval:  # the last step, when it fell between two logs
        log()
    for group, rate in zip(optim.param_groups, rates):
        group["lr"] = rate  # RL goes on at the configured rate
    learner.sync_target()  # the target network starts as the clone
    return {"steps": step, "seconds": _clock() - start, **stats}


#: ``pretrain.name`` → ``(cfg, learner, demos buffer, held-out TensorDict | None, logger) -> stats`` (none: no-op).
PRETRAINERS = {"none": None, "bc": bc_pretrain}
