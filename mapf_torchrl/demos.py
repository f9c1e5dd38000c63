"""Planner demonstrations: CBS / LaCAM plans replayed through MAPFEnv into transitions on disk.

``python -m mapf_torchrl.demos env=<option> planner=cbs|lacam|lacam_restarts|lacam_star|auto|prioritized|
prioritized_farthest|shielded instances=N out=<dir> [workers=K] [seed=S] [fallback=<planner>] [teacher=<run dir>]``
(any training override too: ``experiment=random_mixed``, ``observation=``, ``heuristic=``, ``algo=``).

Instances are drawn from the ``train`` part of the env option's stream (never the held-out part, never the POGEMA
evaluation sets), ``seed`` fixing which. Each is planned (``auto``: CBS up to ``cbs_max_agents`` agents, LaCAM above
and where CBS runs out of ``planner_time_limit``; ``lacam_restarts``: the cheapest of 16 seeded LaCAM plans, far
shorter than LaCAM's first one in crowds; ``lacam_star``: the project's port of LaCAM3's search, PIBT with swap and
LaCAM*'s refinement, which plans the crowded mazes pymapf's LaCAM leaves unsolved; ``prioritized``: prioritized
planning in index order, a teacher whose every yield goes the same way, the higher index giving way;
``prioritized_farthest``: the same with the agent furthest from its goal first, an order the ``fov`` windows show;
``shielded``: no planner but a policy, ``teacher=<run dir>``'s greedy moves executed by the PIBT shield, which keeps
them where they collide with nothing (expert iteration, :func:`shielded_plans`); ``fallback=<planner>`` plans the
instances ``planner`` leaves unsolved; an instance without a plan within the limit is skipped and counted), and the
plan is replayed through :class:`~mapf_torchrl.envs.MAPFEnv` with the config's observation, reward and action layout:
every step becomes a transition in the env's own keys, those the algorithm's loss reads (``Algorithm.replay_keys``). A
replay must end with every agent on its goal at the plan's sum of costs; anything else is an error, not a skipped
instance.

On disk, ``out/``:

* ``shard-00000/`` …: one tensordict memmap per ``chunk`` instances, the observations in the replay's exact
  codec (``uint8`` planes, ``int8`` / ``int16`` for ``fov``), read back by :func:`load_demos` into a TorchRL
  ``TensorStorage`` (``demos.storage=memmap``: read in place by a :class:`ShardStorage`);
* ``manifest.json``: the config the transitions depend on, per shard its instance hashes and counts, the
  planner seconds. Written atomically after each shard, so a run stopped at any point resumes where it
  stopped (a shard without its manifest entry is made again) and never leaves a half-listed shard.

DAgger (Ross et al., 2011), as MAPF-GPT-DDG fine-tunes on its own failures: with ``dagger.policy=<run dir> |
pretrained`` each drawn instance is first played by that policy (greedy), and the planner plans from one
configuration it reached (after ``t`` moves, ``t`` uniform over its episode's steps before the last) to the same
goals. The replay plays the policy's ``t`` moves, then the plan, and keeps the plan's steps only: they are
observed as the policy saw them, history included (an instance whose ``t`` plus the plan's makespan exceeds
``env.max_steps`` is skipped and counted; with ``dagger.overrun=true`` only one whose plan alone exceeds it, and
the replay runs past ``env.max_steps``). ``dagger.states=delta`` picks the configuration as MAPF-GPT-DDG's
delta data generation does: ``dagger.candidates`` configurations of the episode are planned, each gives the SOC
were the planner to take over there, and the one before the largest rise is kept; an episode where it never
rises gives nothing (counted as ``undegraded``). With
``dagger.base=<demonstrations dir>`` the round aggregates: ``demos.path=<out>`` loads its transitions and those of
the base (and of the base's base), so ``D <- D + D_i`` is one directory per round::

    python -m mapf_torchrl.demos experiment=random_mixed instances=2000 seed=1 dagger.policy=pretrained \
        dagger.base=demos/mixed out=demos/mixed-dagger1
    python -m mapf_torchrl.train experiment=random_mixed pretrain=bc demos.path=demos/mixed-dagger1 ...

Planning runs in ``workers`` joblib processes through :func:`mapf_torchrl.benchmark.plans` (a disk cache by
instance hash). On a Ray cluster the same worker function, :func:`plan_chunk`, runs as
``ray.get([ray.remote(plan_chunk).remote(instances, ...) for instances in chunks])``.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Optional

import hydra
import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torchrl.data import RandomSampler, ReplayBufferEnsemble, TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs import Compose, RewardScaling

from . import builders as B
from .algorithms import get_algo
from .algorithms.common import compact_observations
from .cli import CONFIG_DIR, clean_errors, hydra_main_with_clean_errors
from .config import COUNT, TrainConfig, at_least, demo_paths, greater_than, one_of, optional, ranged, validate
from .config import CROSS_CHECKS, cross_check
from .envs.grid import Instance
from .envs.instances import instance_hash
from .utils import write_json_atomic

MANIFEST = "manifest.json"
FORMAT = 1
PLANNERS = ("auto", "cbs", "lacam", "lacam_restarts", "lacam_star", "prioritized", "prioritized_farthest")
#: teachers made of a policy: ``shielded``, its greedy moves executed by the PIBT shield (``shield=pibt``)
TEACHERS = ("shielded",)
DAGGER_STATES = ("uniform", "delta")


@dataclasses.dataclass
class DaggerConfig:
    """DAgger: plan from the states a policy reaches (null ``policy``: from the drawn instances themselves)."""

    policy: Optional[str] = None  #: a run dir, or pretrained (the shipped model), playing the config's observation
    base: Optional[str] = None  #: the demonstrations this round aggregates (loaded with it); null: none
    #: uniform: after a uniform number of the policy's moves; delta: before its worst step (MAPF-GPT-DDG)
    states: str = ranged("uniform", one_of(*DAGGER_STATES))
    candidates: int = ranged(8, at_least(2))  #: delta: configurations per episode planned to find that step
    #: keep a plan that fits in env.max_steps on its own, though the policy's moves before it take the episode past
    #: it (the replay runs on; no observation reads the step count). false: the plan must end by env.max_steps
    overrun: bool = False


@dataclasses.dataclass
class DemosBuildConfig(TrainConfig):
    """What ``demos`` reads: the training config (env, observation, reward, algo) and the keys below."""

    out: str = MISSING  #: the demonstrations directory (made, or resumed where it stopped)
    #: auto: CBS up to cbs_max_agents, LaCAM above and after CBS; lacam_restarts: the cheapest of 16 seeded LaCAM
    #: plans, each search within planner_time_limit; lacam_star: LaCAM3's search (PIBT with swap), refined for a
    #: fixed number of iterations; prioritized: in index order (lower first);
    #: prioritized_farthest: the furthest from its goal first, ties by index; shielded: ``teacher`` through PIBT
    planner: str = ranged("auto", one_of(*PLANNERS, *TEACHERS))
    #: planner=shielded: the run dir (or pretrained) whose greedy moves the PIBT shield executes; null: dagger.policy
    teacher: Optional[str] = None
    #: the planner (chain) for the instances ``planner`` leaves unsolved, e.g. planner=prioritized fallback=auto
    fallback: Optional[str] = ranged(None, optional(one_of(*PLANNERS), "to skip them"))
    instances: int = ranged(1000, COUNT)  #: training instances to plan
    workers: int = ranged(1, COUNT)  #: planner processes (joblib)
    planner_time_limit: float = ranged(10.0, greater_than(0))  #: seconds per instance for each planner
    cbs_max_agents: int = ranged(8, at_least(0))
    chunk: int = ranged(256, COUNT)  #: instances per shard (and per replay batch)
    cache_dir: Optional[str] = None  #: plan cache; null: $XDG_CACHE_HOME/mapf_torchrl/plans
    progress: bool = True  #: a tqdm bar on stderr
    dagger: DaggerConfig = dataclasses.field(default_factory=DaggerConfig)


ConfigStore.instance().store(name="demos_schema", node=DemosBuildConfig)


@cross_check(DemosBuildConfig)
def _as_training(cfg) -> None:
    for check in CROSS_CHECKS[TrainConfig]:  # the env, observation and algo must fit as they would to train
        check(cfg)


@cross_check(DemosBuildConfig)
def _dagger_base(cfg) -> None:
    base = cfg.dagger.base
    if base is not None and cfg.dagger.policy is None:
        raise ValueError(f"dagger.base={base} aggregates a DAgger round: give dagger.policy=<run dir> too")
    if cfg.dagger.states != "uniform" and cfg.dagger.policy is None:
        raise ValueError(f"dagger.states={cfg.dagger.states} picks states a policy reaches: "
                         "give dagger.policy=<run dir> too")
    if cfg.dagger.overrun and cfg.dagger.policy is None:
        raise ValueError("dagger.overrun=true keeps plans from states a policy reaches: "
                         "give dagger.policy=<run dir> too")
    if base is not None:
        read_manifest(Path(base), "dagger.base")


@cross_check(DemosBuildConfig)
def _teacher(cfg) -> None:
    if cfg.teacher is not None and cfg.planner != "shielded":
        raise ValueError(f"teacher={cfg.teacher} is the policy of planner=shielded: give planner=shielded, "
                         "or no teacher")
    if cfg.planner != "shielded":
        return
    if cfg.teacher is None and cfg.dagger.policy is None:
        raise ValueError("planner=shielded plays a policy through the PIBT shield: give teacher=<run dir> "
                         "(or dagger.policy=<run dir>, which then teaches itself)")
    if get_algo(cfg).action_mode != "factored":
        raise ValueError(f"planner=shielded ranks each agent's moves by its own Q-values: algo={cfg.algo.name} "
                         "chooses joint actions; use a factored algo (iql, vdn, qmix)")


def read_manifest(path: Path, key: str) -> dict:
    """The manifest of the demonstrations in ``path``; a ``ValueError`` naming option ``key`` where there is none."""
    if not (path / MANIFEST).is_file():
        raise ValueError(f"{key}={path}: no {MANIFEST} there (make one with python -m mapf_torchrl.demos)")
    return json.loads((path / MANIFEST).read_text())


def demo_config(cfg) -> dict:
    """What the transitions depend on: a run that reads them must agree (:func:`load_demos` checks)."""
    return {"observation": cfg.observation.name, "fov_radius": cfg.env.fov_radius,
            "action_mode": get_algo(cfg).action_mode, "heuristic": cfg.heuristic.name,
            "heuristic_weight": cfg.heuristic.weight, "gamma": cfg.gamma, "collisions": cfg.env.collisions}


def planner_chain(cfg, n: int) -> tuple[str, ...]:
    """The planners that plan an instance of ``n`` agents, each where those before it found no plan (with
    ``planner=shielded``, where the teacher found none: the fallback's only)."""
    names = [name for name in (cfg.planner, cfg.fallback) if name in PLANNERS]
    auto = ("cbs", "lacam") if n <= cfg.cbs_max_agents else ("lacam",)
    return tuple(dict.fromkeys(a for name in names for a in (auto if name == "auto" else (name,))))


def plan_chunk(instances: list[Instance], cfg) -> list:
    """Each instance's plan by its planner chain (the worker function; parallel and cached inside)."""
    from types import SimpleNamespace

    from .benchmark import plans
    from .planners import chain_plans

    chain = planner_chain(cfg, instances[0].num_agents)
    settings = SimpleNamespace(cache_dir=cfg.cache_dir, planner_time_limit=cfg.planner_time_limit,
                               workers=cfg.workers, exhaustive_max_configurations=0, progress=False)
    return chain_plans([chain] * len(instances),
                       lambda ks, algorithm, step: plans([instances[k] for k in ks], algorithm, settings,
                                                         cfg.env.max_steps))


def draw_instances(source, count: int, generator) -> list[Instance]:
    blocked, starts, goals = source.sample(count, generator, torch.device("cpu"))[:3]
    return [Instance(b.numpy(), s.numpy(), g.numpy()) for b, s, g in zip(blocked, starts, goals)]


def policy_of(cfg, env, key: str = "dagger.policy"):
    """The actor of the run option ``key`` names (``dagger.policy``, ``teacher``) for ``env``; a ``ValueError``
    where that run reads another observation."""
    from .runs import load_run, policy_dir

    where = OmegaConf.select(cfg, key)
    run = load_run(policy_dir(where), key=key)
    theirs, ours = demo_config(run.cfg), demo_config(cfg)
    wrong = [f"{k}={theirs[k]} (these demonstrations: {ours[k]})" for k in ("observation", "fov_radius", "action_mode")
             if theirs[k] != ours[k]]
    if wrong:
        raise ValueError(f"{key}={where} plays " + ", ".join(wrong))
    return run.make_actor(env)


def policy_episodes(cfg, instances: list[Instance], actor,
                    shield: str | None = None) -> tuple[TensorDict, torch.Tensor, torch.Tensor]:
    """``actor``'s greedy episode on each instance (through ``shield``, e.g. ``"pibt"``), played to its end.

    Returns:
        ``(rollout, actions, length)``: the ``(B, T)`` rollout (positions, arrival steps, and the next step's
        positions, arrival steps and ``terminated``), its moves as ``(B, T, n)`` per-agent actions, and each
        episode's length (its steps up to and including the first done one).
    """
    from .envs.dynamics import decode_joint_action
    from .envs.instances import InstancePool
    from .evaluation import greedy_rollout

    env = B.make_env(cfg, num_envs=len(instances), seed=0, source=InstancePool(instances, sequential=True, pad=True))
    keys = ["positions", "arrival_step", env.action_key, ("next", "done"), ("next", "terminated"),
            ("next", "positions"), ("next", "arrival_step")]
    rollout, _ = greedy_rollout(actor, env, shield=shield, keys=keys)
    actions = rollout[env.action_key] if env.factored else decode_joint_action(rollout[env.action_key], env.num_agents)
    done = rollout["next", "done"].squeeze(-1)
    return rollout, actions, torch.where(done.any(1), done.long().argmax(1) + 1, done.shape[1])


def shielded_plans(cfg, instances: list[Instance], actor) -> list:
    """``actor``'s greedy episodes through the PIBT shield, as the plans of ``planner=shielded``.

    Expert iteration (Anthony et al., 2017) with PIBT as the search: where the policy's own first choices conflict
    with nothing, the shield keeps them, so the plans differ from the policy only where its agents would collide,
    and there PIBT's priorities decide (:mod:`~mapf_torchrl.shield`). Each episode starts from its instance afresh
    (no history). An episode that leaves an agent off its goal after ``env.max_steps`` gives a ``failed`` plan.
    """
    from .planners import Plan, path_costs, trim_path

    start = time.perf_counter()
    rollout, _, length = policy_episodes(cfg, instances, actor, shield="pibt")
    seconds = (time.perf_counter() - start) / len(instances)
    home = rollout["next", "terminated"].squeeze(-1).gather(1, (length - 1).unsqueeze(1)).squeeze(1).tolist()
    plans = []
    for b, steps in enumerate(length.tolist()):
        if not home[b]:
            plans.append(Plan("failed", "shielded", f"agents off their goals after {steps} shielded steps", seconds))
            continue
        cells = torch.cat([rollout["positions"][b, :1], rollout["next", "positions"][b, :steps]]).transpose(0, 1)
        paths = [trim_path([tuple(c) for c in path]) for path in cells.tolist()]
        costs = path_costs(paths)
        plans.append(Plan("feasible", "shielded", "the policy's moves through the PIBT shield", seconds,
                          sum(costs), max(costs), paths))
    return plans


def teach(cfg, instances: list[Instance], teacher=None) -> list:
    """Each instance's plan: by the planner chain (:func:`plan_chunk`), or with ``planner=shielded`` by ``teacher``'s
    :func:`shielded_plans`, the ``fallback`` chain planning those it leaves unsolved."""
    if teacher is None:
        return plan_chunk(instances, cfg)
    plans = shielded_plans(cfg, instances, teacher)
    left = [k for k, plan in enumerate(plans) if not plan.solved]
    if cfg.fallback is not None and left:
        for k, plan in zip(left, plan_chunk([instances[k] for k in left], cfg)):
            plans[k] = plan
    return plans


def dagger_instances(cfg, instances: list[Instance], episodes, generator,
                     teacher=None) -> tuple[list[Instance], list, list | None]:
    """Each instance from a configuration its policy's episode (:func:`policy_episodes`) reached on it.

    With ``dagger.states=uniform`` the configuration after ``t`` of its moves, ``t`` uniform in ``[1, L - 1]``
    (``0`` where the episode's length ``L = 1``), becomes the start of a new instance to the same goals; with
    ``delta`` the one :func:`delta_steps` picks, whose plan it has already made.

    Returns:
        ``(reached, prefixes, plans)``: the new instances; per instance the ``(t, n)`` per-agent actions that
        reached it (``None`` where ``delta`` found no step that cost anything: that instance is skipped); and
        ``delta``'s plans of them (``None`` for a skipped one), or ``None`` where they are still to be made.
    """
    rollout, actions, length = episodes
    plans = None
    if cfg.dagger.states == "delta":
        t, plans = delta_steps(cfg, instances, rollout, length, teacher)
    else:
        u = torch.rand(len(instances), generator=generator)
        t = torch.where(length > 1, 1 + (u * (length - 1)).long(), 0).tolist()
    reached = [Instance(inst.grid, rollout["positions"][b, t[b] or 0].numpy(), inst.goals)
               for b, inst in enumerate(instances)]
    return reached, [None if t[b] is None else actions[b, : t[b]] for b in range(len(instances))], plans


def delta_steps(cfg, instances: list[Instance], rollout, length: torch.Tensor,
                teacher=None) -> tuple[list[int | None], list]:
    """Per episode, the step before its worst one, as MAPF-GPT-DDG's delta data generation picks it.

    ``dagger.candidates`` configurations of each episode, evenly spaced from its start to its last step, or to
    the step before the first that repeats an earlier configuration with the same previous one (a loop: the
    greedy policy sees nothing new after it), are planned. Each gives the SOC of the episode were the planner
    to take over there (:func:`takeover_soc`), and the episode's own SOC follows where it succeeded; the
    candidate before the largest rise to the next is kept. An episode that fails with no rise before it keeps
    its last candidate: it lost what it lost in the loop, or after it.

    Returns:
        ``(steps, plans)``: per episode that step and the plan from its configuration, or ``None`` and ``None``
        where it succeeded and the SOC never rises (the policy lost nothing the planner sees).
    """
    positions, arrival = rollout["positions"], rollout["arrival_step"]
    span = torch.minimum(length, first_loop(positions)).tolist()
    steps = [sorted(set(torch.linspace(0, s - 1, cfg.dagger.candidates).round().long().tolist())) for s in span]
    plans = iter(teach(cfg, [Instance(inst.grid, positions[b, t].numpy(), inst.goals)
                             for b, inst in enumerate(instances) for t in steps[b]], teacher))
    last = (length - 1).unsqueeze(1)
    solved = rollout["next", "terminated"].squeeze(-1).gather(1, last).squeeze(1).tolist()  # all agents home
    chosen, kept = [], []
    for b, ts in enumerate(steps):
        candidates = [next(plans) for _ in ts]
        totals = [takeover_soc(plan, t, arrival[b, t].tolist()) for plan, t in zip(candidates, ts)]
        end = int(rollout["next", "arrival_step"][b, length[b] - 1].sum()) if solved[b] else None
        t = worst_step([*ts, None], [*totals, end])
        chosen.append(ts[-1] if t is None and not solved[b] else t)
        kept.append(None if chosen[-1] is None else candidates[ts.index(chosen[-1])])
    return chosen, kept


def first_loop(positions: torch.Tensor) -> torch.Tensor:
    """Per episode ``(B, T, n, 2)``, the first step whose configuration and previous one repeat earlier steps'
    (else T)."""
    T = positions.shape[1]
    previous = torch.cat([positions[:, :1], positions[:, :-1]], 1)
    key = torch.cat([positions, previous], -1).flatten(2)
    again = ((key[:, :, None] == key[:, None, :]).all(-1) & torch.ones(T, T, dtype=torch.bool).tril(-1)).any(-1)
    return torch.where(again.any(1), again.long().argmax(1), T)


def takeover_soc(plan, t: int, arrival: list[int]) -> int | None:
    """The SOC of an episode whose moves after step ``t`` are ``plan``'s: an agent the plan leaves on its goal keeps
    its ``arrival`` step, every other one arrives ``t`` plus its plan's cost; ``None`` without a plan."""
    if not plan.solved:
        return None
    return sum(t + len(path) - 1 if len(path) > 1 else arrival[i] for i, path in enumerate(plan.paths))


def worst_step(steps: list, totals: list[int | None]) -> int | None:
    """The step of ``steps`` before the largest rise of ``totals`` (the first on ties); ``None`` if none rises."""
    rises = [(after - before, t) for t, before, after in zip(steps, totals, totals[1:])
             if before is not None and after is not None]
    rise, t = max(rises, key=lambda r: r[0], default=(0, None))
    return t if rise > 0 else None


def replay_plans(cfg, instances: list[Instance], chunk_plans: list, keys, prefixes=None) -> TensorDict:
    """The transitions of solved plans, replayed through the config's env; checks each reaches its plan's SOC.

    With ``prefixes`` (per instance ``(t, n)`` per-agent actions, :func:`dagger_instances`) each replay first
    plays its prefix from the instance's start, then the plan from where the prefix ends; only the plan's
    steps are kept, observed with the history the prefix left (the previous-cells plane).
    """
    from .benchmark import PlanPolicy, plan_actions
    from .envs.instances import InstancePool
    from .evaluation import greedy_rollout

    env = B.make_env(cfg, num_envs=len(instances), seed=0, source=InstancePool(instances, sequential=True, pad=True))
    actions = plan_actions(chunk_plans, env.num_agents)
    skip = torch.zeros(len(instances), dtype=torch.long)
    if prefixes is not None:
        skip = torch.tensor([len(p) for p in prefixes], dtype=torch.long)
        # dagger.overrun: a prefix and its plan may outlast the episode; the replay runs on to the plan's end
        env.max_steps = max(env.max_steps, max(len(p) + plan.makespan for p, plan in zip(prefixes, chunk_plans)))
        joined = torch.full((len(instances), int(skip.max()) + actions.shape[1], env.num_agents), 4, dtype=torch.long)
        for b, prefix in enumerate(prefixes):
            joined[b, : len(prefix)] = prefix
            joined[b, len(prefix): len(prefix) + actions.shape[1]] = actions[b]
        actions = joined
    rollout, final = greedy_rollout(PlanPolicy(actions, env.factored), env)
    for b, plan in enumerate(chunk_plans):  # the plan's cost: each agent's last arrival after the prefix
        soc = int((final["arrival_step"][b] - skip[b]).clamp_min(0).sum())
        if not bool(final["at_goal"][b].all()) or soc != plan.sum_of_costs:
            raise RuntimeError(f"the {plan.algorithm} plan of instance {b} replays to SOC {soc} with every agent "
                               f"on its goal: {bool(final['at_goal'][b].all())}, not to its {plan.sum_of_costs}")
    done = rollout["next", "done"].squeeze(-1)
    steps = torch.arange(done.shape[1]).expand_as(done)
    valid = ((done.cumsum(1) - done.long()) == 0) & (steps >= skip.unsqueeze(1))  # the plan's steps, to the last
    return rollout[valid].select(*keys)


def build(cfg, out: Path) -> dict:
    """Plan, replay and store ``cfg.instances`` demonstrations into ``out`` (resuming); returns the manifest."""
    validate(cfg, DemosBuildConfig)
    torch.set_num_threads(cfg.threads)  # the replays and a DAgger policy's rollouts, as training's
    if cfg.env.kind == "pogema":
        raise ValueError("env.kind=pogema is the POGEMA evaluation set: demonstrations come from training "
                         "instances (random, movingai, instances files), never from the benchmark's")
    env = B.make_env(cfg, num_envs=1)
    actor = policy_of(cfg, env) if cfg.dagger.policy is not None else None
    key = teacher_key(cfg)
    teacher = None if key is None else actor if key == "dagger.policy" else policy_of(cfg, env, key)
    learner = get_algo(cfg).build(env)
    keys = list(learner.replay_keys)
    codec = compact_observations(env, keys)
    manifest = {"format": FORMAT, "planner": cfg.planner, "fallback": cfg.fallback, "teacher": _teacher_entry(cfg),
                "seed": cfg.seed,
                "instances": cfg.instances, "env": OmegaConf.to_container(cfg.env), "config": demo_config(cfg),
                "keys": [list(k) if isinstance(k, tuple) else k for k in keys], "chunk": cfg.chunk,
                "dagger": _dagger_entry(cfg), "shards": [], "transitions": 0, "solved": 0, "skipped": 0,
                "planner_seconds": 0.0}
    path = out / MANIFEST
    if path.is_file():
        done = json.loads(path.read_text())
        if sorted(map(str, done.get("keys") or [])) == sorted(map(str, manifest["keys"])):
            done["keys"] = manifest["keys"]  # in another order: manifests before replay_keys was sorted
        mismatch = [k for k in ("format", "planner", "fallback", "teacher", "seed", "env", "config", "keys", "chunk",
                                "dagger") if done.get(k) != manifest[k]]
        if mismatch:
            raise ValueError(f"out={out} holds demonstrations of another {', '.join(mismatch)}: "
                             "resume with the same settings, or choose another out=")
        manifest = {**done, "instances": cfg.instances}
    if cfg.dagger.base is not None:
        base = read_manifest(Path(cfg.dagger.base), "dagger.base")
        mismatch = [k for k in ("config", "keys") if base.get(k) != manifest[k]]
        if mismatch:
            raise ValueError(f"dagger.base={cfg.dagger.base} holds demonstrations of another "
                             f"{', '.join(mismatch)}: aggregate rounds made with the same settings")
    out.mkdir(parents=True, exist_ok=True)
    source = B.make_source(cfg.env, "train")
    generator = torch.Generator().manual_seed(cfg.seed)
    shards = -(-cfg.instances // cfg.chunk)
    bar = _bar(cfg, shards * cfg.chunk, initial=len(manifest["shards"]) * cfg.chunk)
    for k in range(shards):
        count = min(cfg.chunk, cfg.instances - k * cfg.chunk)
        instances = draw_instances(source, count, generator)  # every shard is drawn, so a resume draws the same
        if k < len(manifest["shards"]):
            continue
        start, starts, prefixes, chunk_plans = time.perf_counter(), instances, None, None
        if actor is not None:
            episodes = policy_episodes(cfg, starts, actor)
            rollout_seconds, start = time.perf_counter() - start, time.perf_counter()
            # its own generator per shard, so a resume draws the same states
            instances, prefixes, chunk_plans = dagger_instances(
                cfg, starts, episodes, torch.Generator().manual_seed(cfg.seed * 100003 + k), teacher)
        if chunk_plans is None:
            chunk_plans = teach(cfg, instances, teacher)
        seconds = time.perf_counter() - start  # with delta, every candidate's plan
        undegraded = [] if prefixes is None else [b for b in range(count) if prefixes[b] is None]
        # the policy's moves before each plan, that it must fit in env.max_steps with (none: dagger.overrun)
        offset = [0 if prefixes is None or prefixes[b] is None or cfg.dagger.overrun else len(prefixes[b])
                  for b in range(count)]
        planned = [b for b, p in enumerate(chunk_plans) if b not in undegraded and p.solved]
        solved = [b for b in planned if offset[b] + chunk_plans[b].makespan <= cfg.env.max_steps]
        data = replay_plans(cfg, [starts[b] for b in solved], [chunk_plans[b] for b in solved], keys,
                            None if prefixes is None else [prefixes[b] for b in solved]) if solved else None
        name = f"shard-{k:05d}"
        shutil.rmtree(out / name, ignore_errors=True)  # a shard a stopped run left without its manifest entry
        if data is not None:
            (codec.inv(data) if codec is not None else data).memmap_(out / name)
        hashes = instance_hash(*(torch.as_tensor(np.stack(x)) for x in zip(
            *[(i.grid, i.starts, i.goals) for i in instances]))).tolist()
        manifest["shards"].append({"name": name, "instances": count, "solved": len(solved),
                                   "transitions": 0 if data is None else len(data), "hashes": hashes,
                                   "too_long": len(planned) - len(solved),
                                   "planner_seconds": seconds,
                                   "algorithms": sorted({chunk_plans[b].algorithm for b in solved})})
        if actor is not None:  # the policy's rollouts, apart from the planner's time
            manifest["shards"][-1]["policy_seconds"] = rollout_seconds
            manifest["policy_seconds"] = manifest.get("policy_seconds", 0.0) + rollout_seconds
        if cfg.dagger.states == "delta":  # skipped as the policy lost nothing there
            manifest["shards"][-1]["undegraded"] = len(undegraded)
            manifest["undegraded"] = manifest.get("undegraded", 0) + len(undegraded)
        for key in ("transitions", "solved"):
            manifest[key] += manifest["shards"][-1][key]
        manifest["skipped"] += count - len(solved)
        # planned, but longer than env.max_steps allows (after the policy's moves unless dagger.overrun)
        manifest["too_long"] = sum(shard.get("too_long", 0) for shard in manifest["shards"])
        manifest["planner_seconds"] += seconds
        write_json_atomic(path, manifest)
        if bar is not None:
            bar.update(count)
    if bar is not None:
        bar.close()
    return manifest


def teacher_key(cfg) -> str | None:
    """The option naming the run that teaches (``teacher``, else ``dagger.policy``); ``None`` for a planner."""
    if cfg.planner not in TEACHERS:
        return None
    return "teacher" if cfg.teacher is not None else "dagger.policy"


def _teacher_entry(cfg) -> str | None:
    key = teacher_key(cfg)
    return None if key is None else str(OmegaConf.select(cfg, key))


def _dagger_entry(cfg) -> dict | None:
    if cfg.dagger.policy is None:
        return None
    base = cfg.dagger.base
    entry = {"policy": str(cfg.dagger.policy), "base": None if base is None else str(Path(base).resolve())}
    if cfg.dagger.states != "uniform":  # so that a uniform round's manifest reads as before
        entry.update(states=cfg.dagger.states, candidates=cfg.dagger.candidates)
    if cfg.dagger.overrun:
        entry["overrun"] = True
    return entry


def _rounds(path: Path) -> list[tuple[Path, dict]]:
    """``path``'s manifest, then those of the DAgger bases it aggregates, each once."""
    chain = []
    while path is not None:
        if any(path.resolve() == p.resolve() for p, _ in chain):
            break
        manifest = read_manifest(path, "demos.path")
        chain.append((path, manifest))
        base = (manifest.get("dagger") or {}).get("base")
        path = None if base is None else Path(base)
    return chain


def _bar(cfg, total: int, initial: int):
    if not cfg.progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc="demonstrations", unit="instance", dynamic_ncols=True,
                file=sys.stderr)


class DemoEnsemble:
    """Demonstrations of several agent counts, one TorchRL buffer each in a ``ReplayBufferEnsemble``.

    ``sample(k)`` draws ``k`` transitions of one count, that count chosen in proportion to its share of the
    transitions, so each stored transition is as likely as in one buffer. ``len`` counts them all.
    """

    def __init__(self, buffers: dict[int, TensorDictReplayBuffer]):
        self.agents = sorted(buffers)  #: the agent counts, ascending
        self.sizes = [len(buffers[n]) for n in self.agents]
        self.ensemble = ReplayBufferEnsemble(*(buffers[n] for n in self.agents),
                                             p=[size / sum(self.sizes) for size in self.sizes], num_buffer_sampled=1)

    def __len__(self) -> int:
        return sum(self.sizes)

    def sample(self, k: int) -> TensorDictBase:
        return self.ensemble.sample(k)[0]  # the ensemble stacks the buffers it drew from: one here


class ShardStorage(Storage):
    """A read-only TorchRL storage over memory-mapped shards, indexed as one concatenation (``demos.storage=memmap``).

    Nothing is copied into memory: a sample reads its rows from the shards on disk, and the page cache keeps what was
    read only while memory is free. ``length``: the first ``length`` rows only (the rest held out).
    """

    def __init__(self, shards: list[TensorDictBase], length: int | None = None):
        sizes = torch.tensor([len(shard) for shard in shards])
        self.ends = sizes.cumsum(0)
        self.starts = self.ends - sizes
        super().__init__(max_size=int(self.ends[-1]) if length is None else length)
        self.keys = list(shards[0].keys(True, True))
        self.leaves = [[shard.get(key) for key in self.keys] for shard in shards]  # plain tensor reads, per key
        self.nested = sorted(((key if isinstance(key, tuple) else (key,), shards[0].get(key).batch_size[1:])
                              for key in shards[0].keys(True) if is_tensor_collection(shards[0].get(key))),
                             key=lambda entry: len(entry[0]))  # ("agents",): (n,), the agent dim
        self._rows = torch.arange(self.max_size)

    def __len__(self) -> int:
        return self.max_size

    def get(self, index) -> TensorDictBase:
        rows = self._rows[index]  # any int, slice or tensor index, checked against the length
        flat = rows.reshape(-1)
        shard = torch.searchsorted(self.ends, flat, right=True)
        order = torch.argsort(shard, stable=True)  # the rows grouped by shard, one read per shard and key
        shards, counts = torch.unique_consecutive(shard[order], return_counts=True)
        local = (flat - self.starts[shard])[order].split(counts.tolist())
        if not len(flat):  # no rows: the first shard's empty read, for the structure
            shards, local = torch.zeros(1, dtype=torch.long), [flat]
        back = torch.argsort(order)
        out = TensorDict(batch_size=rows.shape)
        for k, key in enumerate(self.keys):
            column = torch.cat([self.leaves[s][k][at] for s, at in zip(shards.tolist(), local)])[back]
            out.set(key, column.as_subclass(torch.Tensor).reshape(rows.shape + column.shape[1:]))
        for key, dims in self.nested:
            out.get(key).batch_size = rows.shape + dims
        return out

    def set(self, cursor, data, *, set_cursor: bool = True):
        raise RuntimeError("ShardStorage is read-only: it reads demonstrations in place on disk")

    def state_dict(self) -> dict:
        return {}  # the shards are on disk, under their manifest

    def load_state_dict(self, state_dict: dict) -> None:
        pass

    def _empty(self) -> None:
        raise RuntimeError("ShardStorage is read-only: it reads demonstrations in place on disk")


def _rows_as_read(rows: TensorDictBase) -> TensorDictBase:
    return rows  # a storage's rows are already one batch (TorchRL's own collate for a TensorStorage)


def load_demos(path, cfg, holdout: float = 0.0) -> tuple[TensorDictReplayBuffer | DemoEnsemble,
                                                          TensorDict | list[TensorDict] | None, dict]:
    """The demonstrations in ``path``: a replay buffer (``sample(k)`` decodes), the held-out ones, the manifest.

    ``path``: a demonstrations dir, or a list of them. A DAgger round (``dagger.base``) comes with the rounds
    it aggregates, its own transitions first. Dirs of several agent counts (per-agent networks play any) are
    sampled as a :class:`DemoEnsemble`, each count from its own buffer. ``holdout``: the fraction of each
    count's transitions kept out of the buffer (its last ones, so whole instances but at most one: with a
    DAgger round, the base's), returned decoded for an accuracy (a list, one per count, where there are
    several); ``None`` at 0. Rewards come scaled by ``reward_scale``, as the learner sees those it collects.
    The manifest is the first dir's. ``demos.storage``: ``memory`` copies the transitions into memory (a
    ``TensorStorage``), ``memmap`` reads them in place (a :class:`ShardStorage`; never written to), ``auto``
    chooses (:func:`storage_kind`); the samples are the same.

    Raises:
        ValueError: a dir holds no manifest or no transitions, or was made with another observation, reward,
            action layout or conflict rule than ``cfg``'s, or (``demos.ratio > 0``, mixed into the run's own
            batches) with another agent count than ``env.num_agents``.
    """
    want, groups, envs, first = demo_config(cfg), {}, {}, None
    for top in demo_paths(path):
        listed = 0  # transitions in top's dir and the rounds it aggregates
        for where, manifest in _rounds(top):
            wrong = {k: (manifest["config"].get(k), v) for k, v in want.items() if manifest["config"].get(k) != v}
            if wrong:
                raise ValueError(f"demos.path={where} was made with " + ", ".join(
                    f"{k}={a} (this run: {b})" for k, (a, b) in wrong.items())
                    + ": make demonstrations with the run's config")
            first = manifest if first is None else first
            if manifest["transitions"]:  # a round may have none: every instance skipped
                n = int(manifest["env"]["num_agents"])
                groups.setdefault(n, []).extend(TensorDict.load_memmap(where / s["name"])
                                                for s in manifest["shards"] if s["transitions"])
                envs.setdefault(n, manifest["env"])
                listed += manifest["transitions"]
        if not listed:
            raise ValueError(f"demos.path={top}: its manifest lists no transitions")
    if cfg.demos.ratio > 0 and set(groups) != {cfg.env.num_agents}:
        raise ValueError(f"demos.ratio={cfg.demos.ratio} mixes demonstrations into the run's own batches: they need "
                         f"env.num_agents={cfg.env.num_agents} agents, demos.path={path} has "
                         + ", ".join(map(str, sorted(groups))))
    kind = storage_kind(cfg.demos.storage, [shard for shards in groups.values() for shard in shards])
    buffers, kept = {}, {}
    for n, shards in groups.items():
        buffers[n], kept[n] = _buffer(cfg, envs[n], shards, holdout, first["keys"], kind)
    if len(buffers) == 1:
        (n,) = buffers
        return buffers[n], kept[n], first
    held = None if holdout == 0 else [kept[n] for n in sorted(kept)]
    return DemoEnsemble(buffers), held, first


def available_memory() -> int | None:
    """Bytes of memory a new allocation can take (Linux's ``MemAvailable``); ``None`` where unknown."""
    try:
        lines = Path("/proc/meminfo").read_text().splitlines()
    except OSError:
        return None
    return next((int(line.split()[1]) * 1024 for line in lines if line.startswith("MemAvailable:")), None)


def storage_kind(storage: str, shards: list[TensorDictBase]) -> str:
    """``demos.storage`` with ``auto`` resolved: ``memmap`` where the shards take over half the memory available."""
    if storage != "auto":
        return storage
    free = available_memory()
    return "memmap" if free is not None and sum(shard.bytes() for shard in shards) > free / 2 else "memory"


def _buffer(cfg, made_in: dict, shards: list[TensorDict], holdout: float, keys,
            kind: str) -> tuple[TensorDictReplayBuffer, TensorDict | None]:
    """One agent count's memory-mapped shards as a decoding buffer, less the last ``holdout`` of their transitions
    (returned decoded).

    ``made_in``: the env config the transitions were made in (their manifest's), whose codec decodes them.
    ``kind``: ``memory`` or ``memmap`` (:func:`storage_kind`).
    """
    agents, total = made_in["num_agents"], sum(len(shard) for shard in shards)
    held = int(round(holdout * total))
    if held >= total:
        raise ValueError(f"demos.holdout={holdout} leaves none of the {total} demonstrations of {agents} agents "
                         "to learn from")
    play = cfg.copy()
    play.env = OmegaConf.merge(cfg.env, made_in)
    env = B.make_env(play, num_envs=1)
    keys = [tuple(k) if isinstance(k, list) else k for k in keys]
    codec = compact_observations(env, keys)
    rewards = [k for k in keys if (k if isinstance(k, str) else k[-1]) == "reward"]
    # as the learner sees the rewards it collects
    transform = Compose(*[t for t in (codec, RewardScaling(0.0, cfg.reward_scale, in_keys=rewards)) if t is not None])
    if kind == "memmap":
        storage = ShardStorage(shards, total - held)
        kept = ShardStorage(shards).get(slice(total - held, total)) if held else None
    else:  # memory-mapped until torch.cat copies them out: one copy in memory, not two at the peak
        data = torch.cat(shards)
        storage, kept = TensorStorage(data[: total - held]), data[total - held:] if held else None
    rb = TensorDictReplayBuffer(storage=storage, sampler=RandomSampler(), transform=transform,
                                collate_fn=_rows_as_read)
    return rb, None if kept is None else transform(kept.clone())  # the clone: not the memory copy's slice


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="demos")
@clean_errors
def _main(cfg: DictConfig) -> None:
    out = Path(cfg.out)
    start = time.perf_counter()
    manifest = build(cfg, out)
    wall = time.perf_counter() - start
    planned = sum(s["instances"] for s in manifest["shards"])
    undegraded = f", {manifest['undegraded']} of them where the policy lost nothing" if "undegraded" in manifest else ""
    candidates = f" (up to {manifest['dagger']['candidates']} candidates each)" if "undegraded" in manifest else ""
    too_long = f", {manifest['too_long']} of them planned but too long" if "too_long" in manifest else ""
    print(f"demonstrations: {manifest['solved']} of {planned} instances solved ({manifest['skipped']} skipped"
          f"{too_long}{undegraded}), "
          f"{manifest['transitions']:,} transitions | {manifest['transitions'] / max(wall, 1e-9):,.0f} transitions/s "
          f"this run | planner {manifest['planner_seconds'] / max(planned, 1):.3f} s per instance{candidates} | {out}")
    if manifest.get("dagger"):
        print(f"DAgger ({manifest['dagger'].get('states', 'uniform')}): from states {manifest['dagger']['policy']} "
              f"reached (its rollouts {manifest.get('policy_seconds', 0.0) / max(planned, 1):.3f} s per instance); "
              "with the base "
              f"{manifest['dagger']['base']}, {sum(m['transitions'] for _, m in _rounds(out)):,} transitions in all")


def precheck(cfg) -> None:
    if OmegaConf.is_missing(cfg, "out"):
        raise ValueError("out=<demonstrations dir> is required")
    validate(cfg, DemosBuildConfig)


def main() -> None:
    hydra_main_with_clean_errors(_main, "demos", precheck=precheck)


if __name__ == "__main__":
    main()
