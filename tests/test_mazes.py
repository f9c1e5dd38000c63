"""Random mazes (env=maze): PRIMAL2's wall walks on the even lattice, agents placed as on random grids."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from conftest import compose_train
from mapf_torchrl import builders as B
from mapf_torchrl.envs import MazeInstances
from mapf_torchrl.envs.grid import UNREACHABLE, bfs_distances, sample_maze_instances
from mapf_torchrl.envs.instances import instance_hash


def draw(count=256, seed=0, **kw):
    args = dict(height=23, width=23, num_agents=8, density=1.0) | kw
    return sample_maze_instances(count, generator=torch.Generator().manual_seed(seed), **args)


def test_walls_lie_on_the_even_lattice_and_cover_what_pogema_mazes_cover():
    blocked, _, _ = draw()
    rows, cols = torch.meshgrid(torch.arange(23), torch.arange(23), indexing="ij")
    assert not blocked[:, (rows % 2 == 1) & (cols % 2 == 1)].any(), "a cell of two odd coordinates is never a wall"
    assert blocked[:, 0].all() and blocked[:, -1].all() and blocked[:, :, 0].all() and blocked[:, :, -1].all()
    # POGEMA's 128 evaluation mazes: wall fraction of the interior 0 / 0.12 / 0.34 / 0.38 / 0.41 at quantiles
    # 0 / .1 / .5 / .9 / 1 (measured on the benchmark's maps.yaml).
    fraction = blocked[:, 1:-1, 1:-1].float().mean((1, 2))
    assert 0.25 < float(fraction.median()) < 0.40 and float(fraction.max()) < 0.45
    assert float(fraction.min()) < 0.05, "seed densities reach 0: open rooms"
    walls = blocked[:, 1:-1, 1:-1] & ((rows[1:-1, 1:-1] % 2 == 0) ^ (cols[1:-1, 1:-1] % 2 == 0))
    assert walls.any(), "the walks draw wall segments between lattice points, not only pillars"


def test_agents_start_and_end_in_one_component_on_distinct_free_cells():
    blocked, starts, goals = draw(64, seed=3, num_agents=32)
    k = torch.arange(64).view(-1, 1)
    cells = torch.cat([starts, goals], 1)
    assert not blocked[k, cells[..., 0], cells[..., 1]].any()
    flat = cells[..., 0] * 23 + cells[..., 1]
    assert all(len(set(row.tolist())) == 64 for row in flat), "2n distinct cells"
    dist = bfs_distances(blocked, goals)  # (k, n, H, W)
    reach = dist[k, torch.arange(32), starts[..., 0], starts[..., 1]]
    assert (reach < UNREACHABLE).all()


def test_mixed_sizes_keep_odd_walled_mazes_in_the_corner():
    blocked, starts, goals = draw(128, height=24, width=24, min_size=19)
    assert blocked[:, 23].all() and blocked[:, :, 23].all(), "an even side leaves its last row and column blocked"
    interior_rows = (~blocked).any(2).sum(1)
    assert set(interior_rows.tolist()) <= {17, 19, 21} and len(set(interior_rows.tolist())) == 3
    assert (starts < 22).all() and (goals < 22).all()


def test_mazes_are_reproducible_and_split_like_random_grids():
    a, b, c = draw(seed=5), draw(seed=5), draw(seed=6)
    assert all(torch.equal(x, y) for x, y in zip(a, b)) and not torch.equal(a[0], c[0])
    train, held = (MazeInstances(11, 11, 2, 1.0, chunk=512, split=s) for s in ("train", "eval"))
    keys = [set(instance_hash(*src.sample(512, torch.Generator().manual_seed(i), "cpu")[:3]).tolist())
            for i, src in enumerate((train, held))]
    assert len(keys[0]) > 100 and len(keys[1]) > 100 and not keys[0] & keys[1]


def test_bad_maze_density_is_rejected():
    with pytest.raises(ValueError, match=r"maze's density must be in \[0, 1\]"):
        MazeInstances(11, 11, 2, 1.5)


def test_env_maze_builds_a_checked_env_for_a_per_agent_run():
    cfg = compose_train("experiment=random_mixed", "env=maze", "env.num_envs=4")
    assert cfg.env.kind == "maze" and cfg.observation.name == "fov"
    env = B.make_env(cfg, num_envs=4, seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td["grid"].shape[-2:] == (24, 24)
