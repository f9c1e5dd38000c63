"""Config → objects. The only module below ``train.py`` that reads the Hydra config.

Each Hydra group maps one-to-one onto a registry: ``env.kind`` → :data:`ENV_KINDS`, ``algo.name`` → :data:`ALGOS`,
``observation.name`` → ``OBSERVATIONS``, ``heuristic.name`` → ``HEURISTICS``, ``model.name`` → ``MODELS``,
``exploration.name`` → ``EXPLORATIONS``, ``target_update.name`` →
:data:`TARGET_UPDATERS`, ``replay.name`` → :data:`SAMPLERS`, ``logger.name`` →
:data:`LOGGERS`, ``collector.name`` → :data:`COLLECTORS`.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import QValueActor
from torchrl.modules.models.multiagent import QMixer, VDNMixer
from torchrl.objectives import DQNLoss, HardUpdate, LossModule, SoftUpdate, ValueEstimators
from torchrl.objectives.multiagent import QMixerLoss
from torchrl.record.loggers import get_logger

from .envs import MAPFEnv, RandomInstances, parse_ascii_map, seed_instance, validate_instance
from .envs.instances import InstancePool, ScenarioInstances, movingai_pool
from .envs.pogema import POGEMA_SETS, load_instances, pogema_benchmark
from .exploration import EXPLORATIONS
from .models import make_agent_qnet, make_qnet
from .samplers import PrioritizedSampler

DATA_DIR = Path(__file__).parent / "data" / "movingai"
INSTANCES_DIR = Path(__file__).parent / "data" / "instances"

#: Keys a transition keeps in the replay buffer: the seed's (state, action, reward, next_state, done).
REPLAY_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


#: The per-agent transition of the factored algos; each adds the reward it learns from (and QMIX its state).
AGENT_REPLAY_KEYS = (
    ("agents", "observation"),
    ("agents", "action"),
    ("next", "agents", "observation"),
    ("next", "done"),
    ("next", "terminated"),
)


def replay_keys(cfg) -> tuple:
    """What the algo's loss reads of a transition, plus the action masks (now and next) when the env masks actions."""
    algo = get_algo(cfg)
    if not cfg.env.action_mask:
        return algo.replay_keys
    mask = ("agents", "action_mask") if algo.action_mode == "factored" else ("action_mask",)
    return algo.replay_keys + (mask, ("next", *mask))


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when present, else CPU; ``ValueError`` for CUDA without a GPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name} but no CUDA GPU is available here; use device=cpu or device=auto")
    return device


def _data_file(name: str, folder: Path = DATA_DIR, what: str = "MovingAI file") -> str:
    """``name`` as given, else the file of that name shipped in ``folder``; a ``ValueError`` if neither exists."""
    path = Path(name)
    if not path.is_absolute() and not path.exists() and (folder / name).exists():
        path = folder / name
    if not path.exists():
        raise ValueError(f"{what} {name!r} not found (looked as given and in {folder})")
    return str(path)


def _movingai_source(c, split):
    if not c.map or not c.scens:
        raise ValueError("env.kind=movingai needs env.map and at least one file in env.scens")
    scens = [_data_file(s) for s in c.scens]
    if c.agents == "random":
        return ScenarioInstances(_data_file(c.map), scens, c.num_agents, split=split)
    if c.agents != "first":
        raise ValueError(f"env.agents must be 'first' or 'random', got {c.agents!r}")
    return movingai_pool(_data_file(c.map), scens, c.num_agents)


def _ascii_source(c, split):
    if len(c.starts) != c.num_agents:
        raise ValueError(f"env.kind=ascii: env.num_agents={c.num_agents} but {len(c.starts)} starts are given")
    return InstancePool([validate_instance(parse_ascii_map(c.rows), c.starts, c.goals)])


def _pogema_source(c, split):
    if c.set is None:
        raise ValueError(f"env.kind=pogema needs env.set, one of {', '.join(POGEMA_SETS)}")
    pool = InstancePool(pogema_benchmark(c.set, c.num_agents), sequential=split == "eval", pad=True)
    pool.max_steps = POGEMA_SETS[c.set].max_steps  # the protocol's step limit, not env.max_steps
    return pool


def _file_source(c, split):
    if not c.path:
        raise ValueError("env.kind=instances needs env.path, a JSON file of instances (see envs/pogema.py)")
    return InstancePool(load_instances(_data_file(c.path, INSTANCES_DIR, "instance file"), c.num_agents),
                        sequential=split == "eval", pad=True)


#: ``(env config, split) -> InstanceSource``; fixed instances ignore the split (their task is the instance),
#: except that instance lists (pogema, instances) play in order for evaluation, each instance once per pass.
ENV_KINDS = {
    "seed": lambda c, split: InstancePool([seed_instance(c.num_agents)]),
    "ascii": _ascii_source,
    "random": lambda c, split: RandomInstances(c.height, c.width, c.num_agents, c.density, split=split),
    "movingai": _movingai_source,
    "pogema": _pogema_source,
    "instances": _file_source,
}


def make_source(env_cfg, split: str = "train"):
    """The instance source of ``env_cfg.kind``; random ones keep only their ``split`` part."""
    if env_cfg.kind not in ENV_KINDS:
        raise ValueError(f"unknown env.kind {env_cfg.kind!r}; choose one of {sorted(ENV_KINDS)}")
    return ENV_KINDS[env_cfg.kind](env_cfg, split)


def make_env(cfg, *, num_envs: int | None = None, seed: int | None = None, device=None,
             split: str = "train") -> MAPFEnv:
    """The batched training env, or with ``split="eval"`` the held-out evaluation one."""
    source = make_source(cfg.env, split)
    return MAPFEnv(
        source=source,
        batch_size=(num_envs or cfg.env.num_envs,),
        max_steps=getattr(source, "max_steps", None) or cfg.env.max_steps,
        heuristic=cfg.heuristic.name,
        heuristic_weight=cfg.heuristic.weight,
        gamma=cfg.gamma,
        device=device,
        seed=cfg.seed if seed is None else seed,
        observation=cfg.observation.name,
        action_mask=cfg.env.action_mask,
        action_mode=get_algo(cfg).action_mode,
        collisions=cfg.env.collisions,
    )


def set_curriculum(cfg, env: MAPFEnv, frames: int) -> None:
    """Density of the curriculum after ``frames`` training frames (linear ramp; a no-op when off)."""
    c = cfg.env
    if c.curriculum_frames > 0:
        progress = min(1.0, frames / c.curriculum_frames)
        env.source.density = c.curriculum_density + progress * (c.density - c.curriculum_density)


def make_actor(cfg, env: EnvBase) -> QValueActor:
    """The Q-network of ``cfg.model`` in a ``QValueActor``: over the joint actions, or per agent (factored env).

    Per agent it reads ``("agents", "observation")`` and writes ``("agents", "action_value")``,
    ``("agents", "action")`` and ``("agents", "chosen_action_value")``, one shared network for all agents.
    """
    c = cfg.model
    if c.distance_prior and cfg.observation.name != "distance":
        raise ValueError(f"model.distance_prior reads the BFS distance planes: add observation=distance "
                         f"(got observation={cfg.observation.name})")
    kwargs = dict(hidden=list(c.hidden), input=c.input, init_std=c.init_std, dueling=c.dueling,
                  channels=list(c.channels), radius=c.radius, branching=c.branching, distance_prior=c.distance_prior)
    lead = len(env.batch_size)
    if not env.factored:
        spec = env.action_spec_unbatched
        net = make_qnet(c.name, env.observation_spec["observation"].shape[lead:], env.num_agents, spec.space.n,
                        observation=cfg.observation.name, **kwargs)
        mask = "action_mask" if env.action_mask else None
        return QValueActor(net, in_keys=["observation"], spec=spec, action_mask_key=mask).to(env.device)
    net = make_agent_qnet(c.name, env.observation_spec["agents", "observation"].shape[lead + 1:], env.num_agents,
                          c.agent_id, **kwargs)
    return QValueActor(
        net, in_keys=[("agents", "observation")], spec=env.full_action_spec_unbatched, action_space="categorical",
        action_key=("agents", "action"), action_value_key=("agents", "action_value"),
        chosen_action_value_key=("agents", "chosen_action_value"),
        action_mask_key=("agents", "action_mask") if env.action_mask else None,
    ).to(env.device)


def make_exploration(cfg, env: EnvBase):
    c = cfg.exploration
    if c.name not in EXPLORATIONS:
        raise ValueError(f"unknown exploration {c.name!r}; choose one of {sorted(EXPLORATIONS)}")
    if env.factored:  # each agent explores on its own: ε per agent
        key, spec = ("agents", "action"), env.full_action_spec_unbatched
        mask = ("agents", "action_mask") if env.action_mask else None
    else:
        key, spec, mask = "action", env.action_spec_unbatched, "action_mask" if env.action_mask else None
    return EXPLORATIONS[c.name](spec, c, mask, key).to(env.device)


def make_policy(actor, exploration) -> TensorDictSequential:
    """Greedy actor followed by ε-greedy exploration (a no-op under ``ExplorationType.DETERMINISTIC``)."""
    return TensorDictSequential(actor, exploration)


def make_loss(cfg, actor, env: MAPFEnv | None = None) -> LossModule:
    """The loss of ``cfg.algo`` around ``actor`` (QMIX also needs ``env``, for its state's shape)."""
    loss = get_algo(cfg).make_loss(cfg, actor, env)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    return loss


class IndependentDQNLoss(DQNLoss):
    """TorchRL's ``DQNLoss`` on the ``("agents", …)`` keys: every agent its own TD target on its own reward.

    Independent Q-learning (Tan, 1993) with one shared network: agent ``i`` regresses
    ``Q(o_i, a_i)`` on ``r_i + γ·max Q_target(o'_i, ·)`` (double DQN if set). Each agent learns
    from its own ``("agents", "reward")`` rather than from the team reward: with the team reward
    and no mixer, an agent's target would carry the other agents' rewards, noise it cannot
    attribute. The shared ``done``/``terminated`` are broadcast over the agents, and the
    replay priority of a transition is its largest per-agent squared TD error.
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        nxt = tensordict.get("next")
        agents = nxt.get("agents")
        for key in ("done", "terminated"):
            agents.set(key, nxt.get(key).unsqueeze(-2).expand(*agents.batch_size, 1))
        weight_key = self.tensor_keys.priority_weight
        weights = tensordict.get(weight_key, None)
        if weights is not None and weights.dim() == tensordict.batch_dims:  # (B,) → (B, n), as the loss
            tensordict.set(weight_key, weights.unsqueeze(-1).expand(agents.batch_size))
        out = super().forward(tensordict)
        tensordict.set(self.tensor_keys.priority, tensordict.get(self.tensor_keys.priority).amax(-2))
        return out


def _dqn_loss(cfg, actor, env):
    return DQNLoss(actor, loss_function=cfg.loss_function, delay_value=True, double_dqn=cfg.double_dqn)


def _iql_loss(cfg, actor, env):
    loss = IndependentDQNLoss(actor, loss_function=cfg.loss_function, delay_value=True, double_dqn=cfg.double_dqn,
                              action_space="categorical")
    loss.set_keys(action_value=("agents", "action_value"), action=("agents", "action"),
                  value=("agents", "chosen_action_value"), reward=("agents", "reward"),
                  done=("agents", "done"), terminated=("agents", "terminated"))
    return loss


def _mixer_loss(actor, mixer: TensorDictModule, cfg) -> QMixerLoss:
    """TorchRL's ``QMixerLoss``: Q_tot of the agents' chosen values, one TD target on the team reward.

    No double DQN here: QMixerLoss bootstraps with the target network's per-agent maxima.
    """
    return QMixerLoss(actor, mixer, loss_function=cfg.loss_function, delay_value=True, action_space="categorical")


def _vdn_loss(cfg, actor, env):
    n = actor.spec["agents", "action"].shape[-1]
    mixer = VDNMixer(n_agents=n, device=None)
    return _mixer_loss(actor, TensorDictModule(mixer, in_keys=[("agents", "chosen_action_value")],
                                               out_keys=["chosen_action_value"]), cfg)


def _qmix_loss(cfg, actor, env):
    if env is None:
        raise ValueError("algo=qmix needs the env to size its state: make_loss(cfg, actor, env)")
    state_shape = env.observation_spec["state"].shape[len(env.batch_size):]
    mixer = QMixer(state_shape=state_shape, mixing_embed_dim=cfg.algo.mixing_embed_dim, n_agents=env.num_agents,
                   device=env.device)
    # The global state is the env's compact "state" (positions, goals, distances to go), not the joint planes.
    return _mixer_loss(actor, TensorDictModule(mixer, in_keys=[("agents", "chosen_action_value"), "state"],
                                               out_keys=["chosen_action_value"]), cfg)


@dataclasses.dataclass(frozen=True)
class Algo:
    """One ``algo`` option: the env's action mode, its loss ``(cfg, actor, env) -> LossModule``, its replay keys."""

    action_mode: str
    make_loss: Callable
    replay_keys: tuple


ALGOS = {
    "dqn": Algo("joint", _dqn_loss, REPLAY_KEYS),
    "iql": Algo("factored", _iql_loss, AGENT_REPLAY_KEYS + (("next", "agents", "reward"),)),
    "vdn": Algo("factored", _vdn_loss, AGENT_REPLAY_KEYS + (("next", "reward"),)),
    "qmix": Algo("factored", _qmix_loss, AGENT_REPLAY_KEYS + (("next", "reward"), "state", ("next", "state"))),
}


def get_algo(cfg) -> Algo:
    """``ALGOS[cfg.algo.name]``, after checking that the rest of ``cfg`` suits it (``ValueError`` otherwise)."""
    name = cfg.algo.name
    if name not in ALGOS:
        raise ValueError(f"unknown algo {name!r}; choose one of {sorted(ALGOS)}")
    algo = ALGOS[name]
    if algo.action_mode == "joint" and cfg.model.agent_id:
        raise ValueError(f"model.agent_id=true is for the per-agent algos (iql, vdn, qmix), not algo={name}")
    if algo.action_mode == "factored" and cfg.model.branching:
        raise ValueError(f"model.branching=true splits joint actions, for algo=dqn; algo={name} already acts per agent")
    if algo.action_mode == "factored" and cfg.observation.name == "seed":
        raise ValueError(f"algo={name} reads agent-centric planes: use observation=distance or observation=channels, "
                         "not observation=seed")
    if name == "qmix" and cfg.algo.mixing_embed_dim < 1:
        raise ValueError(f"algo.mixing_embed_dim must be >= 1, got {cfg.algo.mixing_embed_dim}")
    return algo


TARGET_UPDATERS = {
    "hard": lambda loss, c: HardUpdate(loss, value_network_update_interval=c.interval),
    "soft": lambda loss, c: SoftUpdate(loss, tau=c.tau),
}


def make_target_updater(cfg, loss):
    c = cfg.target_update
    if c.name not in TARGET_UPDATERS:
        raise ValueError(f"unknown target_update {c.name!r}; choose one of {sorted(TARGET_UPDATERS)}")
    return TARGET_UPDATERS[c.name](loss, c)


SAMPLERS = {
    "uniform": lambda c: RandomSampler(),
    "prioritized": lambda c: PrioritizedSampler(c.memory_capacity, alpha=c.alpha, beta=c.beta),
}


def make_replay(cfg, device) -> TensorDictReplayBuffer:
    c = cfg.replay
    if c.name not in SAMPLERS:
        raise ValueError(f"unknown replay {c.name!r}; choose one of {sorted(SAMPLERS)}")
    if c.memory_capacity < c.batch_size:
        raise ValueError(f"replay.memory_capacity={c.memory_capacity} is below replay.batch_size={c.batch_size}")
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(c.memory_capacity, device=device),
        sampler=SAMPLERS[c.name](c),
        batch_size=c.batch_size,
        priority_key="td_error",
    )


# auto_register_policy_transforms=False: the policies here keep no recurrent state, so they need
# no InitTracker (TorchRL 0.14 warns that it would add one from 0.15).


def _make_single(make_env_fn, policy, frames, random_frames, cfg, device):
    return Collector(
        make_env_fn(), policy, frames_per_batch=cfg.frames_per_batch, total_frames=frames,
        init_random_frames=random_frames, device=device, auto_register_policy_transforms=False,
    )


def _make_multisync(make_env_fn, policy, frames, random_frames, cfg, device):
    collector = MultiSyncCollector(
        [make_env_fn] * cfg.collector.num_workers, policy, frames_per_batch=cfg.frames_per_batch,
        total_frames=frames, init_random_frames=random_frames, device=device,
        auto_register_policy_transforms=False,
    )
    collector.set_seed(cfg.seed)  # distinct seeds per worker, or their random instances would repeat
    return collector


COLLECTORS = {"single": _make_single, "multisync": _make_multisync}


def make_collector(cfg, make_env_fn, policy, total_frames: int, device, done_frames: int = 0):
    """``Collector`` (or ``MultiSyncCollector`` workers) running ``policy`` for ``total_frames`` frames.

    ``done_frames``: frames a resumed run has already collected, which count against ``init_random_frames``.
    """
    if cfg.collector.name not in COLLECTORS:
        raise ValueError(f"unknown collector {cfg.collector.name!r}; choose one of {sorted(COLLECTORS)}")
    random_frames = max(0, cfg.init_random_frames - done_frames)
    return COLLECTORS[cfg.collector.name](make_env_fn, policy, total_frames, random_frames, cfg, device)


LOGGERS = {"csv": "csv", "tensorboard": "tensorboard", "wandb": "wandb"}


def make_logger(cfg, run_dir: str | os.PathLike):
    """A TorchRL logger writing under ``run_dir/logs``."""
    c = cfg.logger
    if c.name not in LOGGERS:
        raise ValueError(f"unknown logger {c.name!r}; choose one of {sorted(LOGGERS)}")
    kwargs = {}
    if c.name == "wandb":
        kwargs = {"project": c.project, "mode": c.mode, "save_dir": str(run_dir)}
    return get_logger(LOGGERS[c.name], logger_name=str(Path(run_dir) / "logs"), experiment_name="metrics", **kwargs)
