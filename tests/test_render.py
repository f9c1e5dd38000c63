"""Tests of mapf_torchrl.render: frames, rollouts, atomic PNG/GIF writing."""

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from mapf_torchrl.envs import MAPFEnv, seed_instance
from mapf_torchrl.render import (
    FREE_COLOR,
    WALL_COLOR,
    agent_color,
    render_frame,
    render_rollout_gif,
    render_state,
    rollout_frames,
    save_gif,
    save_png,
)

CELL = 32


def seed_env(n=4, **kwargs):
    inst = seed_instance(n)
    return MAPFEnv(inst.grid, inst.starts, inst.goals, **kwargs)


def patch(frame, rc, cell=CELL):
    r, c = int(rc[0]), int(rc[1])
    return frame[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]


def count(p, color):
    return int((p == np.asarray(color, dtype=np.uint8)).all(-1).sum())


@pytest.fixture(scope="module")
def state():
    env = seed_env(4)
    td = env.reset()
    return env, td, render_state(td, env, cell=CELL)


def test_frame_shape_dtype(state):
    env, td, frame = state
    assert frame.shape == (env.height * CELL, env.width * CELL, 3)
    assert frame.dtype == np.uint8
    small = render_frame(td["observation"], td["positions"], td["goals"], env.height, env.width, cell=8)
    assert small.shape == (env.height * 8, env.width * 8, 3)


def test_walls_dark_free_light(state):
    env, td, frame = state
    blocked = env.grid.numpy()
    occupied = {tuple(p) for p in td["positions"].tolist()} | {tuple(g) for g in td["goals"].tolist()}
    for r in range(env.height):
        for c in range(env.width):
            centre = patch(frame, (r, c))[CELL // 2, CELL // 4]
            if blocked[r, c]:
                assert tuple(centre) == WALL_COLOR
                assert centre.astype(int).sum() < 3 * 80
            elif (r, c) not in occupied:
                assert tuple(centre) == FREE_COLOR


def test_agent_colours_at_agent_cells(state):
    env, td, frame = state
    positions = td["positions"].tolist()
    for i, pos in enumerate(positions):
        assert count(patch(frame, pos), agent_color(i)) > 0.2 * CELL**2
        for j, other in enumerate(positions):
            if j != i:
                assert count(patch(frame, other), agent_color(i)) == 0


def test_goal_marks_in_agent_colour(state):
    env, td, frame = state
    goals, positions = td["goals"].tolist(), td["positions"].tolist()
    for i, goal in enumerate(goals):
        assert goal not in positions  # seed instance: nobody starts on a goal
        p = patch(frame, goal)
        assert count(p, agent_color(i)) >= 4 * (CELL // 2)  # the square's border
        inner = p[CELL // 3 : -CELL // 3, CELL // 3 : -CELL // 3]
        assert count(inner, agent_color(i)) == 0  # hollow: tinted inside, not filled
        for j in range(len(goals)):
            if j != i:
                assert count(p, agent_color(j)) == 0


def test_distinct_colours():
    colours = [agent_color(i) for i in range(16)]
    assert len(set(colours)) == 16


def test_torch_and_numpy_inputs_agree(state):
    env, td, frame = state
    again = render_frame(
        td["observation"].numpy().reshape(env.height, env.width),
        td["positions"].numpy(),
        td["goals"].numpy(),
        env.height,
        env.width,
        cell=CELL,
    )
    np.testing.assert_array_equal(frame, again)
    with pytest.raises(ValueError):
        render_frame(td["observation"][:-1], td["positions"], td["goals"], env.height, env.width)


def test_render_state_batched():
    env = seed_env(2, batch_size=(3,))
    td = env.reset()
    one = td[1]
    expected = render_frame(one["observation"], one["positions"], one["goals"], env.height, env.width)
    np.testing.assert_array_equal(render_state(td, env, index=1), expected)
    np.testing.assert_array_equal(render_state(td, env), render_state(td[0], env))


def test_rollout_frames_unbatched():
    env = seed_env(2, max_steps=50)
    rollout = env.rollout(6, break_when_any_done=False)
    frames = rollout_frames(rollout, env.height, env.width, cell=8)
    assert len(frames) == 7
    last = rollout["next"][-1]
    np.testing.assert_array_equal(
        frames[-1], render_frame(last["observation"], last["positions"], last["goals"], env.height, env.width, 8)
    )


def test_rollout_frames_batched_stops_at_done():
    env = seed_env(2, batch_size=(2,), max_steps=3)
    torch.manual_seed(0)
    rollout = env.rollout(7, break_when_any_done=False)
    assert rollout.batch_size == (2, 7)
    frames = rollout_frames(rollout, env.height, env.width, index=1, cell=8)
    done = rollout["next", "done"][1].squeeze(-1)
    first_done = int(done.nonzero()[0])
    assert len(frames) == first_done + 2
    start = rollout[1, 0]
    np.testing.assert_array_equal(
        frames[0], render_frame(start["observation"], start["positions"], start["goals"], env.height, env.width, 8)
    )


def test_save_gif_readable_and_atomic(tmp_path):
    env = seed_env(2)
    td = env.reset()
    frames = []
    pos = td["positions"].clone()
    for k in range(5):  # walk agent 0 right so every frame differs
        pos[0, 1] = 1 + k
        frames.append(render_frame(td["observation"], pos, td["goals"], env.height, env.width, cell=16))
    path = save_gif(frames, tmp_path / "sub" / "walk.gif", fps=5)
    back = iio.imread(path, index=None)
    assert back.shape[0] == 5 and back.shape[1:3] == frames[0].shape[:2]
    np.testing.assert_array_equal(back[0][..., :3], frames[0])  # few colours: the palette is exact
    assert iio.immeta(path)["duration"] == 200
    assert sorted(p.name for p in path.parent.iterdir()) == ["walk.gif"]


def test_failed_write_leaves_no_temp_file(tmp_path):
    frames = [np.zeros((8, 8, 3), np.uint8), np.zeros((16, 8, 3), np.uint8)]  # ragged: cannot stack
    with pytest.raises(ValueError):
        save_gif(frames, tmp_path / "bad.gif")
    assert list(tmp_path.iterdir()) == []


def test_save_png_roundtrip(tmp_path, state):
    _, _, frame = state
    path = save_png(frame, tmp_path / "seed.png")
    np.testing.assert_array_equal(iio.imread(path), frame)
    assert [p.name for p in tmp_path.iterdir()] == ["seed.png"]


def test_render_rollout_gif(tmp_path):
    env = seed_env(2, max_steps=4)
    rollout = env.rollout(10)
    path = render_rollout_gif(rollout, env, tmp_path / "r.gif", fps=10)
    n = iio.imread(path, index=None).shape[0]
    assert 1 <= n <= len(rollout_frames(rollout, env.height, env.width)) == 5  # identical frames may merge
    assert [p.name for p in tmp_path.iterdir()] == ["r.gif"]
