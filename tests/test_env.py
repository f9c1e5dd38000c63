"""MAPFEnv checked from outside: specs, observation encoding, actions, rewards, done flags, resets, seeding, errors."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase
from torchrl.envs.utils import check_env_specs, step_mdp

from mapf_torchrl.checkpoint import episode_state, set_episode_state
from mapf_torchrl.envs import (
    HEURISTICS,
    MAPFEnv,
    RandomInstances,
    RewardConfig,
    encode_joint_action,
    seed_instance,
)

UP, DOWN, RIGHT, LEFT, STAY = range(5)
DATA = "mapf_torchrl/data/movingai"


def seed_env(n=2, **kwargs) -> MAPFEnv:
    inst = seed_instance(n)
    return MAPFEnv(inst.grid.astype(int), inst.starts, inst.goals, **kwargs)


def random_env(batch_size=(4,), seed=0, num_agents=2, density=0.15, chunk=64, **kwargs) -> MAPFEnv:
    source = RandomInstances(10, 10, num_agents, density, chunk=chunk)
    return MAPFEnv(source=source, batch_size=batch_size, seed=seed, **kwargs)


def joint(*actions) -> torch.Tensor:
    return encode_joint_action(torch.tensor(actions))


def step(env, td, action):
    """Step with ``action`` and return (full stepped td, the next root td)."""
    td = td.clone()
    td["action"] = torch.as_tensor(action).reshape(env.batch_size)
    out = env.step(td)
    return out, step_mdp(out)


def random_policy(env, seed=0):
    g = torch.Generator().manual_seed(seed)
    k = env.action_spec.space.n

    def policy(td):
        return td.set("action", torch.randint(k, env.batch_size, generator=g))

    return policy


def assert_td_equal(a, b, keys=None):
    keys = keys or sorted(a.keys(True, True), key=str)
    for key in keys:
        assert torch.equal(a.get(key), b.get(key)), key


# --------------------------------------------------------------------------- specs


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_check_env_specs_explicit(batch_size):
    env = seed_env(2, batch_size=batch_size, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td.batch_size == torch.Size(batch_size)
    assert td["observation"].shape == (*batch_size, 100) and td["observation"].dtype == torch.float32
    assert td["positions"].shape == (*batch_size, 2, 2) and td["positions"].dtype == torch.long
    assert td["goals"].shape == (*batch_size, 2, 2) and td["goals"].dtype == torch.long
    assert td["at_goal"].shape == (*batch_size, 2) and td["at_goal"].dtype == torch.bool
    assert td["collided"].shape == (*batch_size, 2) and td["collided"].dtype == torch.bool
    assert td["step_count"].shape == (*batch_size, 1)
    for k in ("collision", "arrival", "step", "heuristic"):
        assert td["reward_components", k].shape == (*batch_size, 2)
    for k in ("done", "terminated", "truncated"):
        assert td[k].shape == (*batch_size, 1) and td[k].dtype == torch.bool
    assert env.action_spec.space.n == 25


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_check_env_specs_random_source(batch_size):
    check_env_specs(random_env(batch_size=batch_size), seed=0)
    check_env_specs(random_env(batch_size=batch_size, num_agents=3, density=0.3), seed=1)


def test_check_env_specs_random_constructor():
    # MAPFEnv.random uses the default (large) generation chunk: one env only, on a small grid.
    env = MAPFEnv.random(height=6, width=7, num_agents=3, batch_size=(2,), seed=1)
    check_env_specs(env, seed=1)
    assert env.reset()["observation"].shape == (2, 42)


@pytest.mark.parametrize("heuristic", sorted(HEURISTICS))
def test_check_env_specs_each_heuristic(heuristic):
    check_env_specs(seed_env(2, batch_size=(4,), heuristic=heuristic, seed=0), seed=0)
    check_env_specs(random_env(batch_size=(), heuristic=heuristic), seed=0)


def test_check_env_specs_movingai():
    env = MAPFEnv.movingai(
        f"{DATA}/empty-8-8.map", [f"{DATA}/empty-8-8-random-{k}.scen" for k in (1, 2, 3)], 3, batch_size=(4,), seed=0
    )
    check_env_specs(env, seed=0)


# --------------------------------------------------------------------------- observation encoding

#   col:  0  1  2  3
GRID = [
    [0, 0, 1, 0],  # row 0
    [0, 1, 0, 0],  # row 1
    [0, 0, 0, 0],  # row 2
]
STARTS = [(0, 0), (2, 3), (1, 2)]
GOALS = [(2, 0), (2, 3), (0, 0)]  # agent 1 starts on its goal; agent 2's goal is under agent 0


def test_seed_encoding_exact():
    env = MAPFEnv(GRID, STARTS, GOALS)
    td = env.reset()
    expected = torch.tensor(
        [
            [100, 1, 2, 1],
            [1, 2, 102, 1],
            [5, 1, 1, 101],  # agent 1 on its goal shows as the agent
        ],
        dtype=torch.float32,
    ).flatten()
    assert td["observation"].dtype == torch.float32
    assert torch.equal(td["observation"], expected)
    assert td["at_goal"].tolist() == [False, True, False]
    assert td["positions"].tolist() == [list(s) for s in STARTS]
    assert td["goals"].tolist() == [list(g) for g in GOALS]
    # Agent 0 moves down: its old cell shows agent 2's goal again, its new cell shows agent 0.
    out, _ = step(env, td, joint(DOWN, STAY, STAY))
    expected2 = torch.tensor([[5, 1, 2, 1], [100, 2, 102, 1], [5, 1, 1, 101]], dtype=torch.float32).flatten()
    assert torch.equal(out["next", "observation"], expected2)
    # Stepping does not touch the input observation.
    assert torch.equal(out["observation"], expected)


def test_seed_encoding_batched_and_on_seed_map():
    env = seed_env(4, batch_size=(3,))
    td = env.reset()
    inst = seed_instance(4)
    obs = td["observation"].view(3, 10, 10)
    for b in range(3):
        o = obs[b]
        grid = torch.as_tensor(inst.grid)
        assert bool((o[grid] == 2).all())
        for i, (r, c) in enumerate(inst.starts.tolist()):
            assert o[r, c] == 100 + i
        for r, c in inst.goals.tolist():
            assert o[r, c] == 5
        assert int((o == 1).sum()) == int((~grid).sum()) - 8


# --------------------------------------------------------------------------- actions


@pytest.mark.parametrize(
    "action,expected", [(UP, (0, 1)), (DOWN, (2, 1)), (RIGHT, (1, 2)), (LEFT, (1, 0)), (STAY, (1, 1))]
)
def test_action_table(action, expected):
    env = MAPFEnv([[0] * 3] * 3, [(1, 1)], [(0, 0)])
    out, _ = step(env, env.reset(), action)
    assert tuple(out["next", "positions"][0].tolist()) == expected
    assert out["next", "collided"].tolist() == [False]


def test_joint_action_id_agent_zero_least_significant():
    env = MAPFEnv([[0] * 3] * 3, [(1, 1), (0, 0)], [(2, 2), (0, 2)])
    out, _ = step(env, env.reset(), UP + 5 * RIGHT)  # agent 0 up, agent 1 right
    assert out["next", "positions"].tolist() == [[1, 1], [0, 0]]  # vertex conflict over (0, 1)
    assert out["next", "collided"].tolist() == [True, True]
    out, _ = step(env, env.reset(), DOWN + 5 * RIGHT)
    assert out["next", "positions"].tolist() == [[2, 1], [0, 1]]
    out, _ = step(env, env.reset(), RIGHT + 5 * DOWN)
    assert out["next", "positions"].tolist() == [[1, 2], [1, 0]]


def test_action_spec_is_one_categorical_over_joint_actions():
    env = seed_env(3, batch_size=(2,))
    assert env.action_spec.space.n == 125
    assert env.action_spec.shape == (2,)
    assert env.action_spec.dtype == torch.long


# --------------------------------------------------------------------------- rewards and done flags


@pytest.mark.parametrize("heuristic", sorted(HEURISTICS))
def test_reward_is_sum_of_components_on_random_rollouts(heuristic):
    env = random_env(batch_size=(4,), heuristic=heuristic, max_steps=20, seed=3)
    rollout = env.rollout(60, random_policy(env, 3), break_when_any_done=False)
    nxt = rollout["next"]
    comps = nxt["reward_components"]
    total = sum(comps[k] for k in ("collision", "arrival", "step", "heuristic")).sum(-1, keepdim=True)
    torch.testing.assert_close(nxt["reward"], total)
    # The seed's three terms: exactly one applies per agent, or none when resting on the goal.
    collided, at_goal, was_at_goal = nxt["collided"], nxt["at_goal"], rollout["at_goal"]
    entered, left = at_goal & ~was_at_goal, was_at_goal & ~at_goal
    assert torch.equal(comps["collision"], collided.float() * -5.0)
    assert torch.equal(comps["arrival"], entered.float() * 100.0 - left.float() * (100.0 / env.gamma))
    assert torch.equal(comps["step"], (~collided & ~at_goal).float() * -0.5)
    assert not bool((collided & (entered | left)).any())
    if heuristic == "none":
        assert not bool(comps["heuristic"].any())
    # Done flags.
    terminated = at_goal.all(-1, keepdim=True)
    assert torch.equal(nxt["terminated"], terminated)
    assert torch.equal(nxt["truncated"], (nxt["step_count"] >= 20) & ~terminated)
    assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])
    assert int(nxt["step_count"].max()) <= 20
    assert bool(nxt["truncated"].any())


def test_terminated_iff_all_agents_at_goal_scripted():
    env = MAPFEnv([[0, 0, 0, 0]], [(0, 0), (0, 3)], [(0, 1), (0, 2)], max_steps=10)
    td = env.reset()
    out, td = step(env, td, joint(RIGHT, STAY))  # only agent 0 arrives
    assert out["next", "at_goal"].tolist() == [True, False]
    assert not out["next", "terminated"].item() and not out["next", "done"].item()
    out, td = step(env, td, joint(STAY, LEFT))  # both on their goals
    assert out["next", "terminated"].item() and out["next", "done"].item()
    assert not out["next", "truncated"].item()


def test_terminated_on_last_step_is_not_truncated():
    env = MAPFEnv([[0, 0]], [(0, 0)], [(0, 1)], max_steps=1)
    out, _ = step(env, env.reset(), RIGHT)
    assert out["next", "terminated"].item() and not out["next", "truncated"].item()


def test_truncated_at_max_steps():
    env = seed_env(2, batch_size=(2,), max_steps=3)
    td = env.reset()
    for t in range(1, 4):
        out, td = step(env, td, torch.full((2,), joint(STAY, STAY).item()))
        assert out["next", "step_count"].tolist() == [[t], [t]]
        assert out["next", "truncated"].tolist() == [[t == 3]] * 2
        assert out["next", "done"].tolist() == [[t == 3]] * 2
        assert not bool(out["next", "terminated"].any())


def test_arrival_cannot_be_farmed_by_leaving_and_returning():
    gamma = 0.95
    env = MAPFEnv([[0, 0, 0, 0]], [(0, 0), (0, 3)], [(0, 1), (0, 2)], max_steps=20, gamma=gamma)
    td = env.reset()
    leave = -100.0 / gamma
    script = [
        # (joint action, agent-0 components (collision, arrival, step), team reward)
        (joint(RIGHT, STAY), (0.0, 100.0, 0.0), 99.5),  # arrives: +100
        (joint(STAY, STAY), (0.0, 0.0, 0.0), -0.5),  # rests on the goal: nothing
        (joint(LEFT, STAY), (0.0, leave, -0.5), leave - 1.0),  # leaves: -100 / gamma
        (joint(RIGHT, STAY), (0.0, 100.0, 0.0), 99.5),  # returns: paid again
        (joint(UP, STAY), (-5.0, 0.0, 0.0), -5.5),  # cancelled move on the goal: collision only
        (joint(RIGHT, STAY), (0.0, leave, -0.5), leave - 1.0),  # leaves to (0,2)
        (joint(LEFT, STAY), (0.0, 100.0, 0.0), 99.5),  # back
    ]
    arrivals = []
    for action, (col, arr, stp), reward in script:
        out, td = step(env, td, action)
        comps = out["next", "reward_components"]
        assert (comps["collision"][0].item(), comps["arrival"][0].item(), comps["step"][0].item()) == \
            pytest.approx((col, arr, stp))
        # Agent 1 never moves and is never on its goal: -0.5 per step.
        assert (comps["collision"][1].item(), comps["arrival"][1].item(), comps["step"][1].item()) == (0, 0, -0.5)
        assert out["next", "reward"].item() == pytest.approx(reward)
        assert out["next", "reached"].tolist() == [True, False]
        arrivals.append(comps["arrival"][0].item())
    # Discounted, an arrival followed by a departure is worth nothing, and a departure followed by
    # a return costs: no on-off cycle pays, so the bonus is earned once however often it returns.
    assert 100.0 + gamma * leave == pytest.approx(0.0)
    assert leave + gamma * 100.0 < 0.0
    discounted = sum(r * gamma**t for t, r in enumerate(arrivals))
    assert discounted < 100.0
    # A fresh episode pays the arrival again.
    out, _ = step(env, env.reset(), joint(RIGHT, STAY))
    assert out["next", "reward_components", "arrival"].tolist() == [100.0, 0.0]


def test_agent_starting_on_its_goal_is_not_paid_arrival():
    env = MAPFEnv([[0, 0, 0]], [(0, 0), (0, 1)], [(0, 0), (0, 2)])
    td = env.reset()
    assert td["reached"].tolist() == [True, False]
    out, _ = step(env, td, joint(STAY, STAY))
    assert out["next", "reward_components", "arrival"].tolist() == [0.0, 0.0]
    assert out["next", "reward_components", "step"].tolist() == [0.0, -0.5]


def test_custom_reward_config():
    env = MAPFEnv([[0, 0, 0]], [(0, 0), (0, 2)], [(0, 1), (0, 0)], rewards=RewardConfig(-1.0, 10.0, -0.25))
    out, _ = step(env, env.reset(), joint(RIGHT, STAY))
    comps = out["next", "reward_components"]
    assert comps["arrival"].tolist() == [10.0, 0.0] and comps["step"].tolist() == [0.0, -0.25]
    out, _ = step(env, env.reset(), joint(UP, STAY))
    assert out["next", "reward_components", "collision"].tolist() == [-1.0, 0.0]


# --------------------------------------------------------------------------- heuristics

# A wall between the agent and its goal: Manhattan says 2, BFS says 4.
WALL_GRID = [[0, 1, 0], [0, 0, 0]]


def heuristic_after(heuristic, grid, start, goal, action, **kwargs):
    env = MAPFEnv(grid, [start], [goal], heuristic=heuristic, **kwargs)
    out, _ = step(env, env.reset(), action)
    return out["next", "reward_components", "heuristic"][0].item(), out


def test_manhattan_one_step_closer_is_plus_one():
    assert heuristic_after("manhattan", [[0] * 4], (0, 0), (0, 3), RIGHT)[0] == pytest.approx(1.0)
    assert heuristic_after("manhattan", [[0] * 4], (0, 1), (0, 3), LEFT)[0] == pytest.approx(-1.0)
    assert heuristic_after("manhattan", [[0] * 4], (0, 1), (0, 3), STAY)[0] == 0.0
    assert heuristic_after("manhattan", [[0] * 4], (0, 0), (0, 3), LEFT)[0] == 0.0  # cancelled move


def test_heuristic_weight_scales_shaping():
    value, _ = heuristic_after("manhattan", [[0] * 4], (0, 0), (0, 3), RIGHT, heuristic_weight=2.5)
    assert value == pytest.approx(2.5)


def test_inverse_formula():
    # d = 3 -> d' = 2: 1/3 - 1/4.
    value, _ = heuristic_after("inverse", [[0] * 4], (0, 0), (0, 3), RIGHT)
    assert value == pytest.approx(1 / 3 - 1 / 4)
    # 1 -> 0: +0.5; grows as the agent approaches.
    value, _ = heuristic_after("inverse", [[0] * 4], (0, 2), (0, 3), RIGHT)
    assert value == pytest.approx(0.5)
    # Around the wall it uses Manhattan: d = 2 -> d' = 3.
    value, _ = heuristic_after("inverse", WALL_GRID, (0, 0), (0, 2), DOWN)
    assert value == pytest.approx(1 / 4 - 1 / 3)


def test_bfs_differs_from_manhattan_around_a_wall():
    man, _ = heuristic_after("manhattan", WALL_GRID, (0, 0), (0, 2), DOWN)
    bfs, out = heuristic_after("bfs", WALL_GRID, (0, 0), (0, 2), DOWN)
    assert out["next", "positions"].tolist() == [[1, 0]]
    assert man == pytest.approx(-1.0)  # Manhattan 2 -> 3
    assert bfs == pytest.approx(1.0)  # BFS 4 -> 3
    # On open ground they agree.
    assert heuristic_after("bfs", [[0] * 4], (0, 0), (0, 3), RIGHT)[0] == pytest.approx(1.0)


def test_potential_is_d_minus_gamma_d_prime():
    value, _ = heuristic_after("potential", WALL_GRID, (0, 0), (0, 2), DOWN, gamma=0.9)
    assert value == pytest.approx(4 - 0.9 * 3)  # BFS distances 4 -> 3
    value, _ = heuristic_after("potential", WALL_GRID, (0, 0), (0, 2), STAY, gamma=0.9)
    assert value == pytest.approx(4 * (1 - 0.9))
    value, _ = heuristic_after("potential", [[0] * 3], (0, 1), (0, 2), RIGHT, gamma=0.5)
    assert value == pytest.approx(1.0)


def test_heuristic_is_added_to_team_reward():
    _, out = heuristic_after("manhattan", [[0] * 4], (0, 0), (0, 3), RIGHT)
    assert out["next", "reward"].item() == pytest.approx(-0.5 + 1.0)


# --------------------------------------------------------------------------- batching, resets and seeding


def test_batched_and_unbatched_agree_on_explicit_instance():
    batched = seed_env(2, batch_size=(4,), max_steps=15, heuristic="potential", seed=0)
    single = seed_env(2, max_steps=15, heuristic="potential", seed=0)
    g = torch.Generator().manual_seed(0)
    actions = torch.randint(25, (12, 4), generator=g)
    td_b = batched.reset()
    tds = [single.reset() for _ in range(4)]
    for t in range(12):
        out_b, td_b = step(batched, td_b, actions[t])
        for b in range(4):
            out_s, tds[b] = step(single, tds[b], actions[t, b])
            assert_td_equal(out_s, out_b[b])


def test_batched_and_unbatched_agree_on_random_source():
    batched = random_env(batch_size=(1,), seed=5, max_steps=8, heuristic="bfs")
    single = random_env(batch_size=(), seed=5, max_steps=8, heuristic="bfs")
    td_b, td_s = batched.reset(), single.reset()
    assert_td_equal(td_s, td_b[0])
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        a = torch.randint(25, (1,), generator=g)
        out_b, td_b = batched.step_and_maybe_reset(td_b.set("action", a))
        out_s, td_s = single.step_and_maybe_reset(td_s.set("action", a[0]))
        assert_td_equal(out_s, out_b[0])
        assert_td_equal(td_s, td_b[0])


def test_partial_reset_touches_only_masked_entries():
    env, twin = random_env(batch_size=(4,), seed=11), random_env(batch_size=(4,), seed=11)
    td, td_twin = env.reset(), twin.reset()
    g = torch.Generator().manual_seed(2)
    for _ in range(3):
        a = torch.randint(25, (4,), generator=g)
        _, td = step(env, td, a)
        _, td_twin = step(twin, td_twin, a)
    grid_before = env.grid.clone()
    mask = torch.tensor([True, False, True, False])
    request = td.clone()
    request["_reset"] = mask.unsqueeze(-1)
    out = env.reset(request)
    keys = sorted(td.keys(True, True), key=str)
    for key in keys:
        assert torch.equal(out.get(key)[~mask], td.get(key)[~mask]), key
    assert torch.equal(env.grid[~mask], grid_before[~mask])
    # Masked entries start a new episode on a new instance.
    assert out["step_count"][mask].eq(0).all()
    assert not bool(out["collided"][mask].any())
    assert out["reward_components", "collision"][mask].eq(0).all()
    for b in mask.nonzero().squeeze(-1).tolist():
        assert not torch.equal(env.grid[b], grid_before[b])
        obs = out["observation"][b].view(10, 10)
        assert bool((obs[env.grid[b]] == 2).all())
    # Unmasked elements then step exactly as in an env that was never reset.
    a = torch.randint(25, (4,), generator=g)
    nxt, _ = step(env, out.exclude("_reset"), a)
    nxt_twin, _ = step(twin, td_twin, a)
    assert_td_equal(nxt["next"][~mask], nxt_twin["next"][~mask])


def test_partial_reset_with_only_the_mask_keeps_instances_of_others():
    env = random_env(batch_size=(4,), seed=4)
    env.reset()
    grid_before = env.grid.clone()
    mask = torch.tensor([False, True, False, False])
    out = env.reset(TensorDict({"_reset": mask.unsqueeze(-1)}, batch_size=[4]))
    assert torch.equal(env.grid[~mask], grid_before[~mask])
    assert not torch.equal(env.grid[1], grid_before[1])
    assert out["step_count"][1].item() == 0


def test_step_and_maybe_reset_auto_resets_done_elements_only():
    env = MAPFEnv([[0, 0, 0]], [(0, 0)], [(0, 1)], batch_size=(2,), max_steps=5)
    td = env.reset()
    td["action"] = torch.tensor([RIGHT, STAY])  # element 0 reaches its goal, element 1 waits
    out, td = env.step_and_maybe_reset(td)
    assert out["next", "terminated"].tolist() == [[True], [False]]
    assert out["next", "positions"].tolist() == [[[0, 1]], [[0, 0]]]
    # The root td for the next step: element 0 reset, element 1 carries on.
    assert td["positions"].tolist() == [[[0, 0]], [[0, 0]]]
    assert td["step_count"].tolist() == [[0], [1]]
    assert td["done"].tolist() == [[False], [False]]
    assert td["reached"].tolist() == [[False], [False]]


class TorchRLMerge(MAPFEnv):
    """MAPFEnv with TorchRL's own partial-reset merge (a ``torch.where`` per key) instead of its override."""

    _reset_proc_data = EnvBase._reset_proc_data


@pytest.mark.parametrize("kwargs", [
    {},
    {"action_mask": True, "heuristic": "potential"},
    {"action_mode": "factored", "observation": "distance"},
    {"action_mode": "factored", "observation": "fov", "fov_radius": 2, "action_mask": True},
])
def test_auto_reset_without_the_merge_gives_torchrls_merge(kwargs):
    """The auto-reset writes the reset elements itself; every key ends as TorchRL's merge would have it."""
    ours, merged = (cls(source=RandomInstances(6, 6, 3, 0.2, chunk=16), batch_size=(6,), seed=3, max_steps=5,
                        **kwargs) for cls in (MAPFEnv, TorchRLMerge))
    td_ours, td_merged = ours.reset(), merged.reset()
    g, kept, partial = torch.Generator().manual_seed(0), [], 0
    for t in range(24):
        if t == 2:  # a partial reset by hand (the input's data kept) puts the episodes out of step
            mask = torch.tensor([True, False, True, False, False, True]).unsqueeze(-1)
            td_ours, td_merged = ours.reset(td_ours.set("_reset", mask)), merged.reset(td_merged.set("_reset", mask))
        action = torch.randint(5, (6, 3), generator=g) if ours.factored else torch.randint(5**3, (6,), generator=g)
        td_ours.set(ours.action_key, action), td_merged.set(merged.action_key, action.clone())
        out_ours, out_merged = ours.step(td_ours), merged.step(td_merged)
        kept.append((out_ours, out_ours.clone()))  # cloned before the reset
        td_ours, td_merged = ours.maybe_reset(step_mdp(out_ours)), merged.maybe_reset(step_mdp(out_merged))
        for a, b in ((out_ours, out_merged), (td_ours, td_merged)):
            assert set(a.keys(True, True)) == set(b.keys(True, True))
            assert_td_equal(a, b)
        partial += 0 < int(out_ours["next", "done"].sum()) < 6
    assert partial >= 4  # from then on the auto-resets are partial
    for handed_out, copy in kept:  # out of place: no later reset wrote into an earlier output
        assert_td_equal(handed_out, copy)


def test_partial_reset_after_a_resume_keeps_the_agents_batch():
    """A resumed env's last output comes back through set_episode_state, its nested batches flattened to (B,)."""
    env, twin = (MAPFEnv(source=RandomInstances(6, 6, 3, 0.2, chunk=16), batch_size=(4,), seed=1,
                         action_mode="factored", observation="distance") for _ in range(2))
    holder = SimpleNamespace(_carrier=env.reset())
    twin.reset()
    set_episode_state(episode_state(holder, env), holder, env)
    mask = TensorDict({"_reset": torch.tensor([True, False, False, True]).unsqueeze(-1)}, batch_size=[4])
    out, ref = env.reset(mask.clone()), twin.reset(mask.clone())
    assert out["agents"].batch_size == (4, 3) and out["reward_components"].batch_size == (4,)
    assert_td_equal(out, ref)


def test_rollout_with_auto_reset_cycles_episodes():
    env = seed_env(2, batch_size=(3,), max_steps=4)
    rollout = env.rollout(13, random_policy(env, 0), break_when_any_done=False)
    assert rollout.batch_size == (3, 13)
    for b in range(3):
        assert rollout["step_count"][b, :, 0].tolist() == [0, 1, 2, 3] * 3 + [0]
        assert rollout["next", "truncated"][b, :, 0].tolist() == [False, False, False, True] * 3 + [False]


def test_random_instances_differ_per_batch_element():
    env = random_env(batch_size=(4,), seed=0)
    td = env.reset()
    grids = env.grid
    for a in range(4):
        for b in range(a + 1, 4):
            assert not torch.equal(grids[a], grids[b])
            assert not torch.equal(td["positions"][a], td["positions"][b])


def test_random_instances_redrawn_on_reset():
    env = random_env(batch_size=(4,), seed=0)
    td1 = env.reset()
    g1 = env.grid.clone()
    td2 = env.reset()
    g2 = env.grid.clone()
    for b in range(4):
        assert not torch.equal(g1[b], g2[b])
    assert not torch.equal(td1["observation"], td2["observation"])
    # Unbatched too.
    env = random_env(batch_size=(), seed=0)
    obs = [env.reset()["observation"] for _ in range(3)]
    assert not torch.equal(obs[0], obs[1]) and not torch.equal(obs[1], obs[2])


def test_same_seed_same_instances_different_seed_different():
    def episodes(env, k=3):
        return [env.reset() for _ in range(k)]

    a = episodes(random_env(seed=21))
    b = episodes(random_env(seed=21))
    c = episodes(random_env(seed=22))
    for x, y in zip(a, b):
        assert_td_equal(x, y)
    assert not torch.equal(a[0]["observation"], c[0]["observation"])
    # set_seed reproduces the stream on the same env.
    env = MAPFEnv(source=RandomInstances(8, 8, 2, 0.2, chunk=16), batch_size=(2,))
    env.set_seed(9)
    first = episodes(env, 2)
    env.rollout(5, random_policy(env))
    env.set_seed(9)
    again = episodes(env, 2)
    for x, y in zip(first, again):
        assert_td_equal(x, y)


def test_random_source_observation_matches_grid_and_agents():
    env = random_env(batch_size=(8,), seed=1, num_agents=3, density=0.25)
    td = env.reset()
    obs = td["observation"].view(8, 10, 10)
    for b in range(8):
        grid = env.grid[b]
        assert bool(grid[0].all() and grid[-1].all() and grid[:, 0].all() and grid[:, -1].all())
        assert bool((obs[b][grid] == 2).all())
        for i, (r, c) in enumerate(td["positions"][b].tolist()):
            assert obs[b, r, c] == 100 + i
        for r, c in td["goals"][b].tolist():
            assert obs[b, r, c] == 5
        assert not bool(td["at_goal"][b].any())


# --------------------------------------------------------------------------- bad input

BAD_INSTANCES = [
    ([[0, 1]], [(0, 1)], [(0, 0)], r"agent 0 start \(0, 1\) is on a block"),
    ([[0, 1, 0]], [(0, 0)], [(0, 1)], r"agent 0 goal \(0, 1\) is on a block"),
    ([[0, 0]], [(1, 0)], [(0, 1)], r"agent 0 start \(1, 0\) is off the 1x2 grid"),
    ([[0, 0]], [(0, 0)], [(0, -1)], r"agent 0 goal \(0, -1\) is off the 1x2 grid"),
    ([[0, 0, 0]], [(0, 0), (0, 0)], [(0, 1), (0, 2)], r"duplicate starts: agents 0 and 1"),
    ([[0, 0, 0]], [(0, 0), (0, 1)], [(0, 2), (0, 2)], r"duplicate goals: agents 0 and 1"),
    ([[0, 1, 0]], [(0, 0)], [(0, 2)], r"agent 0: goal \(0, 2\) is unreachable from start \(0, 0\)"),
    ([[0, 0, 0]], [(0, 0), (0, 1)], [(0, 2)], r"len\(starts\)=2 but len\(goals\)=1"),
    ([[0, 1], [1, 0]], [(0, 0), (1, 1), (0, 1)], [(0, 0), (1, 1), (1, 0)], r"3 agents but only 2 free cells"),
    ([[0, 0], [0]], [(0, 0)], [(0, 1)], r"ragged"),
    ([0, 0, 0], [(0, 0)], [(0, 1)], r"2-D"),
    ([], [(0, 0)], [(0, 1)], r"non-empty 2-D"),
    ([[0, 2]], [(0, 0)], [(0, 1)], r"0 \(free\) or 1 \(block\)"),
    ([[0, 0]], [], [], r"starts must be a non-empty sequence"),
    ([[0, 0]], [(0, 0.5)], [(0, 1)], r"starts must be integer"),
    ([[0, 0]], [(0, 0, 0)], [(0, 1)], r"starts must be a non-empty sequence of \(row, col\) pairs"),
    ([[0, 0]], [(0, 1)], [(0, 1)], r"already solved"),
]


@pytest.mark.parametrize("grid,starts,goals,match", BAD_INSTANCES)
def test_bad_instance_raises_value_error(grid, starts, goals, match):
    with pytest.raises(ValueError, match=match):
        MAPFEnv(grid, starts, goals)


def test_unknown_heuristic():
    with pytest.raises(ValueError, match=r"unknown heuristic 'nope'.*manhattan"):
        MAPFEnv([[0, 0]], [(0, 0)], [(0, 1)], heuristic="nope")


def test_joint_action_space_over_limit():
    grid = [[0] * 8]
    starts = [(0, i) for i in range(7)]
    goals = [(0, i + 1) for i in range(7)]
    with pytest.raises(ValueError, match=r"5\*\*7 = 78125 .*max_joint_actions=15625"):
        MAPFEnv(grid, starts, goals)
    with pytest.raises(ValueError, match=r"5\*\*7"):
        MAPFEnv.random(height=6, width=6, num_agents=7)
    # Six agents (5**6) are allowed; the limit can be raised deliberately.
    assert MAPFEnv(grid, starts[:6], goals[:6]).action_spec.space.n == 5**6
    assert MAPFEnv(grid, starts, goals, max_joint_actions=5**7).action_spec.space.n == 5**7


@pytest.mark.parametrize("bad", [-1, 25, 10_000])
def test_action_id_out_of_range(bad):
    env = MAPFEnv([[0, 0, 0]], [(0, 0), (0, 2)], [(0, 2), (0, 0)], batch_size=(3,))
    td = env.reset()
    with pytest.raises(ValueError, match=rf"action id {bad} outside \[0, 5\*\*2\) = \[0, 25\)"):
        step(env, td, torch.tensor([0, bad, 4]))
    # The failed step changed nothing: a valid step still works from the same state.
    out, _ = step(env, td, torch.tensor([joint(RIGHT, STAY).item()] * 3))
    assert out["next", "positions"][:, 0].tolist() == [[0, 1]] * 3
    assert out["next", "step_count"].tolist() == [[1]] * 3


def test_action_id_out_of_range_unbatched():
    env = MAPFEnv([[0, 0]], [(0, 0)], [(0, 1)])
    with pytest.raises(ValueError, match=r"action id 5 outside"):
        step(env, env.reset(), 5)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(batch_size=(2, 2)), r"batch_size must be \(\) or \(B,\)"),
        (dict(max_steps=0), r"max_steps must be >= 1"),
    ],
)
def test_bad_env_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MAPFEnv([[0, 0]], [(0, 0)], [(0, 1)], **kwargs)


def test_instance_and_source_are_exclusive():
    with pytest.raises(ValueError, match="not both"):
        MAPFEnv([[0, 0]], [(0, 0)], [(0, 1)], source=RandomInstances())
    with pytest.raises(ValueError, match="pass grid, starts and goals"):
        MAPFEnv([[0, 0]], [(0, 0)])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(density=1.0), r"density must be in \[0, 1\)"),
        (dict(density=-0.1), r"density must be in \[0, 1\)"),
        (dict(height=2, width=5), r"height and width >= 3"),
        (dict(height=4, width=4, num_agents=3), r"3 agents need 6 distinct start and goal cells"),
        (dict(num_agents=0), r"num_agents must be a positive integer"),
    ],
)
def test_bad_random_source(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MAPFEnv.random(**kwargs)


def test_reset_does_not_rewrite_goals_of_earlier_outputs():
    env = MAPFEnv.random(num_agents=2, batch_size=(4,), seed=0)
    td = env.reset()
    kept = td["goals"].clone()
    env.reset()
    assert torch.equal(td["goals"], kept)
