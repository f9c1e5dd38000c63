"""observation=fov: agent-centric windows against a slow per-cell reference, shapes, specs and bad input."""

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from mapf_torchrl.envs import MAPFEnv
from mapf_torchrl.envs.dynamics import ACTION_DELTAS
from mapf_torchrl.envs.grid import UNREACHABLE, bfs_distance_map
from mapf_torchrl.envs.observations import FOV_CHANNELS, FOV_FAR, FOV_SCALARS, get_observation


def reference_view(grid, positions, goals, previous, i, r, priority=False):
    """Agent ``i``'s window and scalars, one cell at a time, from the definitions in FovObservation.

    ``priority``: ``observation=fov_priority``'s 9th channel too (FovPriorityObservation).
    """
    H, W = grid.shape
    n, size = len(positions), 2 * r + 1
    dist = [bfs_distance_map(grid, tuple(g)).astype(float) for g in goals]
    for d in dist:
        d[d >= UNREACHABLE] = math.inf

    def d_at(j, row, col):
        return dist[j][row, col] if 0 <= row < H and 0 <= col < W else math.inf

    def best_move(j):
        row, col = positions[j]
        best, best_d = None, math.inf
        for a, (dr, dc) in enumerate(ACTION_DELTAS):
            if d_at(j, row + dr, col + dc) < best_d:
                best, best_d = a, d_at(j, row + dr, col + dc)
        return ACTION_DELTAS[best]

    view = np.zeros((len(FOV_CHANNELS) + priority, size, size))
    pr, pc = positions[i]
    here = dist[i][pr, pc]
    for wr in range(size):
        for wc in range(size):
            row, col = pr + wr - r, pc + wc - r
            on_map = 0 <= row < H and 0 <= col < W
            view[0, wr, wc] = 1.0 if not on_map or grid[row, col] else 0.0
            delta = (d_at(i, row, col) - here) / r
            view[2, wr, wc] = FOV_FAR if math.isinf(delta) else min(max(delta, -FOV_FAR), FOV_FAR)
            for j in range(n):
                if (row, col) == tuple(previous[j]):
                    view[7, wr, wc] = 1.0
                if j != i and (row, col) == tuple(positions[j]):
                    view[1, wr, wc] = 1.0
                    view[4, wr, wc] = math.log1p(dist[j][row, col]) / 4
                    view[5, wr, wc], view[6, wr, wc] = best_move(j)
                    if priority and j < i:
                        view[8, wr, wc] = 1.0
    off = np.asarray(goals[i]) - np.asarray(positions[i])
    reach = np.abs(off).max()
    shown = np.round(off * r / reach).astype(int) if reach > r else off
    view[3, shown[0] + r, shown[1] + r] = 1.0
    norm = max(np.linalg.norm(off), 1e-6)
    scalars = [math.log1p(here) / 4, float(reach == 0), off[0] / norm, off[1] / norm]
    return view, np.asarray(scalars)


def check_against_reference(env, td, previous):
    views, scalars = td["agents", "observation"], td["agents", "scalars"]
    batch = td.batch_size.numel()
    for b in range(batch):
        grid = td["grid"].reshape(batch, env.height, env.width)[b].numpy()
        positions = td["positions"].reshape(batch, -1, 2)[b].tolist()
        goals = td["goals"].reshape(batch, -1, 2)[b].tolist()
        prev = previous.reshape(batch, -1, 2)[b].tolist()
        for i in range(env.num_agents):
            view, scalar = reference_view(grid, positions, goals, prev, i, env.fov_radius,
                                          priority=env.observation == "fov_priority")
            got = views.reshape(batch, env.num_agents, *views.shape[-3:])[b, i].numpy()
            assert got.shape == view.shape
            for c, name in enumerate(get_observation(env.observation).channels):
                np.testing.assert_allclose(got[c], view[c], atol=1e-6, err_msg=f"channel {name}, agent {i}, env {b}")
            np.testing.assert_allclose(scalars.reshape(batch, env.num_agents, -1)[b, i].numpy(), scalar, atol=1e-6)


def rollout_checked(env, steps, seed=0):
    torch.manual_seed(seed)
    td = env.reset()
    check_against_reference(env, td, td["positions"])
    for _ in range(steps):
        previous = td["positions"].clone()
        td["agents", "action"] = env.full_action_spec["agents", "action"].rand()
        td = env.step(td)["next"]
        check_against_reference(env, td, previous)


@pytest.mark.parametrize("observation", ["fov", "fov_priority"])
def test_corners_and_borders_match_reference(observation):
    grid = np.zeros((6, 7), dtype=int)
    grid[2, 3] = grid[3, 1] = grid[0, 5] = 1
    starts = [(0, 0), (5, 6), (0, 6), (5, 0), (3, 3)]
    goals = [(5, 5), (0, 1), (4, 3), (2, 6), (3, 4)]
    for radius in (1, 2, 4):
        env = MAPFEnv(grid, starts, goals, action_mode="factored", observation=observation, fov_radius=radius)
        rollout_checked(env, steps=6, seed=radius)


@pytest.mark.parametrize("radius", [1, 3])
@pytest.mark.parametrize("observation", ["fov", "fov_priority"])
def test_random_instances_match_reference(radius, observation):
    env = MAPFEnv.random(9, 8, 4, density=0.2, batch_size=(3,), action_mode="factored", observation=observation,
                         fov_radius=radius, seed=1)
    rollout_checked(env, steps=5)


def test_priority_channel_tells_a_symmetric_standoff_apart():
    """Two agents face to face in a corridor read the same fov windows mirrored; fov_priority's differ."""
    grid = np.ones((3, 6), dtype=int)
    grid[1] = 0
    for observation, apart in (("fov", False), ("fov_priority", True)):
        env = MAPFEnv(grid, [(1, 2), (1, 3)], [(1, 5), (1, 0)], action_mode="factored", observation=observation,
                      fov_radius=2)
        view = env.reset()["agents", "observation"]
        mirrored = view[1].flip(-1)
        mirrored[FOV_CHANNELS.index("others_move_col")] *= -1
        assert torch.equal(view[0], mirrored) != apart
    first = view[:, -1]
    assert first[0].sum() == 0 and first[1].sum() == 1 and first[1, 2, 1] == 1  # agent 0, left of agent 1


def test_goal_far_outside_window_is_projected_onto_border():
    grid = np.zeros((3, 12), dtype=int)
    env = MAPFEnv(grid, [(1, 0)], [(2, 11)], action_mode="factored", observation="fov", fov_radius=2)
    view = env.reset()["agents", "observation"][0]
    goal = view[FOV_CHANNELS.index("goal")]
    assert goal.sum() == 1 and goal[2, 4] == 1  # offset (1, 11) scaled onto the border: (0, 2)


def test_shape_depends_only_on_radius():
    shapes = set()
    for H, W, n in [(5, 5, 2), (12, 7, 4), (11, 9, 7)]:
        env = MAPFEnv.random(H, W, n, batch_size=(2,), action_mode="factored", observation="fov", fov_radius=3, seed=0)
        td = env.reset()
        assert td["agents", "observation"].shape[:2] == (2, n)
        shapes.add((td["agents", "observation"].shape[2:], td["agents", "scalars"].shape[2:]))
    assert shapes == {(torch.Size([len(FOV_CHANNELS), 7, 7]), torch.Size([len(FOV_SCALARS)]))}


@pytest.mark.parametrize("batch_size", [(), (3,)])
@pytest.mark.parametrize("observation", ["fov", "fov_priority"])
def test_check_env_specs(batch_size, observation):
    env = MAPFEnv.random(8, 8, 3, batch_size=batch_size, action_mode="factored", observation=observation,
                         action_mask=True, seed=0)
    check_env_specs(env, seed=0)
    assert env.observation_spec["agents", "observation"].shape[-3:] == (len(FOV_CHANNELS) + (observation != "fov"),
                                                                       11, 11)


def test_bad_input():
    with pytest.raises(ValueError, match="action_mode='factored'"):
        MAPFEnv.random(6, 6, 2, observation="fov")
    with pytest.raises(ValueError, match="fov_radius must be >= 1"):
        MAPFEnv.random(6, 6, 2, observation="fov", action_mode="factored", fov_radius=0)
    with pytest.raises(ValueError, match="observation=fov_priority is a per-agent view"):
        MAPFEnv.random(6, 6, 2, observation="fov_priority")


def test_partial_reset_keeps_the_others_previous_positions():
    env = MAPFEnv.random(7, 7, 3, batch_size=(2,), action_mode="factored", observation="fov", fov_radius=2, seed=3)
    td = env.reset()
    before = td["positions"].clone()
    td["agents", "action"] = env.full_action_spec["agents", "action"].rand()
    td = env.step(td)["next"]
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    check_against_reference(env, out[1:], before[1:])  # element 1 kept its step: previous = before it
    check_against_reference(env, out[:1], out["positions"][:1])  # element 0 is new: previous = now


@pytest.mark.parametrize("radius,observation", [(1, "fov"), (3, "fov"), (5, "fov"), (3, "fov_priority")])
def test_replay_codec_is_exact_and_smaller(radius, observation):
    """The fov replay stores int8 planes and int16 distances, and samples back the env's float32 windows."""
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer

    from mapf_torchrl.envs.instances import RandomInstances
    from mapf_torchrl.samplers import CompactFov

    env = MAPFEnv(source=RandomInstances(16, 16, 6, 0.25, chunk=16, min_size=8), batch_size=(4,), seed=0,
                  action_mode="factored", observation=observation, fov_radius=radius)
    td, frames = env.reset(), []
    for _ in range(12):
        td = env.rand_step(td)
        frames.append(td.select(("agents", "observation"), ("next", "agents", "observation"), "positions").clone())
        td = td["next"]
    data = torch.cat(frames)
    keys = [("agents", "observation"), ("next", "agents", "observation")]
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(len(data)), sampler=SamplerWithoutReplacement(shuffle=False),
                                batch_size=len(data), transform=CompactFov(keys, radius))
    rb.extend(data)
    stored = rb.storage._storage
    assert stored["agents", "observation"].dtype == torch.int8
    assert stored["agents", "observation_distance"].dtype == torch.int16
    assert data["agents", "observation"].dtype == torch.float32, "the caller's batch is left as it was"
    size = 2 * radius + 1
    assert stored["agents", "observation"][0].numel() + 2 * stored["agents", "observation_distance"][0].numel() \
        == env.num_agents * (len(get_observation(observation).channels) + 1) * size * size  # int8 planes + 2 bytes
    sample = rb.sample()
    for key in keys:
        assert torch.equal(sample[key], data[key]), key
    assert ("agents", "observation_distance") not in sample.keys(True)
    assert isinstance(sample, TensorDict)
