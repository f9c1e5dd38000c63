"""Tests of the gymnasium adapter MAPFGymEnv and its registration."""

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import mapf_torchrl.envs.gym_env  # noqa: F401  (registers the ids)
from mapf_torchrl.envs import MAPFEnv, RandomInstances, seed_instance
from mapf_torchrl.envs.gym_env import ENV_IDS, MAPFGymEnv


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_check_env_passes_without_warnings(render_mode):
    env = gymnasium.make("mapf_torchrl/MAPF-v0", render_mode=render_mode).unwrapped
    assert isinstance(env, MAPFGymEnv) and env.spec is not None  # a spec lets it test the render modes
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_make_registered_ids(env_id):
    env = gymnasium.make(env_id)
    n = ENV_IDS[env_id]["num_agents"]
    assert env.action_space == gymnasium.spaces.Discrete(5**n)
    assert env.observation_space.shape == (100,)
    assert env.observation_space.low.min() == 1 and env.observation_space.high.max() == 100 + n - 1
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert info["positions"].shape == (n, 2)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert set(info["reward_components"]) == {"collision", "arrival", "step", "heuristic"}
    assert np.isclose(reward, sum(v.sum() for v in info["reward_components"].values()))
    env.close()


def test_make_with_module_prefix():
    env = gymnasium.make("mapf_torchrl.envs.gym_env:mapf_torchrl/MAPF-v0", max_steps=5)
    assert env.unwrapped.mapf.max_steps == 5


@pytest.mark.parametrize("heuristic", ["none", "bfs"])
def test_same_trajectory_as_mapf_env(heuristic):
    inst = seed_instance(3)
    gym_env = MAPFGymEnv(num_agents=3, max_steps=30, heuristic=heuristic)
    ref = MAPFEnv(inst.grid, inst.starts, inst.goals, max_steps=30, heuristic=heuristic)
    obs, info = gym_env.reset(seed=7)
    ref.set_seed(7)
    td = ref.reset()
    np.testing.assert_array_equal(obs, td["observation"].numpy())
    actions = np.random.default_rng(0).integers(0, 125, size=30)
    for a in actions:
        obs, reward, terminated, truncated, info = gym_env.step(a)
        td["action"] = torch.tensor(int(a))
        nxt = ref.step(td)["next"]
        np.testing.assert_array_equal(obs, nxt["observation"].numpy())
        np.testing.assert_array_equal(info["positions"], nxt["positions"].numpy())
        np.testing.assert_array_equal(info["collided"], nxt["collided"].numpy())
        assert reward == pytest.approx(nxt["reward"].item())
        assert (terminated, truncated) == (nxt["terminated"].item(), nxt["truncated"].item())
        if terminated or truncated:
            break
        td = nxt
    assert truncated or terminated


def test_seeded_reset_is_reproducible_with_random_instances():
    def first_obs(seed):
        env = MAPFGymEnv(source=RandomInstances(8, 8, 2, 0.2, chunk=16))
        return env.reset(seed=seed)[0]

    np.testing.assert_array_equal(first_obs(3), first_obs(3))
    assert not np.array_equal(first_obs(3), first_obs(4))


def test_truncation_and_termination():
    stay = 5**2 - 1
    env = MAPFGymEnv(max_steps=3)
    env.reset(seed=0)
    flags = [env.step(stay)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]

    one = MAPFGymEnv([[0, 0, 0]], [(0, 0)], [(0, 1)])
    one.reset(seed=0)
    _, reward, terminated, truncated, info = one.step(2)  # right
    assert terminated and not truncated and info["at_goal"].all()
    assert reward == pytest.approx(100.0)  # arrival; no step cost on the arriving step


def test_render_and_errors():
    env = MAPFGymEnv(render_mode="rgb_array")
    with pytest.raises(RuntimeError):
        env.step(0)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (320, 320, 3) and frame.dtype == np.uint8
    assert MAPFGymEnv().render() is None
    with pytest.raises(ValueError):
        env.step(25)
    with pytest.raises(ValueError):
        MAPFGymEnv(render_mode="human")


def test_torchrl_gym_env_wraps_it():
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("mapf_torchrl/MAPF-v0", categorical_action_encoding=True)
    check_env_specs(env, seed=0)
    rollout = env.rollout(8)
    assert rollout["observation"].shape[-1] == 100
    assert rollout["action"].dtype == torch.long and int(rollout["action"].max()) < 25
    env.close()
