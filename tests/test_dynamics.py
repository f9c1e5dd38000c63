"""The MAPF conflict rules of ``resolve_moves`` and of ``MAPFEnv.step``.

Scripted scenarios pin down every rule on tiny grids; Hypothesis properties
check the invariants (and agreement with an independent rule-by-rule
reference) over random grids, agents and joint actions.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from torchrl.envs.utils import step_mdp

from mapf_torchrl.envs import (
    ACTION_DELTAS,
    NUM_ACTIONS,
    MAPFEnv,
    decode_joint_action,
    encode_joint_action,
    num_joint_actions,
    resolve_moves,
)

UP, DOWN, RIGHT, LEFT, STAY = range(5)
SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def resolve(grid, positions, actions):
    """One unbatched step: grid rows of 0/1, positions [(r, c)], actions [a]; returns (positions, collided) lists."""
    blocked = torch.as_tensor(np.asarray(grid, dtype=bool)).unsqueeze(0)
    pos = torch.as_tensor(positions, dtype=torch.long).unsqueeze(0)
    act = torch.as_tensor(actions, dtype=torch.long).unsqueeze(0)
    new, collided = resolve_moves(pos, act, blocked)
    return [tuple(p) for p in new[0].tolist()], collided[0].tolist()


def reference_resolve(blocked, positions, actions):
    """The rules exactly as the spec states them, applied until nothing changes (pure Python)."""
    H, W = len(blocked), len(blocked[0])
    n = len(positions)
    pos = [tuple(p) for p in positions]
    moving = [a != STAY for a in actions]
    target = [(r + ACTION_DELTAS[a][0], c + ACTION_DELTAS[a][1]) for (r, c), a in zip(pos, actions)]
    cancelled = set()
    for i in range(n):  # into a block or off the grid
        r, c = target[i]
        if moving[i] and not (0 <= r < H and 0 <= c < W and not blocked[r][c]):
            cancelled.add(i)
    valid = [moving[i] and i not in cancelled for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if valid[i] and valid[j]:
                if target[i] == target[j]:  # vertex conflict
                    cancelled |= {i, j}
                if target[i] == pos[j] and target[j] == pos[i]:  # swap
                    cancelled |= {i, j}
    changed = True
    while changed:  # entering the cell of a stayer or of a cancelled agent, cascading
        changed = False
        for i in range(n):
            if not moving[i] or i in cancelled:
                continue
            for j in range(n):
                if j != i and target[i] == pos[j] and (not moving[j] or j in cancelled):
                    cancelled.add(i)
                    changed = True
                    break
    new = [pos[i] if (not moving[i] or i in cancelled) else target[i] for i in range(n)]
    return new, [moving[i] and i in cancelled for i in range(n)]


# --------------------------------------------------------------------------- scripted rules

OPEN_1x4 = [[0, 0, 0, 0]]
OPEN_3x3 = [[0] * 3 for _ in range(3)]


def test_single_agent_moves_per_action_table():
    for action, (dr, dc) in enumerate(ACTION_DELTAS):
        new, collided = resolve(OPEN_3x3, [(1, 1)], [action])
        assert new == [(1 + dr, 1 + dc)]
        assert collided == [False]


def test_vertex_conflict_cancels_both():
    new, collided = resolve([[0, 0, 0]], [(0, 0), (0, 2)], [RIGHT, LEFT])
    assert new == [(0, 0), (0, 2)]
    assert collided == [True, True]


def test_vertex_conflict_of_three_cancels_all_three():
    # Three agents entering the centre of a 3x3 grid from three sides.
    new, collided = resolve(OPEN_3x3, [(0, 1), (1, 0), (2, 1)], [DOWN, RIGHT, UP])
    assert new == [(0, 1), (1, 0), (2, 1)]
    assert collided == [True, True, True]


def test_vertex_conflict_does_not_touch_bystanders():
    new, collided = resolve(OPEN_3x3, [(0, 0), (0, 2), (2, 0)], [RIGHT, LEFT, RIGHT])
    assert new == [(0, 0), (0, 2), (2, 1)]
    assert collided == [True, True, False]


def test_swap_cancels_both():
    new, collided = resolve([[0, 0]], [(0, 0), (0, 1)], [RIGHT, LEFT])
    assert new == [(0, 0), (0, 1)]
    assert collided == [True, True]


def test_vertical_swap_cancels_both():
    new, collided = resolve([[0], [0]], [(0, 0), (1, 0)], [DOWN, UP])
    assert new == [(0, 0), (1, 0)]
    assert collided == [True, True]


def test_entering_cell_of_stayer_is_cancelled():
    new, collided = resolve([[0, 0]], [(0, 0), (0, 1)], [RIGHT, STAY])
    assert new == [(0, 0), (0, 1)]
    assert collided == [True, False]


def test_entering_cell_of_agent_whose_move_was_cancelled():
    # Agent 1 walks into a block; agent 0 tried to follow it and is cancelled too.
    new, collided = resolve([[0, 0, 1]], [(0, 0), (0, 1)], [RIGHT, RIGHT])
    assert new == [(0, 0), (0, 1)]
    assert collided == [True, True]


def test_entering_cell_of_agent_cancelled_by_vertex_conflict():
    # Agents 1 and 2 clash over (0, 2); agent 0 following agent 1 is cancelled as well.
    new, collided = resolve([[0, 0, 0, 0]], [(0, 0), (0, 1), (0, 3)], [RIGHT, RIGHT, LEFT])
    assert new == [(0, 0), (0, 1), (0, 3)]
    assert collided == [True, True, True]


def test_entering_cell_of_agent_cancelled_by_swap():
    # Agents 1 and 2 swap (cancelled); agent 0 enters agent 1's cell: cancelled.
    grid = [[0, 0], [0, 0]]
    new, collided = resolve(grid, [(1, 0), (0, 0), (0, 1)], [UP, RIGHT, LEFT])
    assert new == [(1, 0), (0, 0), (0, 1)]
    assert collided == [True, True, True]


def test_follow_is_allowed():
    new, collided = resolve([[0, 0, 0]], [(0, 0), (0, 1)], [RIGHT, RIGHT])
    assert new == [(0, 1), (0, 2)]
    assert collided == [False, False]


def test_chain_of_followers_is_allowed():
    grid = [[0] * 6]
    starts = [(0, 0), (0, 1), (0, 2), (0, 3), (0, 4)]
    new, collided = resolve(grid, starts, [RIGHT] * 5)
    assert new == [(0, 1), (0, 2), (0, 3), (0, 4), (0, 5)]
    assert collided == [False] * 5


def test_follow_around_a_corner_is_allowed():
    new, collided = resolve(OPEN_3x3, [(1, 0), (0, 0)], [UP, RIGHT])
    assert new == [(0, 0), (0, 1)]
    assert collided == [False, False]


def test_rotation_of_four_in_2x2_block_is_allowed():
    # Clockwise: (0,0)->(0,1)->(1,1)->(1,0)->(0,0).
    starts = [(0, 0), (0, 1), (1, 1), (1, 0)]
    new, collided = resolve([[0, 0], [0, 0]], starts, [RIGHT, DOWN, LEFT, UP])
    assert new == [(0, 1), (1, 1), (1, 0), (0, 0)]
    assert collided == [False] * 4
    # Counter-clockwise too.
    new, collided = resolve([[0, 0], [0, 0]], starts, [DOWN, LEFT, UP, RIGHT])
    assert new == [(1, 0), (0, 0), (0, 1), (1, 1)]
    assert collided == [False] * 4


def test_rotation_of_three_in_2x2_block_is_allowed():
    # A 4-connected grid has no 3-cycles, so three agents rotate round a 2x2
    # block through its empty cell: every agent moves one step clockwise.
    starts = [(0, 0), (0, 1), (1, 1)]
    new, collided = resolve([[0, 0], [0, 0]], starts, [RIGHT, DOWN, LEFT])
    assert new == [(0, 1), (1, 1), (1, 0)]
    assert collided == [False] * 3


def test_rotation_of_four_in_larger_grid_with_bystanders():
    grid = [[0] * 4 for _ in range(4)]
    starts = [(1, 1), (1, 2), (2, 2), (2, 1), (0, 0), (3, 3)]
    new, collided = resolve(grid, starts, [RIGHT, DOWN, LEFT, UP, STAY, UP])
    assert new == [(1, 2), (2, 2), (2, 1), (1, 1), (0, 0), (2, 3)]
    assert collided == [False] * 6


def test_rotation_broken_by_one_stayer_cancels_the_whole_cycle():
    starts = [(0, 0), (0, 1), (1, 1), (1, 0)]
    new, collided = resolve([[0, 0], [0, 0]], starts, [RIGHT, DOWN, LEFT, STAY])
    assert new == starts
    assert collided == [True, True, True, False]


def test_cascade_chain_into_wall_cancels_all():
    # A -> B -> C -> off the grid: C is cancelled, so B, so A.
    new, collided = resolve([[0, 0, 0]], [(0, 0), (0, 1), (0, 2)], [RIGHT, RIGHT, RIGHT])
    assert new == [(0, 0), (0, 1), (0, 2)]
    assert collided == [True, True, True]


def test_cascade_chain_into_block_cancels_all():
    grid = [[0, 0, 0, 0, 1]]
    starts = [(0, 0), (0, 1), (0, 2), (0, 3)]
    new, collided = resolve(grid, starts, [RIGHT] * 4)
    assert new == starts
    assert collided == [True] * 4


def test_cascade_chain_ending_in_stayer_cancels_movers_only():
    grid = [[0] * 5]
    starts = [(0, 0), (0, 1), (0, 2), (0, 3)]
    new, collided = resolve(grid, starts, [RIGHT, RIGHT, RIGHT, STAY])
    assert new == starts
    assert collided == [True, True, True, False]


def test_cascade_chain_ending_in_vertex_conflict():
    # C at (0,2) -> (0,3) and D at (0,4) -> (0,3) clash; B and A follow C and are cancelled.
    grid = [[0] * 5]
    starts = [(0, 0), (0, 1), (0, 2), (0, 4)]
    new, collided = resolve(grid, starts, [RIGHT, RIGHT, RIGHT, LEFT])
    assert new == starts
    assert collided == [True, True, True, True]


@pytest.mark.parametrize(
    "start,action",
    [((0, 0), UP), ((0, 0), LEFT), ((1, 1), DOWN), ((1, 1), RIGHT), ((0, 1), UP), ((1, 0), LEFT)],
)
def test_off_grid_is_cancelled(start, action):
    new, collided = resolve([[0, 0], [0, 0]], [start], [action])
    assert new == [start]
    assert collided == [True]


@pytest.mark.parametrize("action,start", [(UP, (2, 1)), (DOWN, (0, 1)), (RIGHT, (1, 0)), (LEFT, (1, 2))])
def test_into_block_is_cancelled(action, start):
    grid = [[0, 0, 0], [0, 1, 0], [0, 0, 0]]
    new, collided = resolve(grid, [start], [action])
    assert new == [start]
    assert collided == [True]


def test_stay_never_collides():
    # Every agent stays, even when surrounded by blocks/edges and others.
    grid = [[0, 1], [0, 0]]
    new, collided = resolve(grid, [(0, 0), (1, 0), (1, 1)], [STAY, STAY, STAY])
    assert new == [(0, 0), (1, 0), (1, 1)]
    assert collided == [False, False, False]
    # A stayer whose cell others try to enter is not collided.
    new, collided = resolve(grid, [(0, 0), (1, 0), (1, 1)], [DOWN, STAY, LEFT])
    assert new == [(0, 0), (1, 0), (1, 1)]
    assert collided == [True, False, True]


def test_batch_elements_are_independent():
    blocked = torch.zeros(3, 1, 3, dtype=torch.bool)
    blocked[2, 0, 2] = True
    pos = torch.tensor([[[0, 0], [0, 1]]] * 3)
    act = torch.tensor([[RIGHT, RIGHT], [RIGHT, STAY], [RIGHT, RIGHT]])
    new, collided = resolve_moves(pos, act, blocked)
    assert new.tolist() == [[[0, 1], [0, 2]], [[0, 0], [0, 1]], [[0, 0], [0, 1]]]
    assert collided.tolist() == [[False, False], [True, False], [True, True]]


def test_resolve_moves_does_not_modify_inputs():
    pos = torch.tensor([[[0, 0], [0, 1]]])
    act = torch.tensor([[RIGHT, RIGHT]])
    blocked = torch.zeros(1, 1, 3, dtype=torch.bool)
    p0, a0, b0 = pos.clone(), act.clone(), blocked.clone()
    resolve_moves(pos, act, blocked)
    assert torch.equal(pos, p0) and torch.equal(act, a0) and torch.equal(blocked, b0)


# --------------------------------------------------------------------------- scripted rules through MAPFEnv


def test_env_applies_conflict_rules():
    env = MAPFEnv([[0, 0, 0]], [(0, 0), (0, 2)], [(0, 2), (0, 0)])
    td = env.reset()
    td["action"] = encode_joint_action(torch.tensor([RIGHT, LEFT]))
    out = env.step(td)["next"]
    assert out["positions"].tolist() == [[0, 0], [0, 2]]
    assert out["collided"].tolist() == [True, True]
    assert out["collisions"].item() == 2


# --------------------------------------------------------------------------- encode / decode


def test_encode_is_agent_zero_least_significant():
    assert encode_joint_action(torch.tensor([1, 0])).item() == 1
    assert encode_joint_action(torch.tensor([0, 1])).item() == 5
    assert encode_joint_action(torch.tensor([3, 2, 1])).item() == 3 + 2 * 5 + 1 * 25
    assert decode_joint_action(torch.tensor(3 + 2 * 5 + 1 * 25), 3).tolist() == [3, 2, 1]
    assert num_joint_actions(3) == 125 and NUM_ACTIONS == 5


def test_decode_covers_the_joint_space_exactly_once():
    n = 3
    all_ids = torch.arange(num_joint_actions(n))
    decoded = decode_joint_action(all_ids, n)
    assert decoded.shape == (125, 3)
    assert len({tuple(a) for a in decoded.tolist()}) == 125
    assert torch.equal(encode_joint_action(decoded), all_ids)


@settings(max_examples=60, **SETTINGS)
@given(
    st.integers(1, 6).flatmap(
        lambda n: st.lists(st.lists(st.integers(0, 4), min_size=n, max_size=n), min_size=1, max_size=8)
    )
)
def test_encode_decode_roundtrip(actions):
    a = torch.tensor(actions)
    joint = encode_joint_action(a)
    n = a.shape[-1]
    assert joint.shape == a.shape[:-1]
    assert bool(((joint >= 0) & (joint < 5**n)).all())
    assert torch.equal(decode_joint_action(joint, n), a)
    assert torch.equal(decode_joint_action(joint.view(-1, 1), n).squeeze(1), a)


@settings(max_examples=60, **SETTINGS)
@given(st.integers(1, 6).flatmap(lambda n: st.tuples(st.just(n), st.integers(0, 5**n - 1))))
def test_decode_encode_roundtrip(n_joint):
    n, joint = n_joint
    a = decode_joint_action(torch.tensor(joint), n)
    assert a.shape == (n,)
    assert bool(((a >= 0) & (a < 5)).all())
    assert encode_joint_action(a).item() == joint


# --------------------------------------------------------------------------- properties


@st.composite
def scenarios(draw, max_side=5, max_agents=5, max_batch=3, max_steps=10):
    """A batch of random grids of one size, agents on distinct free cells, and random per-agent actions."""
    H = draw(st.integers(1, max_side))
    W = draw(st.integers(1, max_side))
    B = draw(st.integers(1, max_batch))
    cell = st.sampled_from([False, False, False, True])
    grids = []
    for _ in range(B):
        g = draw(st.lists(st.lists(cell, min_size=W, max_size=W), min_size=H, max_size=H))
        grids.append(g)
    free_counts = [sum(not x for row in g for x in row) for g in grids]
    for b, g in enumerate(grids):
        if free_counts[b] == 0:
            g[0][0] = False
            free_counts[b] = 1
    n = draw(st.integers(1, min(max_agents, min(free_counts))))
    starts = []
    for g in grids:
        free = [(r, c) for r in range(H) for c in range(W) if not g[r][c]]
        starts.append(draw(st.permutations(free))[:n])
    steps = draw(st.integers(1, max_steps))
    actions = draw(
        st.lists(
            st.lists(st.lists(st.integers(0, 4), min_size=n, max_size=n), min_size=B, max_size=B),
            min_size=steps,
            max_size=steps,
        )
    )
    return grids, starts, actions


def check_step(blocked, before, after, actions, collided):
    """The invariants of one resolved step; tensors (B, ...) long/bool."""
    B, n, _ = before.shape
    H, W = blocked.shape[-2:]
    r, c = after[..., 0], after[..., 1]
    assert bool(((r >= 0) & (r < H) & (c >= 0) & (c < W)).all()), "agent off the grid"
    flat = r * W + c
    assert not bool(blocked.reshape(B, -1).gather(1, flat).any()), "agent on a block"
    for b in range(B):
        assert len(set(flat[b].tolist())) == n, "two agents share a cell"
    moved = (after != before).any(-1)
    chose_move = actions != STAY
    assert torch.equal(collided, chose_move & ~moved), "collided must be: chose a move and did not move"
    # A mover moved exactly by its action's displacement.
    deltas = torch.tensor(ACTION_DELTAS)[actions]
    assert torch.equal((after - before)[moved], deltas[moved])
    # No swaps between t and t+1.
    swapped = (
        (after.unsqueeze(2) == before.unsqueeze(1)).all(-1)
        & (after.unsqueeze(1) == before.unsqueeze(2)).all(-1)
        & ~torch.eye(n, dtype=torch.bool)
    )
    assert not bool(swapped.any()), "two agents swapped cells"


def run_against_reference(scenario):
    """Step a batch of scenarios with resolve_moves; check the invariants and the pure-Python reference."""
    grids, starts, actions = scenario
    blocked = torch.tensor(grids, dtype=torch.bool)
    pos = torch.tensor(starts, dtype=torch.long)
    for step_actions in actions:
        act = torch.tensor(step_actions, dtype=torch.long)
        new, collided = resolve_moves(pos, act, blocked)
        assert new.dtype == torch.long and collided.dtype == torch.bool
        assert new.shape == pos.shape and collided.shape == act.shape
        check_step(blocked, pos, new, act, collided)
        for b in range(len(grids)):
            ref_new, ref_collided = reference_resolve(grids[b], pos[b].tolist(), act[b].tolist())
            assert [tuple(p) for p in new[b].tolist()] == ref_new
            assert collided[b].tolist() == ref_collided
        pos = new


@settings(max_examples=150, **SETTINGS)
@given(scenarios())
def test_resolve_moves_properties(scenario):
    run_against_reference(scenario)


@settings(max_examples=150, **SETTINGS)
@given(scenarios(max_side=3, max_agents=6, max_batch=1, max_steps=3))
def test_resolve_moves_matches_reference_on_crowded_grids(scenario):
    run_against_reference(scenario)


def _component(grid, start):
    H, W = len(grid), len(grid[0])
    seen, todo = {start}, [start]
    while todo:
        r, c = todo.pop()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (r + dr, c + dc)
            if 0 <= q[0] < H and 0 <= q[1] < W and not grid[q[0]][q[1]] and q not in seen:
                seen.add(q)
                todo.append(q)
    return sorted(seen)


@st.composite
def env_scenarios(draw):
    """A valid instance (goals reachable: all cells drawn from one component) and joint actions."""
    H = draw(st.integers(2, 5))
    W = draw(st.integers(2, 5))
    cell = st.sampled_from([0, 0, 0, 1])
    grid = draw(st.lists(st.lists(cell, min_size=W, max_size=W), min_size=H, max_size=H))
    free = [(r, c) for r in range(H) for c in range(W) if not grid[r][c]]
    if not free:
        grid[0][0] = 0
        free = [(0, 0)]
    comp = _component(grid, draw(st.sampled_from(free)))
    n = draw(st.integers(1, min(4, len(comp))))
    starts = draw(st.permutations(comp))[:n]
    goals = draw(st.permutations(comp))[:n]
    assume(starts != goals)  # an already-solved instance is refused by MAPFEnv
    B = draw(st.sampled_from([(), (2,)]))
    steps = draw(st.integers(1, 12))
    size = 5**n
    joint = draw(st.lists(st.lists(st.integers(0, size - 1), min_size=2, max_size=2), min_size=steps, max_size=steps))
    return grid, starts, goals, B, joint


@settings(max_examples=40, **SETTINGS)
@given(env_scenarios())
def test_env_step_properties(scenario):
    grid, starts, goals, B, joint = scenario
    n = len(starts)
    env = MAPFEnv(grid, starts, goals, batch_size=B, max_steps=100, seed=0)
    td = env.reset()
    N = 1 if B == () else B[0]
    blocked = torch.tensor(grid, dtype=torch.bool).expand(N, -1, -1)
    for ids in joint:
        action = torch.tensor(ids[:N]).reshape(B)
        td["action"] = action
        td = env.step(td)
        before = td["positions"].reshape(N, n, 2)
        nxt = td["next"]
        after = nxt["positions"].reshape(N, n, 2)
        acts = decode_joint_action(action.reshape(N), n)
        collided = nxt["collided"].reshape(N, n)
        check_step(blocked, before, after, acts, collided)
        for b in range(N):
            ref_new, ref_collided = reference_resolve(grid, before[b].tolist(), acts[b].tolist())
            assert [tuple(p) for p in after[b].tolist()] == ref_new
            assert collided[b].tolist() == ref_collided
        # The observation shows agent i as 100 + i at its position.
        obs = nxt["observation"].reshape(N, -1)
        W = len(grid[0])
        flat = after[..., 0] * W + after[..., 1]
        assert torch.equal(obs.gather(1, flat), 100.0 + torch.arange(n, dtype=torch.float32).expand(N, n))
        assert int((obs >= 100).sum()) == N * n
        at_goal = (after == torch.tensor(goals)).all(-1)
        assert torch.equal(nxt["at_goal"].reshape(N, n), at_goal)
        td = step_mdp(td)
        if bool(nxt["done"].any()):
            break
