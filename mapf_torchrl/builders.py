"""Config → the env, the collector and the logger: what a run is made of besides its algorithm.

It owns the registries of three Hydra groups: ``env.kind`` → :data:`ENV_KINDS` (where instances
come from), ``collector.name`` → :data:`COLLECTORS` and ``logger.name`` → :data:`LOGGERS`. The
others live with what they build: ``algo.name`` → :data:`mapf_torchrl.algorithms.ALGOS` (actor,
exploration, loss, target updater: :class:`~mapf_torchrl.algorithms.common.Algorithm`),
``observation.name`` → ``envs.observations.OBSERVATIONS``, ``heuristic.name`` →
``envs.rewards.HEURISTICS``, ``model.name`` → ``models.MODELS``, ``exploration.name`` →
``exploration.EXPLORATIONS``, ``target_update.name`` → ``algorithms.TARGET_UPDATERS``,
``replay.name`` → ``samplers.SAMPLERS``.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, RewardScaling, RewardSum, TransformedEnv
from torchrl.record.loggers import TensorboardLogger, get_logger

from .algorithms import get_algo
from .envs import MAPFEnv, MazeInstances, RandomInstances, parse_ascii_map, seed_instance, validate_instance
from .envs.instances import InstancePool, ScenarioInstances, movingai_pool
from .envs.pogema import POGEMA_SETS, load_instances, pogema_benchmark

DATA_DIR = Path(__file__).parent / "data" / "movingai"
INSTANCES_DIR = Path(__file__).parent / "data" / "instances"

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
    "random": lambda c, split: RandomInstances(c.height, c.width, c.num_agents, c.density, split=split,
                                               min_size=c.min_size, min_density=c.min_density),
    "maze": lambda c, split: MazeInstances(c.height, c.width, c.num_agents, c.density, split=split,
                                           min_size=c.min_size, min_density=c.min_density),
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
             split: str = "train", source=None) -> MAPFEnv:
    """The batched training env, or with ``split="eval"`` the held-out evaluation one (``source``: other instances)."""
    source = make_source(cfg.env, split) if source is None else source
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
        fov_radius=cfg.env.fov_radius,
    )


def make_train_env(cfg, env: MAPFEnv) -> TransformedEnv:
    """``env`` as the collector steps it: episode returns summed (raw), every reward key scaled by ``reward_scale``.

    Every reward key: the team ``"reward"`` and, in the factored mode, ``("agents", "reward")``.
    """
    return TransformedEnv(env, Compose(RewardSum(), RewardScaling(0.0, cfg.reward_scale,
                                                                  in_keys=list(env.reward_keys))))


def set_curriculum(cfg, env: MAPFEnv, frames: int) -> None:
    """Density of the curriculum after ``frames`` training frames (linear ramp; a no-op when off)."""
    c = cfg.env
    if c.curriculum_frames > 0:
        progress = min(1.0, frames / c.curriculum_frames)
        env.source.density = c.curriculum_density + progress * (c.density - c.curriculum_density)


# auto_register_policy_transforms=False: the policies here keep no recurrent state, so they need
# no InitTracker (TorchRL 0.14 warns that it would add one from 0.15).


def compile_mode(cfg) -> str | None:
    """``torch.compile``'s mode under ``cfg.compile`` (``None``: not compiled): TorchRL's sota dqn's default."""
    c = cfg.compile
    return (c.mode or ("default" if c.cudagraphs else "reduce-overhead")) if c.enabled else None


def compile_kwargs(cfg) -> dict:
    """The collector's ``compile_policy`` / ``cudagraph_policy`` for ``cfg.compile``."""
    mode = compile_mode(cfg)
    return {"compile_policy": {"mode": mode} if mode else False,
            "cudagraph_policy": {"warmup": 10} if cfg.compile.cudagraphs else False}


def _make_single(make_env_fn, policy, frames, random_frames, cfg, device):
    return Collector(
        make_env_fn(), policy, frames_per_batch=cfg.frames_per_batch, total_frames=frames,
        init_random_frames=random_frames, device=device, auto_register_policy_transforms=False,
        **compile_kwargs(cfg),
    )


def _make_multisync(make_env_fn, policy, frames, random_frames, cfg, device):
    collector = MultiSyncCollector(
        [make_env_fn] * cfg.collector.num_workers, policy, frames_per_batch=cfg.frames_per_batch,
        total_frames=frames, init_random_frames=random_frames, device=device,
        auto_register_policy_transforms=False, **compile_kwargs(cfg),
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


#: ``logger.name`` values: TorchRL's ``get_logger`` names.
LOGGERS = ("csv", "tensorboard", "wandb")


def make_logger(cfg, run_dir: str | os.PathLike, resumed_at: int | None = None):
    """A TorchRL logger writing under ``run_dir/logs``.

    ``resumed_at``: the frames of the checkpoint a resumed run continues from. TensorBoard then hides
    what the interrupted run logged after it (``SummaryWriter(purge_step=…)``), so no step shows
    twice; the CSV logs are cut there by ``train.truncate_csv_logs``.
    """
    c = cfg.logger
    if c.name not in LOGGERS:
        raise ValueError(f"unknown logger {c.name!r}; choose one of {sorted(LOGGERS)}")
    logs = str(Path(run_dir) / "logs")
    if c.name == "tensorboard" and resumed_at is not None:
        return _ResumedTensorboardLogger("metrics", logs, purge_step=resumed_at + 1)
    kwargs = {}
    if c.name == "wandb":
        kwargs = {"project": c.project, "mode": c.mode, "save_dir": str(run_dir)}
    return get_logger(c.name, logger_name=logs, experiment_name="metrics", **kwargs)


class _ResumedTensorboardLogger(TensorboardLogger):
    """TorchRL's ``TensorboardLogger`` whose writer purges the steps from ``purge_step`` on."""

    def __init__(self, exp_name: str, log_dir: str, purge_step: int):
        self.purge_step = purge_step
        super().__init__(exp_name=exp_name, log_dir=log_dir)

    def _create_experiment(self):
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(log_dir=os.path.join(self.log_dir, self.exp_name), purge_step=self.purge_step)
