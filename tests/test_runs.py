"""``runs.load_run``: the one way a trained run is read back (config, env factory, actor)."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import ExplorationType, set_exploration_type

from conftest import compose_train
from mapf_torchrl.runs import load_per_agent_runs, load_run


def test_load_run_unpacks_to_config_env_factory_and_the_trained_actor(trained_run):
    cfg, make_env, actor = load_run(trained_run.run_dir)
    assert cfg.env.kind == "random" and cfg.observation.name == "distance" and cfg.model.name == "cnn"
    saved = torch.load(trained_run.run_dir / "checkpoint.pt", weights_only=True)["actor"]
    assert all(torch.equal(actor.state_dict()[k], v) for k, v in saved.items()), "the checkpoint's weights"
    env = make_env(num_envs=3)
    assert env.batch_size == (3,) and env.observation == "distance" and env.num_agents == cfg.env.num_agents
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = actor(env.reset())
    assert td["action"].shape == (3,)


def test_load_run_refuses_an_env_its_network_cannot_play(trained_run, tmp_path):
    run = load_run(trained_run.run_dir)
    three = compose_train("env=seed_3").env
    with pytest.raises(ValueError, match="trained with 2 agents"):
        run.make_env(env=three)
    with pytest.raises(ValueError, match="no such run directory"):
        load_run(tmp_path / "nowhere")


def test_load_per_agent_runs_refuses_a_joint_run(trained_run):
    with pytest.raises(ValueError, match="is algo=dqn: only per-agent runs play another agent count"):
        load_per_agent_runs([trained_run.run_dir])
