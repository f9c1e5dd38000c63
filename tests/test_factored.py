"""The factored action mode and the per-agent algorithms (iql, vdn, qmix) against the joint DQN."""

from __future__ import annotations

import json

import pytest
import torch
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import check_env_specs
from torchrl.modules.models.multiagent import QMixer, VDNMixer

from conftest import compose_train, run_in_process, tiny
from mapf_torchrl import builders as B
from mapf_torchrl.algorithms import get_algo, make_target_updater
from mapf_torchrl.envs import MAPFEnv, encode_joint_action, seed_instance

FACTORED_ALGOS = ("iql", "vdn", "qmix")


def random_envs(num_agents=3, batch=8, seed=0, **kwargs):
    common = dict(batch_size=(batch,), observation="distance", heuristic="bfs", seed=seed, max_steps=12, **kwargs)
    return (MAPFEnv.random(10, 10, num_agents, **common),
            MAPFEnv.random(10, 10, num_agents, action_mode="factored", **common))


# --------------------------------------------------------------------------------------------- the env


@pytest.mark.parametrize("batch_size", [(), (3,)])
@pytest.mark.parametrize("observation", ["channels", "distance"])
def test_factored_env_specs(batch_size, observation):
    inst = seed_instance(3)
    env = MAPFEnv(inst.grid, inst.starts, inst.goals, batch_size=batch_size, observation=observation,
                  action_mode="factored", action_mask=True, heuristic="bfs", seed=0)
    check_env_specs(env, seed=0)
    B_, n = tuple(batch_size), 3
    assert env.action_keys == [("agents", "action")]
    assert env.full_action_spec["agents", "action"].shape == (*B_, n)
    assert env.full_action_spec["agents", "action"].space.n == 5
    assert set(env.reward_keys) == {"reward", ("agents", "reward")}
    td = env.rollout(3)
    assert td["agents", "observation"].shape == (3, *B_, n, 5, 10, 10)
    assert td["agents", "action_mask"].shape == (3, *B_, n, 5)
    assert td["next", "agents", "reward"].shape == (3, *B_, n, 1)
    assert td["next", "reward"].shape == (3, *B_, 1) and td["next", "done"].shape == (3, *B_, 1)
    torch.testing.assert_close(td["next", "agents", "reward"].sum(-2), td["next", "reward"])


def test_factored_mode_has_no_joint_action_limit():
    with pytest.raises(ValueError, match="factored"):
        MAPFEnv.random(16, 16, 8, observation="distance")
    env = MAPFEnv.random(16, 16, 16, batch_size=(2,), observation="distance", action_mode="factored", seed=0)
    check_env_specs(env, seed=0)


def test_factored_mode_needs_planes_and_a_known_mode():
    inst = seed_instance(2)
    with pytest.raises(ValueError, match="observation=channels or observation=distance"):
        MAPFEnv(inst.grid, inst.starts, inst.goals, observation="seed", action_mode="factored")
    with pytest.raises(ValueError, match="action_mode"):
        MAPFEnv(inst.grid, inst.starts, inst.goals, action_mode="both")
    env = MAPFEnv(inst.grid, inst.starts, inst.goals, observation="distance", action_mode="factored")
    td = env.reset()
    td["agents", "action"] = torch.tensor([0, 5])
    with pytest.raises(ValueError, match=r"per-agent action 5 outside \[0, 5\)"):
        env.step(td)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_and_factored_modes_move_identically(seed):
    """The same per-agent actions (joint: their encoded id) give the same states, rewards and resets."""
    joint, factored = random_envs(seed=seed)
    tj, tf = joint.reset(), factored.reset()
    gen = torch.Generator().manual_seed(seed)
    for _ in range(40):  # several episodes of 12 steps: partial resets included
        actions = torch.randint(0, 5, (8, 3), generator=gen)
        tj["action"], tf["agents", "action"] = encode_joint_action(actions), actions
        tj, nj = joint.step_and_maybe_reset(tj)
        tf, nf = factored.step_and_maybe_reset(tf)
        for key in ("positions", "goals", "at_goal", "collided", "arrival_step", "collisions", "reward", "done",
                    "terminated", "observation", "grid"):
            assert torch.equal(tj["next", key], tf["next", key]), key
            assert torch.equal(nj[key], nf[key]) if key in nj.keys() else True, key
        torch.testing.assert_close(tf["next", "agents", "reward"].sum(-2), tf["next", "reward"])
        tj, tf = nj, nf


def test_agent_centric_planes_come_from_the_joint_planes():
    _, env = random_envs(num_agents=4, batch=5, seed=3)
    td = env.reset()
    joint, agents, n = td["observation"], td["agents", "observation"], 4
    for i in range(n):
        others = [j for j in range(n) if j != i]
        torch.testing.assert_close(agents[:, i, 0], joint[:, 0])  # blocks
        torch.testing.assert_close(agents[:, i, 1], joint[:, 1 + i])  # own position
        torch.testing.assert_close(agents[:, i, 2], joint[:, 1 + n + i])  # own distance field
        torch.testing.assert_close(agents[:, i, 3], joint[:, [1 + j for j in others]].sum(1))  # others' positions
        goals = torch.zeros(5, 10, 10)
        for j in others:
            goals[torch.arange(5), td["goals"][:, j, 0], td["goals"][:, j, 1]] = 1.0
        torch.testing.assert_close(agents[:, i, 4], goals)  # others' goals


def test_global_state_is_positions_goals_and_distances_to_go():
    """The mixer's ``state``: per agent (row, col, goal row, goal col) / (H − 1, W − 1) and BFS distance / (H + W)."""
    _, env = random_envs(num_agents=3, batch=4, seed=5)
    td = env.rollout(6, break_when_any_done=False)
    assert env.observation_spec["state"].shape == (4, 3, 5)
    for step in (td, td["next"]):
        state, pos, goals = step["state"], step["positions"].float(), step["goals"].float()
        torch.testing.assert_close(state[..., :2], pos / 9)
        torch.testing.assert_close(state[..., 2:4], goals / 9)
        on_goal = (step["positions"] == step["goals"]).all(-1)
        assert torch.equal(state[..., 4] == 0, on_goal)  # distance 0 exactly on the goal
        # the BFS distance is never below the Manhattan distance, and 0.2 per step here
        assert bool((state[..., 4] * 20 + 1e-4 >= (pos - goals).abs().sum(-1)).all())
    moved = (td["next", "positions"] != td["positions"]).any(-1)
    step_change = (td["next", "state"][..., 4] - td["state"][..., 4]).abs() * 20
    torch.testing.assert_close(step_change[moved], torch.ones_like(step_change[moved]))  # one move = one BFS step
    assert bool((step_change[~moved] == 0).all())


# --------------------------------------------------------------------------------------------- mixers and losses


@pytest.mark.parametrize("n", [2, 5])
def test_mixers_shapes_and_gradients(n):
    q = torch.randn(4, n, 1, requires_grad=True)
    state = torch.randn(4, 3, 6, 6)
    vdn = VDNMixer(n_agents=n, device=None)
    torch.testing.assert_close(vdn(q), q.sum(-2))
    qmix = QMixer(state_shape=(3, 6, 6), mixing_embed_dim=8, n_agents=n, device="cpu")
    out = qmix(q, state)
    assert out.shape == (4, 1)
    out.sum().backward()
    assert (q.grad >= 0).all(), "QMIX is monotonic in every agent's Q"
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in qmix.parameters())


def _tiny_batch(cfg, env, steps=6):
    learner = get_algo(cfg).build(env)
    td = env.rollout(steps, learner.policy, break_when_any_done=False)
    return learner.actor, td.select(*learner.replay_keys).reshape(-1)


@pytest.mark.parametrize("algo", FACTORED_ALGOS)
def test_per_agent_losses_reach_every_parameter(algo):
    cfg = compose_train(f"algo={algo}", "env=seed_3")
    env = B.make_env(cfg, num_envs=2, device=torch.device("cpu"))
    actor, batch = _tiny_batch(cfg, env)
    loss = get_algo(cfg).make_loss(actor, env)
    value = loss(batch)["loss"]
    assert value.shape == () and torch.isfinite(value)
    assert batch["td_error"].shape == (len(batch), 1), "one replay priority per transition"
    value.backward()
    trainable = [(k, p) for k, p in loss.named_parameters() if p.requires_grad]
    assert trainable and all(p.grad is not None and torch.isfinite(p.grad).all() for _, p in trainable)
    mixer_params = [k for k, _ in trainable if "mixer" in k]
    assert bool(mixer_params) == (algo == "qmix"), mixer_params
    targets = [k for k, _ in loss.named_buffers() if k.startswith("target_")]
    assert targets, "a target network for the target updater"
    make_target_updater(cfg, loss).step()


def test_iql_learns_from_each_agents_own_reward():
    cfg = compose_train("algo=iql", "env=seed_2", "double_dqn=false", "gamma=0.0")
    env = B.make_env(cfg, num_envs=2, device=torch.device("cpu"))
    actor, batch = _tiny_batch(cfg, env)
    loss = get_algo(cfg).make_loss(actor, env)
    loss(batch)
    with torch.no_grad():
        chosen = actor(batch.clone())["agents", "action_value"].gather(-1, batch["agents", "action"].unsqueeze(-1))
    # gamma = 0: the target of agent i is its own reward r_i, so the priority is max_i (Q_i - r_i)².
    expected = (chosen - batch["next", "agents", "reward"]).pow(2).amax(-2)
    torch.testing.assert_close(batch["td_error"], expected)


# --------------------------------------------------------------------------------------------- actor and exploration


def test_shared_network_serves_any_number_of_agents():
    nets = {}
    for n in (2, 4):
        cfg = compose_train("algo=vdn", f"env=seed_{n}")
        env = B.make_env(cfg, num_envs=3, device=torch.device("cpu"))
        nets[n] = get_algo(cfg).make_actor(env)
        td = nets[n](env.reset())
        assert td["agents", "action_value"].shape == (3, n, 5) and td["agents", "action"].shape == (3, n)
    assert [p.shape for p in nets[2].parameters()] == [p.shape for p in nets[4].parameters()]
    nets[2].load_state_dict(nets[4].state_dict())
    cfg = compose_train("algo=vdn", "env=seed_4", "model.agent_id=true")
    with_ids = get_algo(cfg).make_actor(B.make_env(cfg, num_envs=1, device=torch.device("cpu")))
    assert sum(p.numel() for p in with_ids.parameters()) == sum(p.numel() for p in nets[4].parameters()) + 4 * 256


def test_exploration_is_per_agent():
    cfg = compose_train("algo=vdn", "env=seed_4", "exploration.eps_init=1.0", "env.action_mask=true")
    env = B.make_env(cfg, num_envs=64, device=torch.device("cpu"))
    actor = get_algo(cfg).make_actor(env)
    explore = get_algo(cfg).make_exploration(env)
    torch.manual_seed(0)
    td = explore(actor(env.reset()))
    actions, valid = td["agents", "action"], td["agents", "action_mask"]
    assert actions.shape == (64, 4)
    assert valid.gather(-1, actions.unsqueeze(-1)).all(), "random actions respect the per-agent mask"
    assert len({tuple(a.tolist()) for a in actions}) > 32, "agents draw independently"
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = explore(actor(env.reset()))
    assert torch.equal(greedy["agents", "action"], greedy["agents", "action_value"].argmax(-1))


@pytest.mark.parametrize(
    "overrides,needle",
    [(["algo=dqn", "model.agent_id=true"], "agent_id"),
     (["algo=vdn", "observation=seed"], "observation=distance"),
     (["algo=iql", "model.branching=true"], "branching"),
     (["algo.name=nope"], "nope")],
)
def test_incompatible_algo_settings_are_one_clear_error(overrides, needle):
    cfg = compose_train(*overrides)
    with pytest.raises(ValueError, match=needle):
        B.make_env(cfg, num_envs=1)


# --------------------------------------------------------------------------------------------- command line


@pytest.mark.parametrize("algo", ("dqn", *FACTORED_ALGOS))
def test_train_smoke_per_algo(algo, tmp_path):
    run_dir = tmp_path / "run"
    run_in_process("train", f"algo={algo}", "env=tiny_4x4", *tiny("gif=true"), f"hydra.run.dir={run_dir}", cwd=tmp_path)
    for name in ("eval.json", "learning_curve.png", "rollout.gif", "checkpoint.pt"):
        assert (run_dir / name).is_file(), name
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["algo"] == algo and result["frames"] == 2048 and 0.0 <= result["success_rate"] <= 1.0
    if algo == "vdn":  # the shared per-agent network, trained on 2 agents on 6x6, evaluated on 3 agents on 10x10
        proc = run_in_process("evaluate", f"run_dir={run_dir}", "env=seed_3", "episodes=2", "gif=false", cwd=tmp_path)
        assert proc.stdout.strip().splitlines()[-1].startswith("evaluated 2 episodes")
