"""CBS plans replayed through MAPFEnv: the env's rules, costs and termination agree with classic MAPF."""

from __future__ import annotations

import functools

import pytest
import torch
from torchrl.envs.utils import step_mdp

from mapf_torchrl.planners import Plan, solve_optimal
from mapf_torchrl.envs import MAPFEnv
from mapf_torchrl.envs.grid import sample_random_instances
from mapf_torchrl.envs.instances import seed_instance
from mapf_torchrl.metrics import episode_metrics

SEED_SOC = {2: 19, 3: 30, 4: 40}


@functools.cache
def seed_case(n: int):
    inst = seed_instance(n)
    grid = inst.grid.astype(int)
    plan = solve_optimal(grid, inst.starts, inst.goals, time_limit=60.0)
    assert plan.status == "optimal" and plan.sum_of_costs == SEED_SOC[n]
    return grid, inst.starts.tolist(), inst.goals.tolist(), plan


def random_cases():
    """20 random 10x10 instances (density 0.15-0.3, 2-4 agents) from a seeded generator."""
    gen = torch.Generator().manual_seed(1234)
    cases = []
    for n, density in [(2, 0.15), (3, 0.2), (4, 0.25), (4, 0.3), (3, 0.3)]:
        blocked, starts, goals = sample_random_instances(4, 10, 10, n, density, gen)
        for b, s, g in zip(blocked, starts, goals):
            cases.append((b.to(torch.int64).numpy(), s.tolist(), g.tolist()))
    return cases


RANDOM = random_cases()


@functools.cache
def random_case(index: int):
    grid, starts, goals = RANDOM[index]
    plan = solve_optimal(grid, starts, goals, time_limit=20.0)
    assert plan.status == "optimal", plan.reason
    return grid, starts, goals, plan


def position_at(plan: Plan, t: int) -> list[list[int]]:
    return [list(p[min(t, len(p) - 1)]) for p in plan.paths]


def replay(grid, starts, goals, plan: Plan, batch_size=()):
    """Step the plan's joint actions through a MAPFEnv, checking every step; returns the final ``next`` td."""
    env = MAPFEnv(grid, starts, goals, batch_size=batch_size, max_steps=64)
    joint = plan.joint_actions()
    T = plan.makespan
    assert joint.shape == (T,)
    td = env.reset()
    assert not td["terminated"].any()
    final = None
    for t in range(T):
        td["action"] = joint[t].expand(batch_size).clone()
        td = env.step(td)
        nxt = td["next"]
        assert not nxt["collided"].any(), f"cancelled move at step {t + 1}"
        assert (nxt["collisions"] == 0).all()
        assert (nxt["step_count"] == t + 1).all()
        expected = torch.tensor(position_at(plan, t + 1)).expand(*batch_size, -1, -1)
        assert torch.equal(nxt["positions"], expected), f"env left the plan at step {t + 1}"
        last = t == T - 1
        assert bool(nxt["terminated"].all()) == last and bool(nxt["terminated"].any()) == last
        assert bool(nxt["done"].all()) == last
        assert not nxt["truncated"].any()
        final = nxt
        td = step_mdp(td)
    return final


def check_final(final, plan: Plan):
    assert final["at_goal"].all()
    assert torch.equal(final["positions"], final["goals"])
    m = episode_metrics(final)
    assert (final["arrival_step"].sum(-1) == plan.sum_of_costs).all()
    assert (m["sum_of_costs"] == plan.sum_of_costs).all()
    assert (m["makespan"] == plan.makespan).all()
    assert m["success"].all()
    assert (m["collisions"] == 0).all()
    assert (m["episode_length"] == plan.makespan).all()
    costs = torch.tensor([len(p) - 1 for p in plan.paths])  # each agent's own cost, too
    arrival = final["arrival_step"].reshape(-1, len(costs))
    assert torch.equal(arrival, costs.expand_as(arrival))


@pytest.mark.parametrize("batch_size", [(), (4,)])
@pytest.mark.parametrize("n", [2, 3, 4])
def test_seed_plans_replay(n, batch_size):
    grid, starts, goals, plan = seed_case(n)
    check_final(replay(grid, starts, goals, plan, batch_size), plan)


@pytest.mark.parametrize("index", range(len(RANDOM)))
def test_random_plans_replay(index):
    grid, starts, goals, plan = random_case(index)
    check_final(replay(grid, starts, goals, plan), plan)


@pytest.mark.parametrize("index", [0, 9, 19])
def test_random_plans_replay_batched(index):
    grid, starts, goals, plan = random_case(index)
    check_final(replay(grid, starts, goals, plan, batch_size=(4,)), plan)


def test_random_instances_cover_the_requested_range():
    assert len(RANDOM) == 20
    assert {len(s) for _, s, _ in RANDOM} == {2, 3, 4}
    assert any(random_case(i)[3].sum_of_costs > _individual_soc(i) for i in range(len(RANDOM)))


def _individual_soc(index: int) -> int:
    grid, starts, goals = RANDOM[index]
    return sum(solve_optimal(grid, [s], [g]).sum_of_costs for s, g in zip(starts, goals))
