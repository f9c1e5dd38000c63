"""The PIBT shield: never a cancelled move under either rule, first choices kept when they are fine, the module."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential

from mapf_torchrl.envs import MAPFEnv
from mapf_torchrl.envs.dynamics import COLLISION_RULES, action_deltas, framed_cells, framed_free_cells
from mapf_torchrl.envs.dynamics import framed_valid_moves, resolve_moves
from mapf_torchrl.shield import PIBTShield, default_priorities, pibt_actions, preference_order


@st.composite
def instances(draw):
    """A batch of ``B`` instances on one ``H×W`` grid size with ``n`` agents, and Q-values with frequent ties."""
    H, W, B = draw(st.integers(1, 6)), draw(st.integers(2, 6)), draw(st.integers(1, 3))
    free_cells = draw(st.integers(1, H * W))
    n = draw(st.integers(1, min(free_cells, 8)))
    blocked, positions = [], []
    for _ in range(B):
        cells = draw(st.permutations(range(H * W)))
        grid = torch.ones(H * W, dtype=torch.bool)
        grid[list(cells[:free_cells])] = False
        blocked.append(grid.reshape(H, W))
        positions.append([(c // W, c % W) for c in cells[:n]])
    q = draw(st.lists(st.integers(-2, 2), min_size=B * n * 5, max_size=B * n * 5))
    priorities = draw(st.lists(st.integers(0, 3), min_size=B * n, max_size=B * n))
    return (torch.tensor(q, dtype=torch.float32).reshape(B, n, 5), torch.tensor(positions).reshape(B, n, 2),
            torch.stack(blocked), torch.tensor(priorities, dtype=torch.float32).reshape(B, n))


@settings(max_examples=300, deadline=None)
@given(instances(), st.booleans())
def test_pibt_never_collides_and_keeps_conflict_free_first_choices(instance, use_priorities):
    q, positions, blocked, priorities = instance
    actions = pibt_actions(q, positions, blocked, priorities if use_priorities else None)
    intended = positions + action_deltas()[actions]
    for rule in COLLISION_RULES:
        moved, collided = resolve_moves(positions, actions, blocked, rule)
        assert not collided.any()
        assert torch.equal(moved, intended)
    W = blocked.shape[-1]
    valid = framed_valid_moves(framed_cells(positions, W), framed_free_cells(blocked), W)
    first = preference_order(q, valid)[..., 0]
    assert torch.equal(first, q.masked_fill(~valid, -torch.inf).argmax(-1))
    _, first_collided = resolve_moves(positions, first, blocked, "classic")
    fine = ~first_collided.any(-1)
    assert torch.equal(actions[fine], first[fine])


def test_rotation_and_following_kept_swap_resolved():
    blocked = torch.zeros(1, 2, 2, dtype=torch.bool)
    positions = torch.tensor([[[0, 0], [0, 1], [1, 1], [1, 0]]])
    q = torch.full((1, 4, 5), -1.0)
    for i, a in enumerate([2, 1, 3, 0]):  # right, down, left, up: a 4-cycle the rules allow
        q[0, i, a] = 1.0
    assert pibt_actions(q, positions, blocked).tolist() == [[2, 1, 3, 0]]
    corridor = torch.zeros(1, 1, 3, dtype=torch.bool)
    q = torch.zeros(1, 2, 5)
    q[0, 0, 2] = q[0, 1, 3] = 1.0  # a head-on swap: the lower-priority agent gives way
    actions = pibt_actions(q, torch.tensor([[[0, 0], [0, 1]]]), corridor)
    assert actions.tolist() == [[2, 2]]  # agent 1 is pushed right by agent 0


def test_default_priorities_far_first_and_rotating_ties():
    distance = torch.tensor([[3.0, 3.0, 5.0, 0.0]])
    order = lambda step: default_priorities(distance, step).argsort(-1, descending=True).tolist()  # noqa: E731
    assert order(0)[0][0] == 2 and order(0)[0][-1] == 3
    assert {order(t)[0][1] for t in range(4)} == {0, 1}


@pytest.mark.parametrize("collisions", COLLISION_RULES)
def test_shielded_random_policy_never_collides_in_the_env(collisions):
    env = MAPFEnv.random(8, 8, 12, density=0.2, batch_size=(3,), action_mode="factored", observation="fov",
                         action_mask=True, collisions=collisions, max_steps=30, seed=0)
    g = torch.Generator().manual_seed(0)

    def random_q(td):
        td.set(("agents", "action_value"), torch.rand(*td["agents"].batch_size, 5, generator=g))
        return td

    policy = TensorDictSequential(random_q, PIBTShield())
    data = env.rollout(30, policy, break_when_any_done=False)
    assert not data["next", "collided"].any()
    assert data["next", "collisions"].sum() == 0


def test_shield_without_per_agent_q_values_is_refused():
    td = TensorDict({"action_value": torch.zeros(2, 25), "positions": torch.zeros(2, 2, 2, dtype=torch.long),
                     "grid": torch.zeros(2, 3, 3, dtype=torch.bool)}, batch_size=[2])
    with pytest.raises(ValueError, match="per-agent Q-values"):
        PIBTShield()(td)


def test_evaluate_with_the_shield_never_collides_and_reports_apart():
    """The independent rule collides on random maps; shielded by PIBT it never does, on the same instances."""
    from mapf_torchrl.evaluation import evaluate
    from mapf_torchrl.policies import ShortestPathPolicy

    env = MAPFEnv.random(num_agents=6, batch_size=(16,), seed=3, action_mode="factored", observation="distance",
                         max_steps=32)
    rule = ShortestPathPolicy(env, joint=False)
    pure, _ = evaluate(rule, env, 16, seed=5, keep_rollout=False)
    shielded, _ = evaluate(rule, env, 16, seed=5, keep_rollout=False, shield="pibt")
    assert pure["collisions_per_episode"] > 0
    assert shielded["collisions_per_episode"] == 0
    with pytest.raises(ValueError, match="pick one"):
        evaluate(rule, env, 1, loop_break=True, shield="pibt")
