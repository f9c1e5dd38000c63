"""Greedy evaluation against the optimum: every learned plan is compared with CBS on its own instance."""

from __future__ import annotations

import math
import warnings

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import step_mdp

from .baselines import solve_optimal, solve_suboptimal, suboptimal_solvers
from .envs.dynamics import (configuration_key, framed_cells, framed_free_cells, joint_action_table, joint_outcomes,
                             joint_successors, solo_successors)
from .envs.mapf_env import MAPFEnv
from .metrics import episode_metrics


def greedy_rollout(
    policy, env: MAPFEnv, loop_break: bool = False, keep_steps: bool = True, loop_escape: str = "value"
) -> tuple[TensorDictBase, TensorDictBase]:
    """One episode per batch element with the deterministic policy.

    With ``loop_break``, a :class:`LoopBreaker` replaces any greedy joint action that would
    return to a configuration the episode has visited (by the rule ``loop_escape`` names).

    Returns:
        ``(rollout, final)``: the stacked steps ``(B, T)`` (no auto-reset; with ``keep_steps=False``
        only the first, ``(B, 1)``, which still holds each element's instance) and the
        ``("next", …)`` state on which each element's episode ended ``(B,)``.
    """
    steps = []
    breaker = LoopBreaker(env, loop_escape) if loop_break else None
    td = env.reset()
    final = None
    ended = torch.zeros(env.batch_size, dtype=torch.bool, device=env.device)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(env.max_steps):
            td = policy(td)
            td = env.step(td if breaker is None else breaker(td))
            if keep_steps or not steps:
                steps.append(td)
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


#: :class:`LoopBreaker` enumerates the 5ⁿ joint actions of every step; beyond this it is too large.
LOOP_BREAK_MAX_AGENTS = 5
#: How :class:`LoopBreaker` picks among the joint actions whose successor is new.
LOOP_ESCAPES = ("value", "distance", "handover")


def check_loop_escape(escape: str) -> None:
    """A ``ValueError`` unless ``escape`` is one of :data:`LOOP_ESCAPES`."""
    if escape not in LOOP_ESCAPES:
        raise ValueError(f"loop_escape={escape!r}: choose one of {list(LOOP_ESCAPES)}")


def check_loop_break(num_agents: int, escape: str = "value") -> None:
    """A ``ValueError`` where :class:`LoopBreaker` cannot serve ``num_agents`` agents or ``escape``."""
    check_loop_escape(escape)
    if num_agents > LOOP_BREAK_MAX_AGENTS:
        raise ValueError(f"loop_break enumerates the 5^n joint actions: at most {LOOP_BREAK_MAX_AGENTS} agents, "
                         f"got env.num_agents={num_agents}")


#: Where a policy that ranks joint actions on a factored env writes its ``(B, 5ⁿ)`` values.
JOINT_VALUE_KEY = "joint_action_value"


def joint_action_values(td: TensorDictBase, env: MAPFEnv, joint: torch.Tensor) -> torch.Tensor:
    """``(B, 5ⁿ)`` values of the joint actions of ``joint`` ``(5ⁿ, n)`` that the actor wrote into ``td``.

    The joint Q-values; on a factored env the sum of the agents' Q-values over each joint action,
    unless the policy ranked the joint actions itself (:data:`JOINT_VALUE_KEY`).
    """
    if JOINT_VALUE_KEY in td.keys():
        return td[JOINT_VALUE_KEY]
    if not env.factored:
        return td["action_value"]
    q = td["agents", "action_value"]
    return sum(q[:, i, joint[:, i]] for i in range(env.num_agents))


class LoopBreaker:
    """The greedy joint action, unless it returns to a joint configuration this episode has visited.

    A deterministic policy in a deterministic env that revisits a configuration loops until the
    step limit, and an optimal plan never revisits one (cutting the cycle out costs no agent
    anything). So where the greedy action's successor (by the env's own rules,
    :func:`~mapf_torchrl.envs.dynamics.joint_successors`) is visited, take the best-valued joint
    action whose successor is new; where every successor is visited, the greedy action.
    ``escape="value"`` takes the best-valued new successor; ``"distance"`` the one with the least
    sum of the agents' BFS distances to their goals, the value breaking ties; ``"handover"`` does
    what ``"distance"`` does at every step from an episode's first loop on (the policy has shown
    it cannot finish that one; the distance rule plays the rest). Per-agent Q-values rank joint
    actions by their sum (VDN's Q_tot; QMIX's monotonic mixer shares its arg-max, not its
    ranking). One instance per rollout: it keeps that rollout's configurations.
    """

    def __init__(self, env: MAPFEnv, escape: str = "value"):
        n = env.num_agents
        check_loop_break(n, escape)
        if len(env.batch_size) != 1:
            raise ValueError(f"loop_break needs a batched env with one batch dimension, got {tuple(env.batch_size)}")
        self.env, self.escape, self.num_cells = env, escape, (env.height + 2) * (env.width + 2)
        self.joint = joint_action_table(n, env.device)
        self.visited: list[torch.Tensor] = []
        self.handed_over = torch.zeros(env.batch_size, dtype=torch.bool, device=env.device)

    def joint_values(self, td: TensorDictBase) -> torch.Tensor:
        """``(B, 5ⁿ)``: see :func:`joint_action_values`."""
        return joint_action_values(td, self.env, self.joint)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        here = framed_cells(td["positions"], self.env.width)
        self.visited.append(configuration_key(here, self.num_cells))
        successors = joint_successors(here, framed_free_cells(td["grid"]), self.env.width, self.joint, self.env.collisions)
        keys = configuration_key(successors, self.num_cells)  # (B, 5ⁿ)
        seen = (keys.unsqueeze(-1) == torch.stack(self.visited, -1).unsqueeze(1)).any(-1)
        q = self.joint_values(td)
        allowed = ~seen
        if self.escape != "value":
            total = self.env.goal_distances(successors).sum(-1).masked_fill(seen, math.inf)
            allowed = allowed & (total == total.min(-1, keepdim=True).values)
        greedy = q.argmax(-1)
        stuck = seen.gather(1, greedy.unsqueeze(-1)).squeeze(-1)
        if self.escape == "handover":
            stuck = self.handed_over.logical_or_(stuck)
        stuck = stuck & ~seen.all(-1)
        joint = torch.where(stuck, q.masked_fill(~allowed, -math.inf).argmax(-1), greedy)
        if self.env.factored:
            td["agents", "action"] = self.joint[joint]
        else:
            td["action"] = joint
        return td


class ShortestPathPolicy(torch.nn.Module):
    """A baseline without learning: moves that bring the agents nearest their goals (BFS distances).

    Its action values are minus the agents' summed distances to their goals after the action,
    written where a Q-network's actor writes them, so it plays wherever a trained actor does
    (:func:`evaluate`, with or without ``loop_break``). ``joint=False`` (the default on a factored
    env): each agent takes its own action nearest its goal, the others ignored
    (:func:`~mapf_torchrl.envs.dynamics.solo_successors`), independent shortest paths.
    ``joint=True`` (the default on a joint env): the joint action is scored by the configuration it
    leads to under the env's conflict rules (:func:`~mapf_torchrl.envs.dynamics.joint_successors`),
    so moves the others cancel count as staying (and lose ties to the actions that arrive there
    without a cancelled move); at most 5 agents (5ⁿ successors). ``tie_break``, a trained actor
    for the same env, ranks the remaining ties by its values (implies ``joint``): how much the
    learnt values add to the rule.
    """

    def __init__(self, env: MAPFEnv, joint: bool | None = None, tie_break: torch.nn.Module | None = None):
        super().__init__()
        self.env, self.tie_break = env, tie_break
        self.joint = (not env.factored or tie_break is not None) if joint is None else joint
        if not self.joint and (tie_break is not None or not env.factored):
            raise ValueError("ShortestPathPolicy: a joint env and tie_break score joint actions (joint=True)")
        if self.joint:
            check_loop_break(env.num_agents)
            self.table = joint_action_table(env.num_agents, env.device)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        here, free = framed_cells(td["positions"], self.env.width), framed_free_cells(td["grid"])
        if not self.joint:
            cells = solo_successors(here, free, self.env.width)  # (B, n, 5)
            q = -self.env.goal_distances(cells.transpose(1, 2)).transpose(1, 2)
            td["agents", "action_value"], td["agents", "action"] = q, q.argmax(-1)
            return td
        cells, cancelled = joint_outcomes(here, free, self.env.width, self.table, self.env.collisions)
        # Distances differ by whole steps; within a tie, no cancelled move first (a bump into a block
        # or an agent lands where staying does, but counts as a collision), then the learnt values.
        q = -self.env.goal_distances(cells).sum(-1) - 0.5 * cancelled.any(-1)  # (B, 5ⁿ)
        if self.tie_break is not None:
            learnt = joint_action_values(self.tie_break(td.exclude(JOINT_VALUE_KEY)), self.env, self.table)
            q = q + 0.25 * learnt.argsort(-1).argsort(-1).to(q.dtype) / learnt.shape[-1]
        if self.env.factored:
            td[JOINT_VALUE_KEY], td["agents", "action"] = q, self.table[q.argmax(-1)]
        else:
            td["action_value"], td["action"] = q, q.argmax(-1)
        return td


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
    is the reference instead: its :attr:`~mapf_torchrl.baselines.Plan.algorithm` says which,
    and the metrics count both.
    """

    def __init__(self, time_limit: float = 10.0, fallback: str | None = None, fallback_time_limit: float = 10.0):
        if fallback is not None and fallback.lower() not in suboptimal_solvers():
            raise ValueError(f"reference_fallback={fallback!r}: choose a pymapf solver other than CBS, "
                             f"one of {suboptimal_solvers()}, or null")
        self.time_limit, self.fallback, self.fallback_time_limit = time_limit, fallback, fallback_time_limit
        self._cache = {}

    def __call__(self, grid, starts, goals):
        key = (grid.tobytes(), grid.shape, starts.tobytes(), goals.tobytes())
        if key not in self._cache:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                plan = solve_optimal(grid, starts, goals, time_limit=self.time_limit)
                if not plan.solved and self.fallback is not None:
                    plan = solve_suboptimal(grid, starts, goals, algorithm=self.fallback,
                                            time_limit=self.fallback_time_limit)
            self._cache[key] = plan
        return self._cache[key]


def evaluate(policy, env: MAPFEnv, episodes: int, optimum: OptimumCache | None = None, seed: int | None = None,
             loop_break: bool = False, keep_rollout: bool = True, loop_escape: str = "value"):
    """Greedy metrics over ``episodes`` episodes, each judged against its CBS optimum.

    ``seed`` reseeds ``env`` first, so that repeated calls see the same instances; ``loop_break``
    plays :class:`LoopBreaker`'s history-aware greedy policy (escaping by ``loop_escape``)
    instead of the plain greedy one.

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
                                       loop_escape=loop_escape)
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
                )
            )
    return summarize_rows(rows), first_rollout


def summarize_rows(rows: list[dict]) -> dict:
    """Aggregate per-episode rows (see :func:`evaluate`) into the reported metrics."""
    mean = lambda xs: float(np.mean(xs)) if len(xs) else math.nan  # noqa: E731
    solved = [r for r in rows if r["success"]]
    ref = [r for r in solved if r["opt_soc"]]
    return {
        "episodes": len(rows),
        "success_rate": mean([r["success"] for r in rows]),
        "csr": mean([r["success"] for r in rows]),
        "isr": mean([r["isr"] for r in rows]),
        "sum_of_costs": mean([r["soc"] for r in solved]),
        "makespan": mean([r["makespan"] for r in solved]),
        "optimal_sum_of_costs": mean([r["opt_soc"] for r in ref]) if ref else mean(
            [r["opt_soc"] for r in rows if r["opt_soc"]]
        ),
        "soc_ratio": mean([r["soc"] / r["opt_soc"] for r in ref]),
        "makespan_ratio": mean([r["makespan"] / r["opt_makespan"] for r in ref if r["opt_makespan"]]),
        "collisions_per_episode": mean([r["collisions"] for r in rows]),
        "optimal_solved": mean([r["reference"] == "cbs" for r in rows]),
        "reference_solved": mean([r["opt_soc"] is not None for r in rows]),
        "soc_ratios": [r["soc"] / r["opt_soc"] for r in ref],
        "rows": rows,
    }


def reference_note(metrics: dict) -> str:
    """``""`` when CBS gave every reference; else the share of the episodes each reference covers."""
    refs = [r["reference"] or "none" for r in metrics["rows"]]
    if all(ref == "cbs" for ref in refs):
        return ""
    shares = {ref: refs.count(ref) / len(refs) for ref in sorted(set(refs), key=lambda x: (x != "cbs", x))}
    return " | reference: " + ", ".join(f"{'CBS' if ref == 'cbs' else ref} {share:.0%}" for ref, share in shares.items())


#: Per-episode entries of the metrics dict; :func:`scalar_metrics` drops them.
PER_EPISODE = ("soc_ratios", "rows")


def scalar_metrics(metrics: dict) -> dict:
    """The aggregate numbers of :func:`evaluate`'s metrics, without the per-episode lists."""
    return {k: v for k, v in metrics.items() if k not in PER_EPISODE}


#: Bin edges of :func:`breakdown`: obstacle density and the optimal makespan (longest optimal path).
DENSITY_BINS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 1.0)
MAKESPAN_BINS = (1, 4, 7, 10, 13, 16, 20, 1_000_000)


def breakdown(rows: list[dict]) -> dict[str, list[dict]]:
    """Success and SOC/optimal per obstacle-density bin and per optimal-makespan bin (empty bins left out)."""

    def table(key, edges, fmt):
        out = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            part = [r for r in rows if r[key] is not None and lo <= r[key] < hi]
            if part:
                m = summarize_rows(part)
                out.append({"bin": fmt(lo, hi), "episodes": len(part), "success_rate": m["success_rate"],
                            "soc_ratio": m["soc_ratio"], "makespan_ratio": m["makespan_ratio"]})
        return out

    return {
        "by_density": table("density", DENSITY_BINS, lambda lo, hi: f"[{lo:.2f}, {hi:.2f})"),
        "by_optimal_makespan": table(
            "opt_makespan", MAKESPAN_BINS, lambda lo, hi: f"{lo}-{hi - 1}" if hi < 1_000_000 else f">={lo}"
        ),
    }
