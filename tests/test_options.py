"""Every option a user can pick trains: each Hydra group option through one collected batch and one update,
and n_steps, prioritized replay, the multisync collector and time_limit_s through a short in-process train;
the ε of both exploration schedules follows its formula."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.data import TensorDictReplayBuffer

from conftest import OPTION_NEEDS, compose_train, tiny
from mapf_torchrl import builders as B
from mapf_torchrl.cli import CONFIG_DIR
from mapf_torchrl.algorithms import get_algo
from mapf_torchrl.train import train

CPU = torch.device("cpu")
#: One batch of 4 envs x 8 steps and one update of 16 transitions.
SMALL = ("device=cpu", "env.num_envs=4", "frames_per_batch=32", "updates_per_batch=1",
         "replay.memory_capacity=64", "replay.batch_size=16", "init_random_frames=0")
GROUPS = sorted(p.name for p in Path(CONFIG_DIR).iterdir() if p.is_dir() and p.name != "hydra")
OPTIONS = [(g, p.stem) for g in GROUPS for p in sorted((Path(CONFIG_DIR) / g).glob("*.yaml"))]


def one_update(cfg, run_dir: Path) -> None:
    """What one iteration of the training loop does: collect a batch, extend the buffer, one update, log."""
    env = B.make_env(cfg, device=CPU)
    learner = get_algo(cfg).build(env)
    collector = B.make_collector(cfg, lambda: B.make_train_env(cfg, env), learner.policy, cfg.frames_per_batch, CPU)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.numel() == cfg.frames_per_batch
    learner.extend(batch)
    learner.explore.step(batch.numel(), episodes=int(batch["next", "done"].sum()))
    before = [p.detach().clone() for p in learner.actor.parameters()]
    loss = learner.update()
    assert torch.isfinite(loss)
    assert any(not torch.equal(a, b) for a, b in zip(before, learner.actor.parameters())), "the update moved the actor"
    logger = B.make_logger(cfg, run_dir)
    logger.log_scalar("train/loss", float(loss), step=cfg.frames_per_batch)


@pytest.mark.parametrize("group,option", OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_group_option_collects_and_updates(group, option, tmp_path):
    if (group, option) == ("logger", "wandb"):
        pytest.importorskip("wandb")
    if (group, option) == ("collector", "multisync"):
        pytest.skip("test_multisync_collector_trains runs it through train()")
    one_update(compose_train(f"{group}={option}", *OPTION_NEEDS.get((group, option), ()), *SMALL), tmp_path)


def short_train(tmp_path: Path, *overrides: str) -> dict:
    """An in-process training on tiny_4x4 (512-frame batches of 64 envs) with ``overrides``; its eval.json."""
    cfg = compose_train("env=tiny_4x4", *tiny("total_frames=1024", "gif=false", "updates_per_batch=2",
                                              *overrides))
    train(cfg, tmp_path)
    return json.loads((tmp_path / "eval.json").read_text())


@pytest.mark.parametrize("overrides", [("n_steps=3",), ("replay=prioritized", "replay.memory_capacity=4096",
                                                        "replay.batch_size=64")], ids=["n_steps=3", "prioritized"])
def test_training_options_run_their_updates(tmp_path, overrides):
    result = short_train(tmp_path, *overrides)
    assert (result["frames"], result["updates"]) == (1024, 4)
    assert 0.0 <= result["success_rate"] <= 1.0 and result["optimal_sum_of_costs"] == 12.0


def test_n_steps_stores_n_step_returns(tmp_path, monkeypatch):
    """With ``n_steps=3`` the buffer holds MultiStep's discounted 3-step rewards and bootstraps 3 steps ahead."""
    stored = []
    extend = TensorDictReplayBuffer.extend
    monkeypatch.setattr(TensorDictReplayBuffer, "extend",
                        lambda self, td: stored.append(td.clone()) or extend(self, td))
    short_train(tmp_path, "n_steps=3", "total_frames=512", "updates_per_batch=0")
    (td,) = stored
    steps = td["steps_to_next_obs"].squeeze(-1)
    assert steps.max() == 3 and steps.min() >= 1, "3 steps ahead, fewer where the episode ends first"


def test_prioritized_replay_updates_the_priorities_it_samples_by(tmp_path):
    cfg = compose_train("env=tiny_4x4", "replay=prioritized", *SMALL, "replay.memory_capacity=64")
    env = B.make_env(cfg, device=CPU)
    learner = get_algo(cfg).build(env)
    td = env.rollout(16, learner.policy).reshape(-1)
    learner.extend(td)
    sampler = learner.replay.sampler
    before = torch.tensor([sampler._sum_tree[i] for i in range(len(learner.replay))])
    learner.update()
    after = torch.tensor([sampler._sum_tree[i] for i in range(len(learner.replay))])
    assert (after != before).any(), "the sampled transitions got their TD errors as priorities"


def test_multisync_collector_trains(tmp_path):
    result = short_train(tmp_path, "collector=multisync", "collector.num_workers=2", "total_frames=512")
    assert (result["frames"], result["updates"]) == (512, 2)


def test_time_limit_stops_after_the_first_batch_then_evaluates_and_saves(tmp_path):
    # Any first batch takes longer than a microsecond (0 is refused: null means no limit).
    result = short_train(tmp_path, "time_limit_s=0.000001", "total_frames=100000")
    assert (result["frames"], result["updates"]) == (512, 2)
    assert [p["frames"] for p in result["curve"]] == [512], "evaluated once, at the stop"
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert ckpt["counters"]["frames"] == 512


# --------------------------------------------------------------------------------------------- ε schedules


def exploration(name: str, *overrides: str):
    cfg = compose_train("env=tiny_4x4", f"exploration={name}", *overrides)
    return cfg.exploration, get_algo(cfg).make_exploration(B.make_env(cfg, num_envs=1, device=CPU))


def f32(x: float) -> float:
    return float(torch.tensor(x, dtype=torch.float32))


def test_linear_epsilon_after_k_frames_is_the_formula():
    c, module = exploration("linear", "exploration.annealing_frames=1000", "exploration.eps_end=0.1")
    k = 0
    for frames in (0, 1, 250, 249, 300, 199, 1, 1000, 7):  # irregular steps, past the end of the annealing
        module.step(frames)
        k += frames
        expected = c.eps_init + min(1.0, k / c.annealing_frames) * (c.eps_end - c.eps_init)
        assert float(module.eps) == f32(expected), f"after {k} frames"
    assert float(module.eps) == f32(c.eps_end)


def test_staircase_epsilon_after_k_episodes_is_the_formula():
    c, module = exploration("staircase", "exploration.every_episodes=10", "exploration.eps_end=0.25")
    k = 0
    for episodes in (0, 9, 1, 5, 14, 0, 31, 100):
        module.step(frames=512, episodes=episodes)
        k += episodes
        expected = max(c.eps_end, c.eps_init - 0.1 * (k // c.every_episodes))
        assert float(module.eps) == f32(expected), f"after {k} episodes"
    assert float(module.eps) == f32(c.eps_end)


def test_logged_epsilon_of_the_trained_run_is_the_linear_formula(trained_run):
    cfg = OmegaConf.load(trained_run.run_dir / "config.yaml")
    c = cfg.exploration
    rows = [line.split(",")[:2] for line in
            (trained_run.run_dir / "logs/metrics/scalars/train/epsilon.csv").read_text().splitlines() if line]
    assert [int(float(s)) for s, _ in rows] == [512, 1024, 1536, 2048]
    for step, value in rows:
        k = int(float(step))
        assert float(value) == f32(c.eps_init + min(1.0, k / c.annealing_frames) * (c.eps_end - c.eps_init))


def test_a_curriculum_draws_its_first_instances_at_its_initial_density(tmp_path, monkeypatch):
    from mapf_torchrl.envs.instances import RandomInstances

    densities, draw = [], RandomInstances._draw
    monkeypatch.setattr(RandomInstances, "_draw", lambda self, *a: densities.append(self.density) or draw(self, *a))
    cfg = compose_train("env.kind=random", "env.height=5", "env.width=5", "env.density=0.2",
                        "env.curriculum_frames=100000", "env.curriculum_density=0.0",
                        *tiny("total_frames=512", "gif=false", "updates_per_batch=0"))
    train(cfg, tmp_path)
    assert densities[0] == 0.0, "the training env's first chunk is drawn at env.curriculum_density"
