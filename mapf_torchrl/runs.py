"""One way to load a training run: :func:`load_run` gives its config, an env factory on its settings, and its actor.

``evaluate``, ``benchmark``, the benchmark scripts and the notebooks read runs through it, so a
checkpoint is interpreted in one place (after ``cleanrl_utils/evals``)::

    cfg, make_env, actor = load_run("outputs/2026-12-16/10-00-00")
    env = make_env(num_envs=64)            # the held-out evaluation instances of the run's env option
    metrics, _ = evaluate(actor, env, 64)
"""

from __future__ import annotations

import dataclasses
import functools
import shutil
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ValidationError

from . import builders as B
from .algorithms import Algorithm, get_algo
from .checkpoint import load_checkpoint, save_checkpoint
from .config import TrainConfig, validate
from .utils import AVERAGED_FROM, EXPORTED_FROM, atomic_path, write_json_atomic, write_text_atomic


@dataclasses.dataclass(frozen=True)
class Run:
    """A trained run: ``cfg`` (its composed config), ``checkpoint`` (its ``checkpoint.pt``), and what they build.

    Unpacks as ``cfg, make_env, actor = run``.
    """

    run_dir: Path
    cfg: DictConfig
    checkpoint: dict
    key: str = "run_dir"  #: the option the directory came from, for the error messages

    @property
    def algo(self) -> Algorithm:
        return get_algo(self.cfg)

    def make_env(self, num_envs: int = 1, seed: int | None = None, device=None, split: str = "eval", env=None):
        """A :class:`~mapf_torchrl.envs.MAPFEnv` with the run's observation, reward and action layout.

        Args:
            num_envs: batch size.
            seed: instance stream seed (default: the run's ``env.eval_seed``).
            device: torch device (default: CPU).
            split: ``"eval"`` (the held-out part of random sources) or ``"train"``.
            env: another env option (an :class:`~mapf_torchrl.config.EnvConfig` node) than the run's.

        Raises:
            ValueError: ``env`` has an agent count the run's network cannot play.
        """
        cfg = self.cfg
        if env is not None:
            if not self.algo.serves(env.num_agents):
                raise ValueError(f"the run was trained with {cfg.env.num_agents} agents; env.num_agents="
                                 f"{env.num_agents} needs another network (add env.num_agents={cfg.env.num_agents})")
            cfg = cfg.copy()
            cfg.env = env
        return B.make_env(cfg, num_envs=num_envs, seed=cfg.env.eval_seed if seed is None else seed, device=device,
                          split=split)

    def make_actor(self, env):
        """The run's trained actor, built for ``env`` (its specs) and on its device.

        Raises:
            ValueError: the checkpoint's network does not fit ``env`` (a joint network is tied to its map size).
        """
        actor = self.algo.make_actor(env)
        try:
            actor.load_state_dict(self.checkpoint["actor"])
        except RuntimeError:
            raise ValueError(f"{self.key}={self.run_dir}: its network does not fit {env.height}x{env.width} maps "
                             f"with {env.num_agents} agents (a joint network is tied to its map size)") from None
        return actor.to(env.device)

    @functools.cached_property
    def actor(self):
        """The actor on the run's own evaluation env (CPU)."""
        return self.make_actor(self.make_env())

    def __iter__(self):
        return iter((self.cfg, self.make_env, self.actor))


def load_run(run_dir: str | Path, key: str = "run_dir") -> Run:
    """The training run in ``run_dir`` (its ``checkpoint.pt``, read with ``weights_only=True``).

    Raises:
        ValueError: no such directory, no checkpoint, or a corrupt one (``key`` names the option in the message).
    """
    ckpt = load_checkpoint(run_dir, key=key)
    cfg = OmegaConf.merge(OmegaConf.structured(TrainConfig), ckpt["config"])
    return Run(Path(run_dir), cfg, ckpt, key)


def load_per_agent_runs(run_dirs, key: str = "RUN_DIR") -> list[Run]:
    """:func:`load_run` of each of ``run_dirs``, each a per-agent run (the only kind that plays any agent count).

    Raises:
        ValueError: as :func:`load_run`, or a run of a joint algorithm (``dqn``).
    """
    runs = [load_run(r, key=key) for r in run_dirs]
    for path, r in zip(run_dirs, runs):
        if r.algo.action_mode != "factored":
            raise ValueError(f"{path} is algo={r.cfg.algo.name}: only per-agent runs play another agent count")
    return runs


#: The per-agent model shipped in the package: ``policy=pretrained`` in ``evaluate`` and ``benchmark``.
#: Its MODEL.md says how it was trained and what it measured.
PRETRAINED = "pretrained"
PRETRAINED_DIR = Path(__file__).resolve().parent / "data" / "pretrained"

#: What a run's checkpoint keeps when it is exported to play (:func:`export_run`): no optimizer, replay or RNG.
PLAY_KEYS = ("actor", "config", "counters", "curve")


def policy_dir(policy: str | Path) -> Path:
    """The run directory a ``policy=`` names: the shipped model for ``pretrained``, else the directory itself."""
    return PRETRAINED_DIR if str(policy) == PRETRAINED else Path(policy)


def init_from(learner, source: str | Path) -> Run:
    """Load ``source``'s network weights (a run dir, or ``pretrained``) into ``learner``'s actor and target.

    Raises:
        ValueError: ``source`` is no run (:func:`load_run`), or its network is not the one ``learner`` builds
            (naming the algo, observation and model options that differ).
    """
    run = load_run(policy_dir(source), key="init")
    try:
        learner.actor.load_state_dict(run.checkpoint["actor"])
    except RuntimeError:
        c = run.cfg
        differ = network_differences(c, learner.cfg) if learner.cfg is not None else []
        raise ValueError(f"init={source}: its network (algo={c.algo.name}, observation={c.observation.name}, "
                         f"model={c.model.name}) is not the one this run builds: give the same algo, observation "
                         "and model options" + (f"; it has {', '.join(differ)}" if differ else "")) from None
    learner.sync_target()
    return run


def network_differences(source: DictConfig, cfg: DictConfig, ours: str = "this run") -> list[str]:
    """The ``algo.name`` and ``observation``/``model`` options where ``source`` differs from ``cfg`` (``ours``), each
    as the override that would give ``source``'s value: ``model.hidden=[192] (this run [64])``."""
    def flat(c: DictConfig) -> dict:
        return {"algo.name": c.algo.name,
                **{f"{group}.{k}": v for group in ("observation", "model")
                   for k, v in OmegaConf.to_container(c[group], resolve=True).items()}}

    theirs, mine = flat(source), flat(cfg)
    return [f"{k}={_value(theirs[k])} ({ours} {_value(mine.get(k))})" for k in theirs if theirs[k] != mine.get(k)]


def _value(v) -> str:
    return "null" if v is None else str(v).replace(" ", "") if isinstance(v, list) else str(v)


#: What a run writes about itself at its end, which ``export_run(..., with_results=True)`` carries along.
RESULT_FILES = ("eval.json", "learning_curve.png")
#: The options a model may be exported with other than its run's (``export_run(..., play=...)``): they change how
#: the trained network plays, never its weights.
PLAY_OPTIONS = ("model.max_neighbours", "model.comm_radius")


def parse_play_options(items) -> dict:
    """``["model.max_neighbours=4", …]`` (the command lines' ``--set``) as ``{"model.max_neighbours": 4, …}``.

    Raises:
        ValueError: an item without ``=``.
    """
    import yaml

    play = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item}: give KEY=VALUE")
        play[key] = yaml.safe_load(value)
    return play


def play_config(run: Run, play: dict) -> dict:
    """``run``'s config with the :data:`PLAY_OPTIONS` in ``play`` (``{"model.max_neighbours": 4}``) set.

    Raises:
        ValueError: a key that is not a play option, a value out of its range, or a network the new config
            does not load the run's weights into.
    """
    if other := sorted(set(play) - set(PLAY_OPTIONS)):
        raise ValueError(f"{', '.join(other)}: not a play option (they change the weights or the instances): "
                         f"{', '.join(PLAY_OPTIONS)}")

    def with_play(config: DictConfig) -> DictConfig:
        for k, v in play.items():
            try:
                OmegaConf.update(config, k, v)
            except ValidationError as e:
                raise ValueError(f"{k}={v}: {str(e.msg).splitlines()[0]}") from None
        return config

    cfg = with_play(run.cfg.copy())  # typed by the schema: wrong types and ranges are refused here
    validate(cfg)
    played = Run(run.run_dir, cfg, run.checkpoint, run.key)
    played.make_actor(played.make_env())  # the weights still load
    return OmegaConf.to_container(with_play(OmegaConf.create(run.checkpoint["config"])))


def export_run(run_dir: str | Path, out_dir: str | Path, key: str = "run_dir", with_results: bool = False,
               play: dict | None = None) -> Path:
    """Write what playing a run needs (its actor's weights, config, counters, curve) into ``out_dir``.

    ``out_dir/checkpoint.pt`` loads with :func:`load_run` like the run itself, at about a quarter of
    its size; ``out_dir/config.yaml`` is the run's composed config. ``with_results`` also copies the run's
    :data:`RESULT_FILES` that exist (what ``benchmarks/tables.py`` reads of a committed run). ``play`` sets
    :data:`PLAY_OPTIONS` in the exported config (:func:`play_config`), recorded in :data:`EXPORTED_FROM`. All
    are written atomically, the checkpoint last.

    Raises:
        ValueError: ``run_dir`` is no run (:func:`load_run`), ``out_dir`` is ``run_dir`` itself, ``play`` is
            refused by :func:`play_config`, or it is given with ``with_results`` (the run's own evaluation).
    """
    run = load_run(run_dir, key=key)
    out = Path(out_dir)
    if out.resolve() == run.run_dir.resolve():
        raise ValueError(f"{key}={run_dir}: export it into another directory, not over the run itself")
    if play and with_results:
        raise ValueError("the run's own results were measured with its own options, not with the play options")
    config = play_config(run, play) if play else run.checkpoint["config"]
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(config))
    if play:
        write_json_atomic(out / EXPORTED_FROM, {"run": Path(run_dir).as_posix(), "play": dict(play)})
    else:  # an export over an earlier one with play options: its record would no longer hold
        (out / EXPORTED_FROM).unlink(missing_ok=True)
    for name in RESULT_FILES if with_results else ():
        if (run.run_dir / name).is_file():
            with atomic_path(out / name) as tmp:
                shutil.copyfile(run.run_dir / name, tmp)
    # the checkpoint last: until it is there, the directory is no run (load_run refuses it)
    return save_checkpoint(out, {**{k: run.checkpoint[k] for k in PLAY_KEYS if k in run.checkpoint},
                                 "config": config})


def average_runs(run_dirs, out_dir: str | Path) -> Path:
    """Write one network whose weights are the mean of ``run_dirs``' (a uniform "model soup", Wortsman et al. 2022).

    Averaging weights works where the runs were fine-tuned from the same weights (two seeds of one ``init=`` step);
    from different starts the mean is usually no network at all, so measure it like any run. ``out_dir`` gets the
    mean actor, the first run's config, the runs' counters summed (the training it cost), no learning curve, and
    :data:`AVERAGED_FROM` naming the runs; all written atomically. It loads with :func:`load_run`.

    Raises:
        ValueError: fewer than two runs, one that is no run or a joint one (:func:`load_per_agent_runs`), a network
            that differs from the first's (naming the options), or ``out_dir`` one of the runs.
    """
    runs = _combinable(run_dirs, "average the weights of", out_dir)
    actor = {k: torch.stack([r.checkpoint["actor"][k] for r in runs]).mean(0) if v.is_floating_point() else v
             for k, v in runs[0].checkpoint["actor"].items()}
    return _write_combined(runs, out_dir, actor, runs[0].checkpoint["config"], "weights")


def ensemble_runs(run_dirs, out_dir: str | Path) -> Path:
    """Write :func:`ensemble_of` ``run_dirs`` into ``out_dir``, as :func:`average_runs` writes its mean.

    Raises:
        ValueError: as :func:`ensemble_of`, or ``out_dir`` one of the runs.
    """
    runs = _combinable(run_dirs, "make an ensemble of", out_dir)
    ensemble = ensemble_of(runs)
    return _write_combined(runs, out_dir, ensemble.checkpoint["actor"], ensemble.checkpoint["config"], "q_values")


def ensemble_of(runs) -> Run:
    """One run that plays the mean of ``runs``' Q-values (``model.ensemble``, :class:`~.comm.CommEnsemble`).

    Unlike :func:`average_runs` it keeps every network, so the runs need no common start, and a step costs one
    forward per run. ``runs`` are run directories or loaded :class:`Run` objects; the result lives in memory, in
    the first run's directory, with ``model.ensemble`` in its config.

    Raises:
        ValueError: as :func:`average_runs`, a run whose network is not ``model=comm``, or one that is an ensemble.
    """
    from .comm import CommEnsemble, CommQNet

    runs = _combinable(runs, "make an ensemble of")
    for r in runs:
        if r.cfg.model.name != "comm" or r.cfg.model.ensemble > 1:
            what = "an ensemble already" if r.cfg.model.name == "comm" else f"model={r.cfg.model.name}"
            raise ValueError(f"{r.run_dir}: an ensemble is made of single model=comm networks; it is {what}")
    config = OmegaConf.to_container(OmegaConf.create(runs[0].checkpoint["config"]))
    config["model"]["ensemble"] = len(runs)
    ensemble = Run(runs[0].run_dir, OmegaConf.merge(OmegaConf.structured(TrainConfig), config), {})
    actor = ensemble.algo.make_actor(ensemble.make_env())
    members = next(m for m in actor.modules() if isinstance(m, CommEnsemble)).members
    for member, r in zip(members, runs):
        member.load_state_dict(next(m for m in r.actor.modules() if isinstance(m, CommQNet)).state_dict())
    return dataclasses.replace(ensemble, checkpoint={"actor": actor.state_dict(), "config": config})


def _combinable(runs, what: str, out_dir=None) -> list[Run]:
    """``runs`` (directories or :class:`Run` objects) loaded, if they are two or more per-agent runs of one network,
    none of them ``out_dir``."""
    if len(runs) < 2:
        raise ValueError(f"{what} two runs or more, not {len(runs)}")
    runs = [r if isinstance(r, Run) else load_per_agent_runs([r], key="run_dir")[0] for r in runs]
    first = runs[0]
    for r in runs[1:]:
        if differ := network_differences(r.cfg, first.cfg, ours=first.run_dir.name):
            raise ValueError(f"{r.run_dir}: its network is not the one of {first.run_dir}: it has {', '.join(differ)}")
    if out_dir is not None and any(Path(out_dir).resolve() == r.run_dir.resolve() for r in runs):
        raise ValueError(f"{out_dir}: write the result into another directory, not over one of its runs")
    return runs


def _write_combined(runs: list[Run], out_dir, actor: dict, config, of: str) -> Path:
    """Write the combination of ``runs`` into ``out_dir``: ``actor``, ``config``, their counters summed, and
    :data:`AVERAGED_FROM` naming the runs and what was averaged (``of``); all atomically, the checkpoint last."""
    out = Path(out_dir)
    counters = {k: sum(r.checkpoint["counters"].get(k, 0) for r in runs)
                for k, v in runs[0].checkpoint["counters"].items() if isinstance(v, (int, float))}
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(config))
    write_json_atomic(out / AVERAGED_FROM, {"runs": [r.run_dir.as_posix() for r in runs], "weights": "uniform",
                                            "of": of})
    # the checkpoint last: until it is there, the directory is no run (load_run refuses it)
    return save_checkpoint(out, {"actor": actor, "config": config, "counters": counters})
