"""Greedy evaluation against the optimum: every learned plan is compared with CBS on its own instance.

This module owns playing the evaluation episodes (:func:`greedy_rollout`, :func:`evaluate`) and the
reference plan of each (:class:`OptimumCache`). The policies it plays besides a trained actor live in
:mod:`mapf_torchrl.policies`, what is reported of the episodes in :mod:`mapf_torchrl.reporting`.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import step_mdp

from .envs.grid import Instance
from .envs.mapf_env import MAPFEnv
from .metrics import episode_metrics
from .planners import Plan, cached_plan_path, chain_plans, plan_cache_key, solve, suboptimal_solvers
from .policies import LoopBreaker
from .reporting import summarize_rows
from .shield import make_shield
from .utils import write_text_atomic


def greedy_rollout(
    policy, env: MAPFEnv, loop_break: bool = False, keep_steps: bool = True, loop_escape: str = "value",
    shield: str | None = None, keys=None,
) -> tuple[TensorDictBase, TensorDictBase]:
    """One episode per batch element with the deterministic policy.

    With ``loop_break``, a :class:`LoopBreaker` replaces any greedy joint action that would
    return to a configuration the episode has visited (by the rule ``loop_escape`` names). With
    ``shield="pibt"``, :class:`~mapf_torchrl.shield.PIBTShield` executes the most preferred
    collision-free joint move by the policy's per-agent values (a hybrid, reported apart).

    Returns:
        ``(rollout, final)``: the stacked steps ``(B, T)`` (no auto-reset; with ``keep_steps=False``
        only the first, ``(B, 1)``, which still holds each element's instance; with ``keys``, only
        those keys of each step) and the ``("next", …)`` state on which each element's episode
        ended ``(B,)``.
    """
    if loop_break and shield is not None:
        raise ValueError(f"loop_break and shield={shield} both choose the executed action: pick one")
    steps = []
    breaker = LoopBreaker(env, loop_escape) if loop_break else None
    guard = make_shield(shield)
    td = env.reset()
    final = None
    ended = torch.zeros(env.batch_size, dtype=torch.bool, device=env.device)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(env.max_steps):
            td = policy(td)
            if guard is not None:
                td = guard(td)
            td = env.step(td if breaker is None else breaker(td))
            if keep_steps or not steps:
                steps.append(td if keys is None else td.select(*keys))
            nxt = td.get("next")
            done = nxt.get("done").squeeze(-1) & ~ended
            if final is None:
                final = nxt.clone()
            elif bool(done.any()):
                final = torch.where(done, nxt, final)
            ended |= done
            if bool(ended.all()):
                break
            td = step_mdp(td, reward_keys=env.reward_keys, done_keys=env.done_keys, action_keys=env.action_keys)
    return torch.stack(steps, dim=1), final


def _instance_of(first: TensorDictBase, b: int):
    grid = first["grid"][b].cpu().numpy().astype(np.int64)
    return grid, first["positions"][b].cpu().numpy(), first["goals"][b].cpu().numpy()


def obstacle_density(grid: np.ndarray) -> float:
    """Fraction of blocked cells, inside the outer ring when that ring is all blocks (the random maps)."""
    ring = np.concatenate([grid[0], grid[-1], grid[:, 0], grid[:, -1]])
    inner = grid[1:-1, 1:-1] if ring.all() and min(grid.shape) > 2 else grid
    return float(inner.mean())


class OptimumCache:
    """The reference plan of each instance, cached so that a fixed instance is solved once.

    The reference is the CBS optimum. Where CBS runs out of ``time_limit`` and ``fallback``
    names a pymapf solver (``"lacam"``), that solver's plan, found within ``fallback_time_limit``,
    is the reference instead: its :attr:`~mapf_torchrl.planners.Plan.algorithm` says which,
    and the metrics count both. The chain is :func:`~mapf_torchrl.planners.chain_plans`'s,
    which the benchmark's references share (no fallback where CBS proved there is no plan).
    With ``cache_dir`` the plans also persist on disk, in the benchmark's plan cache
    (:func:`~mapf_torchrl.planners.cached_plan_path`), so another evaluation of the same instances plans nothing.
    """

    def __init__(self, time_limit: float = 10.0, fallback: str | None = None, fallback_time_limit: float = 10.0,
                 cache_dir=None):
        if fallback is not None and fallback.lower() not in suboptimal_solvers():
            raise ValueError(f"reference_fallback={fallback!r}: choose a pymapf solver other than CBS, "
                             f"one of {suboptimal_solvers()}, or null")
        self.time_limit, self.fallback, self.fallback_time_limit = time_limit, fallback, fallback_time_limit
        self.cache_dir = cache_dir
        self._cache = {}

    def _solve(self, inst: Instance, algorithm: str, time_limit: float) -> Plan:
        if self.cache_dir is None:
            return solve(inst.grid, inst.starts, inst.goals, algorithm, time_limit)
        path = cached_plan_path(self.cache_dir, inst, algorithm, time_limit, max_steps=0)
        if path.is_file():
            return Plan(**json.loads(path.read_text()))
        plan = solve(inst.grid, inst.starts, inst.goals, algorithm, time_limit)
        write_text_atomic(path, json.dumps(dataclasses.asdict(plan)))
        return plan

    def __call__(self, grid, starts, goals):
        key = (grid.tobytes(), grid.shape, starts.tobytes(), goals.tobytes())
        if key not in self._cache:
            inst = Instance(grid, starts, goals)
            chain = ("cbs",) if self.fallback is None else ("cbs", self.fallback)
            limits = (self.time_limit, self.fallback_time_limit)
            self._cache[key] = chain_plans([chain], lambda items, algorithm, step: [
                self._solve(inst, algorithm, limits[step])])[0]
        return self._cache[key]


def evaluate(policy, env: MAPFEnv, episodes: int, optimum: OptimumCache | None = None, seed: int | None = None,
             loop_break: bool = False, keep_rollout: bool = True, loop_escape: str = "value",
             shield: str | None = None):
    """Greedy metrics over ``episodes`` episodes, each judged against its CBS optimum.

    ``seed`` reseeds ``env`` first, so that repeated calls see the same instances; ``loop_break``
    plays :class:`LoopBreaker`'s history-aware greedy policy (escaping by ``loop_escape``)
    instead of the plain greedy one; ``shield`` executes it through a collision shield (see
    :func:`greedy_rollout`).

    Returns:
        ``(metrics, rollout)``: a dict of floats (``success_rate``, ``sum_of_costs`` and
        ``makespan`` over solved episodes, ``optimal_sum_of_costs`` on the same episodes
        (on all episodes when none is solved, so the optimum is still shown),
        ``soc_ratio`` / ``makespan_ratio`` as means of per-episode ratios, ``csr``,
        ``isr``, ``collisions_per_episode``, ``optimal_solved`` (the fraction of episodes CBS solved),
        ``reference_solved`` (CBS or ``optimum``'s fallback solved)) and the first batch's rollout
        (only its first step without ``keep_rollout``, which saves stacking the steps). The
        "optimal" entries and ratios are against the reference plan: CBS's, else the fallback's.
    """
    optimum = optimum or OptimumCache()
    if seed is not None:
        env.set_seed(seed)
    rows, first_rollout = [], None
    while len(rows) < episodes:
        rollout, final = greedy_rollout(policy, env, loop_break, keep_steps=keep_rollout and first_rollout is None,
                                       loop_escape=loop_escape, shield=shield)
        first_rollout = rollout if first_rollout is None else first_rollout
        m = {k: v.cpu() for k, v in episode_metrics(final).items()}
        for b in range(min(env.batch_size[0], episodes - len(rows))):
            grid, starts, goals = _instance_of(rollout[:, 0], b)
            plan = optimum(grid, starts, goals)
            rows.append(
                dict(
                    success=bool(m["success"][b]),
                    isr=float(m["isr"][b]),
                    soc=int(m["sum_of_costs"][b]),
                    makespan=int(m["makespan"][b]),
                    collisions=int(m["collisions"][b]),
                    opt_soc=plan.sum_of_costs if plan.solved else None,
                    opt_makespan=plan.makespan if plan.solved else None,
                    reference=plan.algorithm if plan.solved else None,
                    density=obstacle_density(grid),
                    instance=plan_cache_key(Instance(grid, starts, goals)),
                )
            )
    return summarize_rows(rows), first_rollout
