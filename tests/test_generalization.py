"""Generalization: goal-identifying observations, held-out instance streams, action masks, curriculum, models."""

from __future__ import annotations

import json

import pytest
import torch
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import check_env_specs

from conftest import compose_train, run_in_process, tiny
from mapf_torchrl import builders as B
from mapf_torchrl.algorithms import get_algo
from mapf_torchrl.envs import MAPFEnv
from mapf_torchrl.envs.dynamics import (decode_joint_action, framed_cells, framed_free_cells, joint_successors,
                                        resolve_moves, solo_successors)
from mapf_torchrl.envs.instances import RandomInstances, ScenarioInstances, instance_hash
from mapf_torchrl.envs.observations import BLOCKED_DISTANCE, DISTANCE_STEP
from mapf_torchrl.models import make_agent_qnet, make_qnet

MOVINGAI = B.DATA_DIR


def keys_of(source, count: int, seed: int) -> set[int]:
    blocked, starts, goals, _ = source.sample(count, torch.Generator().manual_seed(seed), "cpu")
    return set(instance_hash(blocked, starts, goals).tolist())


# ------------------------------------------------------------------------------------ held-out streams


@pytest.mark.parametrize("kind", ["random", "scenarios"])
def test_training_and_held_out_streams_never_share_an_instance(kind):
    # Small instance spaces, so that two unsplit streams overlap a lot: the split is what keeps them apart.
    def source(split):
        if kind == "random":
            return RandomInstances(5, 5, 1, 0.1, chunk=4000, split=split)
        scens = [MOVINGAI / f"empty-8-8-random-{i}.scen" for i in (1, 2)]
        return ScenarioInstances(MOVINGAI / "empty-8-8.map", scens, 2, split=split, chunk=4000)

    unsplit_a, unsplit_b = keys_of(source("all"), 4000, 0), keys_of(source("all"), 4000, 1)
    assert len(unsplit_a & unsplit_b) > 20, "the check below would be vacuous"
    train, held_out = keys_of(source("train"), 4000, 0), keys_of(source("eval"), 4000, 1)
    assert len(train) > 20 and len(held_out) > 20
    assert not train & held_out


def test_the_envs_of_a_training_run_draw_disjoint_instances():
    cfg = compose_train("experiment=random_10x10", "env.height=5", "env.width=5", "env.num_agents=1", "env.density=0.1")
    train = B.make_env(cfg, num_envs=2000, seed=0)
    held_out = B.make_env(cfg, num_envs=2000, seed=cfg.env.eval_seed, split="eval")

    def keys(env):
        td = env.reset()
        return set(instance_hash(td["grid"], td["positions"], td["goals"]).tolist())

    assert not keys(train) & keys(held_out)


def test_instance_streams_are_reproducible():
    def draw(seed):
        env = MAPFEnv.random(num_agents=3, batch_size=(16,), seed=seed, observation="distance")
        return env.reset(), env.reset()

    (a1, a2), (b1, b2), (c1, _) = draw(7), draw(7), draw(8)
    for key in ("grid", "positions", "goals", "observation"):
        assert torch.equal(a1[key], b1[key]) and torch.equal(a2[key], b2[key])
    assert not torch.equal(a1["positions"], a2["positions"]), "each reset draws new instances"
    assert not torch.equal(a1["positions"], c1["positions"])


def test_bad_split_is_rejected():
    with pytest.raises(ValueError, match="split"):
        RandomInstances(split="test")


# ------------------------------------------------------------------------------------ observations


@pytest.mark.parametrize("observation", ["seed", "channels", "distance"])
@pytest.mark.parametrize("action_mask", [False, True])
@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_observation_specs_pass_check_env_specs(observation, action_mask, batch_size):
    env = MAPFEnv.random(num_agents=2, batch_size=batch_size, seed=0, observation=observation,
                         action_mask=action_mask, heuristic="bfs")
    check_env_specs(env)


@pytest.mark.parametrize("observation", ["channels", "distance"])
def test_planes_identify_each_agent_and_its_goal(observation):
    n, H, W = 3, 10, 10
    env = MAPFEnv.random(num_agents=n, batch_size=(8,), seed=3, observation=observation)
    td = env.rollout(6, break_when_any_done=False)["next"]
    obs, pos, goals, grid = td["observation"], td["positions"], td["goals"], td["grid"]
    assert obs.shape == (8, 6, 1 + 2 * n, H, W)
    assert torch.equal(obs[:, :, 0].bool(), grid)
    for i in range(n):
        plane = obs[:, :, 1 + i].flatten(-2)
        assert torch.equal(plane.argmax(-1), pos[..., i, 0] * W + pos[..., i, 1]) and bool((plane.sum(-1) == 1).all())
        target = obs[:, :, 1 + n + i].flatten(-2)
        at_goal = target.gather(-1, (goals[..., i, 0] * W + goals[..., i, 1]).unsqueeze(-1)).squeeze(-1)
        if observation == "channels":
            assert bool((at_goal == 1).all()) and bool((target.sum(-1) == 1).all())
        else:  # the BFS field of agent i's goal: 0 on it, one DISTANCE_STEP per step, blocks read the cap
            assert bool((at_goal == 0).all())
            assert bool((target[grid.flatten(-2)] == BLOCKED_DISTANCE).all())
            free = target[~grid.flatten(-2)]
            assert bool((torch.remainder(free, DISTANCE_STEP) == 0).all())


def test_distance_planes_step_down_along_a_shortest_path():
    grid = [[0, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 0]]
    env = MAPFEnv(grid, [(0, 0)], [(2, 3)], observation="distance")
    field = env.reset()["observation"][2]
    expected = torch.tensor([[5, 4, 3, 2], [4, -1, -1, 1], [3, 2, 1, 0]], dtype=torch.float32) * DISTANCE_STEP
    expected[1, 1:3] = BLOCKED_DISTANCE
    assert torch.equal(field, expected)


# ------------------------------------------------------------------------------------ action masks


def test_action_mask_is_exactly_the_joint_actions_that_hit_no_block():
    env = MAPFEnv.random(num_agents=2, batch_size=(32,), seed=1, action_mask=True, density=0.3)
    td = env.rollout(5, break_when_any_done=False)["next"]
    mask = td["action_mask"].reshape(-1, 25)
    pos, grid = td["positions"].reshape(-1, 2, 2), td["grid"].reshape(-1, 10, 10)
    actions = decode_joint_action(torch.arange(25), 2)
    for a in range(25):
        # An agent alone on the grid: its move is cancelled only by blocks and the border.
        hits = torch.zeros(len(pos), dtype=torch.bool)
        for i in range(2):
            act = actions[a, i].expand(len(pos), 1)
            _, collided = resolve_moves(pos[:, i : i + 1], act, grid)
            hits |= collided[:, 0]
        assert torch.equal(mask[:, a], ~hits), a


def test_masked_exploration_and_greedy_choice_never_pick_a_masked_action():
    cfg = compose_train("experiment=random_10x10", "env.action_mask=true", "env.density=0.3")
    env = B.make_env(cfg, num_envs=256, seed=0)
    actor = get_algo(cfg).make_actor(env)
    explore = get_algo(cfg).make_exploration(env)  # eps starts at 1: every action random
    td = env.reset()
    with torch.no_grad():
        random_td = explore(actor(td.clone()))
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            greedy_td = actor(td.clone())
    for out in (random_td, greedy_td):
        assert bool(td["action_mask"].gather(1, out["action"].unsqueeze(-1)).all())
    assert not bool(td["action_mask"].all()), "the masks must exclude something for this test to mean anything"


# ------------------------------------------------------------------------------------ curriculum


def test_curriculum_raises_the_density_linearly():
    cfg = compose_train("experiment=random_10x10", "env.curriculum_frames=1000", "env.curriculum_density=0.05")
    env = B.make_env(cfg, num_envs=2, seed=0)
    seen = []
    for frames in (0, 500, 1000, 5000):
        B.set_curriculum(cfg, env, frames)
        seen.append(env.source.density)
    assert seen == pytest.approx([0.05, 0.10, 0.15, 0.15])


# ------------------------------------------------------------------------------------ models


def test_window_readout_is_the_planes_around_each_agent():
    env = MAPFEnv.random(num_agents=2, batch_size=(4,), seed=0, observation="distance")
    td = env.reset()
    net = make_qnet("cnn", (5, 10, 10), 2, 25, radius=1)
    feats = net.encoding(td["observation"]).reshape(4, 2, 5, 3, 3)
    for b in range(4):
        for i in range(2):
            r, c = td["positions"][b, i].tolist()  # random maps are walled: the window stays on the grid
            assert torch.equal(feats[b, i], td["observation"][b, :, r - 1 : r + 2, c - 1 : c + 2])


def test_cnn_weights_do_not_depend_on_the_grid_size():
    net = make_qnet("cnn", (5, 10, 10), 2, 25, channels=[8])
    small = MAPFEnv.random(8, 8, num_agents=2, batch_size=(3,), seed=0, observation="distance").reset()
    assert net(small["observation"]).shape == (3, 25)


def test_branching_head_adds_each_agents_advantage_to_every_joint_action_with_its_move():
    torch.manual_seed(0)
    net = make_qnet("cnn", (7, 6, 6), 3, 125, dueling=False, branching=True)
    obs = MAPFEnv.random(6, 6, num_agents=3, batch_size=(2,), seed=0, observation="distance").reset()["observation"]
    advantages = lambda o: net.branches(net.encoding.patches(o))  # noqa: E731
    per_agent = advantages(obs)  # (2, 3, 5)
    table = decode_joint_action(torch.arange(125), 3)
    expected = net.head(net.mlp(net.encoding(obs))) + sum(per_agent[:, i, table[:, i]] for i in range(3))
    torch.testing.assert_close(net(obs), expected)
    # One network for all agents, on agent-centric windows: swapping two agents swaps their advantages.
    swapped = obs[:, [0, 2, 1, 3, 5, 4, 6]]
    torch.testing.assert_close(advantages(swapped), per_agent[:, [1, 0, 2]])
    with pytest.raises(ValueError, match="not the 5\\*\\*3 joint actions"):
        make_qnet("cnn", (7, 6, 6), 3, 5, branching=True)
    with pytest.raises(ValueError, match="model=cnn"):
        make_qnet("mlp", (7, 6, 6), 3, 125, observation="distance", branching=True)


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_distance_prior_is_the_shortest_path_policys_value(action_mode):
    env = MAPFEnv.random(num_agents=3, batch_size=(6,), seed=0, observation="distance", action_mode=action_mode,
                         density=0.2)
    td = env.reset()
    # The agents' BFS steps to go after each action (the planes cap them), from the env's own fields:
    # each agent's own moves for the agent-centric net, the joint outcome for the joint one.
    cap = BLOCKED_DISTANCE / DISTANCE_STEP
    here, free = framed_cells(td["positions"], env.width), framed_free_cells(td["grid"])
    if action_mode == "factored":
        cells = solo_successors(here, free, env.width).transpose(1, 2)
        net = make_agent_qnet("cnn", (5, 10, 10), 3, distance_prior=0.3)
        prior = net.prior(td["agents", "observation"])
        expected = -0.3 * env.goal_distances(cells).clamp(max=cap).transpose(1, 2)  # (6, 3, 5)
    else:
        cells = joint_successors(here, free, env.width, decode_joint_action(torch.arange(125), 3))
        net = make_qnet("cnn", (7, 10, 10), 3, 125, distance_prior=0.3)
        prior = net.prior(td["observation"])
        expected = -0.3 * env.goal_distances(cells).clamp(max=cap).sum(-1)  # (6, 125)
    torch.testing.assert_close(prior, expected)
    torch.testing.assert_close(net(td["observation"] if action_mode == "joint" else td["agents", "observation"]),
                               net.net(td["observation"] if action_mode == "joint" else td["agents", "observation"])
                               + prior)
    with pytest.raises(ValueError, match="distance_prior must be >= 0"):
        make_qnet("cnn", (7, 10, 10), 3, 125, distance_prior=-1.0)


def test_plane_models_reject_the_seed_encoding():
    with pytest.raises(ValueError, match="observation=channels or observation=distance"):
        make_qnet("cnn", (100,), 2, 25)


# ------------------------------------------------------------------------------------ smoke runs


@pytest.mark.parametrize(
    "args",
    [
        ("experiment=random_10x10", "observation=channels", "model=mlp"),
        ("experiment=random_10x10", "env.action_mask=true", "model.channels=[8]"),
        ("experiment=random_10x10", "env.curriculum_frames=1024", "env.curriculum_density=0.0"),
        ("experiment=movingai", "env.num_agents=3"),
        ("experiment=random_10x10", "model.branching=true"),
        ("experiment=random_10x10", "algo=iql", "model.distance_prior=0.2"),
    ],
    ids=["channels_mlp", "action_mask_conv", "curriculum", "movingai_random_agents", "branching", "distance_prior"],
)
def test_training_smoke_runs(args, tmp_path):
    run_dir = tmp_path / "run"
    proc = run_in_process("train", *args, *tiny("gif=false"), f"hydra.run.dir={run_dir}", cwd=tmp_path)
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["frames"] == 2048 and 0.0 <= result["success_rate"] <= 1.0
    assert "done:" in proc.stdout


def test_curriculum_needs_random_instances(tmp_path):
    proc = run_in_process("train", "env=seed_2", "env.curriculum_frames=100", *tiny(), cwd=tmp_path, check=False)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert proc.returncode != 0 and len(errors) == 1 and "curriculum" in errors[0]
