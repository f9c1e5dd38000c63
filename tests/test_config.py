"""Hydra config: every group option composes, groups map one-to-one onto the registries, the schema is strict."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

import mapf_torchrl.cli as cli
from conftest import OPTION_NEEDS, compose_train
from mapf_torchrl import builders as B
from mapf_torchrl import algorithms, samplers
from mapf_torchrl.algorithms import get_algo
from mapf_torchrl.config import TrainConfig, validate
from mapf_torchrl.envs.observations import OBSERVATIONS
from mapf_torchrl.envs.rewards import HEURISTICS
from mapf_torchrl.exploration import EXPLORATIONS
from mapf_torchrl.models import MODELS
from mapf_torchrl.pretrain import PRETRAINERS

CONF = Path(cli.CONFIG_DIR)

#: Group → (the config key naming the registry entry, the registry).
REGISTRIES = {
    "env": ("kind", B.ENV_KINDS),
    "algo": ("name", algorithms.ALGOS),
    "observation": ("name", OBSERVATIONS),
    "heuristic": ("name", HEURISTICS),
    "model": ("name", MODELS),
    "exploration": ("name", EXPLORATIONS),
    "target_update": ("name", algorithms.TARGET_UPDATERS),
    "replay": ("name", samplers.SAMPLERS),
    "logger": ("name", B.LOGGERS),
    "collector": ("name", B.COLLECTORS),
    "pretrain": ("name", PRETRAINERS),
}


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


ALL_OPTIONS = [(g, o) for g in REGISTRIES for o in options(g)]


#: Groups of whole recipes (several groups' choices and top-level values), not of one registry.
RECIPES = ("experiment",)


def test_every_group_has_options_and_a_registry():
    groups = sorted(p.name for p in CONF.iterdir() if p.is_dir() and p.name != "hydra")
    assert groups == sorted([*REGISTRIES, *RECIPES])
    for group in groups:
        assert options(group), f"conf/{group}/ has no options"


def test_defaults_compose_to_the_schema():
    cfg = compose_train()
    container = OmegaConf.to_container(cfg, resolve=True)
    schema = OmegaConf.to_container(OmegaConf.structured(TrainConfig))
    assert set(container) == set(schema), "config.yaml adds or drops top-level keys against TrainConfig"
    for group in REGISTRIES:
        assert set(container[group]) == set(schema[group]), group


@pytest.mark.parametrize("group,option", ALL_OPTIONS, ids=[f"{g}={o}" for g, o in ALL_OPTIONS])
def test_every_option_composes(group, option):
    cfg = compose_train(f"{group}={option}", *OPTION_NEEDS.get((group, option), ()))
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    validate(cfg)  # every shipped option is within the declared ranges
    key, registry = REGISTRIES[group]
    assert cfg[group][key] in registry, f"conf/{group}/{option}.yaml: {key}={cfg[group][key]!r} is not a registry key"


@pytest.mark.parametrize("option", options("experiment"))
def test_every_experiment_composes_and_validates(option):
    cfg = compose_train(f"experiment={option}")
    validate(cfg)
    env_only = compose_train(f"env={option}")  # each experiment is named after the env option it trains on
    instances = lambda c: {k: v for k, v in c.env.items() if k != "num_envs"}  # noqa: E731  (a batch setting)
    assert instances(cfg) == instances(env_only)


def test_env_options_describe_instances_only():
    """An env option sets env.* and nothing else: the recipes are experiments."""
    base = OmegaConf.to_container(compose_train(), resolve=True)
    for option in options("env"):
        cfg = OmegaConf.to_container(compose_train(f"env={option}"), resolve=True)
        changed = sorted(k for k in cfg if cfg[k] != base[k])
        assert changed in ([], ["env"]), f"conf/env/{option}.yaml changes {changed}"


@pytest.mark.parametrize("group", sorted(REGISTRIES))
def test_group_options_map_one_to_one_onto_registry(group):
    key, registry = REGISTRIES[group]
    names = [compose_train(f"{group}={o}")[group][key] for o in options(group)]
    if group == "env":  # several env options may share a kind, but every kind has one
        assert set(names) == set(registry), f"env kinds {sorted(set(names))} vs ENV_KINDS {sorted(registry)}"
    else:
        assert sorted(names) == sorted(registry), f"conf/{group}/ names {sorted(names)} vs registry {sorted(registry)}"


@pytest.mark.parametrize(
    "group,option",
    [
        pytest.param(g, o, id=f"{g}={o}")
        for g, o in ALL_OPTIONS
        if g in ("env", "algo", "heuristic", "model", "exploration", "target_update", "replay")
    ],
)
def test_every_option_builds(group, option):
    """The composed option is accepted by its builder (env, actor, exploration, loss, target updater, replay)."""
    needs = OPTION_NEEDS.get((group, option), ())
    cfg = compose_train(f"{group}={option}", "replay.memory_capacity=256", "replay.batch_size=32", *needs)
    env = B.make_env(cfg, num_envs=2, device=torch.device("cpu"))
    td = env.reset()
    learner = get_algo(cfg).build(env)
    td = env.step(learner.policy(td))
    action_key = env.action_keys[0]
    assert td[action_key].shape == env.full_action_spec[action_key].shape
    learner.extend(td)
    assert len(learner.replay) == 2


#: What conf/replay_ratio_4.yaml sets, against the defaults (config.yaml and the group defaults).
RATIO_4 = {"frames_per_batch": 1024, "env.num_envs": 64, "updates_per_batch": 16, "replay.batch_size": 256,
           "target_update.interval": 100, "exploration.annealing_frames": 100_000}


def test_defaults_draw_one_replayed_transition_per_frame():
    cfg = compose_train()
    assert cfg.updates_per_batch * cfg.replay.batch_size == cfg.frames_per_batch
    assert all(OmegaConf.select(cfg, k) != v for k, v in RATIO_4.items())


@pytest.mark.parametrize("choice", ["experiment=seed_4", "experiment=random_10x10", "experiment=movingai",
                                    "algo=qmix", "experiment=random_10x10 algo=vdn"])
def test_options_measured_with_replay_ratio_4_carry_it_and_the_command_line_still_wins(choice):
    cfg = compose_train(*choice.split())
    assert {k: OmegaConf.select(cfg, k) for k in RATIO_4} == RATIO_4
    cfg = compose_train(*choice.split(), "updates_per_batch=3", "env.num_envs=32")
    assert (cfg.updates_per_batch, cfg.env.num_envs) == (3, 32)


@pytest.mark.parametrize("option", ["csv", "tensorboard"])
def test_loggers_build(option, tmp_path):
    if option == "tensorboard":
        pytest.importorskip("tensorboard")
    logger = B.make_logger(compose_train(f"logger={option}"), tmp_path)
    logger.log_scalar("train/loss", 1.0, step=1)
    assert (tmp_path / "logs").is_dir()


@pytest.mark.parametrize(
    "group,builder",
    [
        ("env", lambda cfg: B.make_source(cfg.env)),
        ("algo", lambda cfg: B.make_env(cfg, num_envs=1)),
        ("exploration", lambda cfg: get_algo(cfg).make_exploration(B.make_env(cfg, num_envs=1))),
        ("target_update", lambda cfg: algorithms.make_target_updater(cfg, None)),
        ("replay", lambda cfg: samplers.make_replay(cfg.replay, torch.device("cpu"))),
        ("logger", lambda cfg: B.make_logger(cfg, "/nonexistent")),
        ("collector", lambda cfg: B.make_collector(cfg, None, None, 1, torch.device("cpu"))),
        ("model", lambda cfg: get_algo(cfg).make_actor(B.make_env(cfg, num_envs=1))),
        ("heuristic", lambda cfg: B.make_env(cfg, num_envs=1)),
    ],
)
def test_unknown_registry_name_is_a_clear_error(group, builder):
    key = REGISTRIES[group][0]
    cfg = compose_train(f"{group}.{key}=nope")
    with pytest.raises(ValueError, match="nope"):
        builder(cfg)


@pytest.mark.parametrize(
    "override",
    ["foo=1", "env.foo=1", "model.width=3", "total_frames=abc", "lr=fast", "model.hidden=abc", "double_dqn=maybe",
     "env=nope", "heuristic=nope"],
)
def test_unknown_key_or_wrong_type_is_an_error(override):
    with pytest.raises(Exception) as info:
        compose_train(override)
    key, value = override.split("=")
    message = f"{info.value} {info.value.__cause__}"
    assert (value if value == "nope" else key) in message


def test_group_yaml_is_typed_by_the_schema(tmp_path):
    """A group option with an unknown key or a wrong type fails to compose (the schema types every group)."""
    (tmp_path / "env").mkdir()
    (tmp_path / "env" / "badkey.yaml").write_text("kind: seed\nfoo: 1\n")
    (tmp_path / "env" / "badtype.yaml").write_text("kind: seed\nnum_agents: two\n")
    search = f"hydra.searchpath=[file://{tmp_path}]"
    assert compose_train(search, "env=seed_2").env.kind == "seed"
    for option in ("badkey", "badtype"):
        with pytest.raises(Exception, match=option):
            compose_train(search, f"env={option}")


def test_joblib_launcher_composes():
    cfg = compose_train("hydra/launcher=joblib_local", return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"
    assert launcher.n_jobs >= 1


def test_check_overrides_ignores_hydra_settings_but_checks_the_rest(capsys):
    """``hydra.run.dir=…`` must not switch the pre-check off (it did: any ``hydra.`` override skipped it)."""
    cfg = cli.check_overrides("config", ["hydra.run.dir=/tmp/x", "hydra/launcher=joblib_local", "seed=3"])
    assert cfg.seed == 3
    with pytest.raises(SystemExit) as info:
        cli.check_overrides("config", ["hydra.run.dir=/tmp/x", "foo=1"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "foo" in err
    assert cli.check_overrides("config", ["--multirun", "seed=0,1"]) is None


def test_clean_errors_turns_value_error_into_one_line(capsys):
    @cli.clean_errors
    def task(cfg):
        raise ValueError(f"bad {cfg}")

    with pytest.raises(SystemExit) as info:
        task("thing")
    assert info.value.code == 2
    assert capsys.readouterr().err == "error: bad thing\n"
