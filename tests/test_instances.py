"""Instance sources: MovingAI readers, the seed instances and random instances."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mapf_torchrl.envs import (
    InstancePool,
    MAPFEnv,
    RandomInstances,
    bfs_distance_map,
    movingai_instance,
    parse_ascii_map,
    read_map,
    read_scen,
    seed_instance,
    validate_instance,
)
from mapf_torchrl.envs.grid import UNREACHABLE

DATA = Path(__file__).resolve().parents[1] / "mapf_torchrl" / "data" / "movingai"
EMPTY8 = DATA / "empty-8-8.map"
RANDOM32 = DATA / "random-32-32-10.map"


def raw_map_rows(path):
    lines = path.read_text().splitlines()
    i = lines.index("map")
    height = int(next(line.split()[1] for line in lines if line.startswith("height")))
    return lines[i + 1 : i + 1 + height]


def raw_scen(path):
    """(start_x, start_y, goal_x, goal_y) per agent straight from the file text."""
    rows = []
    for line in path.read_text().splitlines()[1:]:
        if line.strip():
            cols = line.split("\t")
            rows.append(tuple(int(v) for v in cols[4:8]))
    return rows


# --------------------------------------------------------------------------- MovingAI readers on shipped files


def test_read_map_empty_8_8():
    grid = read_map(EMPTY8)
    assert grid.shape == (8, 8) and grid.dtype == bool
    assert not grid.any()


def test_read_map_matches_raw_text():
    for path in (RANDOM32, EMPTY8, DATA / "empty-16-16.map"):
        grid = read_map(path)
        rows = raw_map_rows(path)
        assert grid.shape == (len(rows), len(rows[0]))
        expected = np.array([[ch in "@OTW" for ch in row] for row in rows])
        assert np.array_equal(grid, expected)
    grid = read_map(RANDOM32)
    assert grid.any() and 0.05 < grid.mean() < 0.15  # a 10% random map
    assert grid[0, 7] and not grid[0, 6]  # first row reads '.......@...'


def test_read_scen_empty_8_8_transposes_x_and_y():
    path = DATA / "empty-8-8-random-1.scen"
    starts, goals = read_scen(path)
    # First agent line: "1 empty-8-8.map 8 8 1 4 4 7 ...": start x=1, y=4; goal x=4, y=7.
    assert starts[0].tolist() == [4, 1]
    assert goals[0].tolist() == [7, 4]
    raw = raw_scen(path)
    assert len(starts) == len(goals) == len(raw) == 32
    assert starts.dtype == np.int64 and starts.shape == (32, 2)
    for (sx, sy, gx, gy), s, g in zip(raw, starts.tolist(), goals.tolist()):
        assert s == [sy, sx] and g == [gy, gx]
    # The file is not symmetric in x and y, so this checks the order.
    assert any(sx != sy for sx, sy, _, _ in raw)


@pytest.mark.parametrize("k", range(1, 6))
def test_scen_cells_are_free_on_random_map(k):
    grid = read_map(RANDOM32)
    starts, goals = read_scen(DATA / f"random-32-32-10-random-{k}.scen")
    assert not grid[starts[:, 0], starts[:, 1]].any()
    assert not grid[goals[:, 0], goals[:, 1]].any()
    inst = movingai_instance(RANDOM32, DATA / f"random-32-32-10-random-{k}.scen", 10)
    assert inst.shape == (32, 32) and inst.num_agents == 10


def test_transposed_reading_would_hit_blocks():
    # The check above has teeth: (x, y) read as (row, col) lands on blocks in some shipped scenario.
    grid = read_map(RANDOM32)
    hits = 0
    for k in range(1, 6):
        starts, goals = read_scen(DATA / f"random-32-32-10-random-{k}.scen")
        hits += int(grid[starts[:, 1], starts[:, 0]].sum() + grid[goals[:, 1], goals[:, 0]].sum())
    assert hits > 0


def test_movingai_instance_slices_agents():
    scen = DATA / "empty-8-8-random-2.scen"
    starts, goals = read_scen(scen)
    inst = movingai_instance(EMPTY8, scen, 4)
    assert np.array_equal(inst.starts, starts[:4]) and np.array_equal(inst.goals, goals[:4])
    assert inst.grid.shape == (8, 8) and not inst.grid.any()
    inst = movingai_instance(EMPTY8, scen, 3, first=5)
    assert np.array_equal(inst.starts, starts[5:8]) and np.array_equal(inst.goals, goals[5:8])
    with pytest.raises(ValueError, match=r"asked for agents 30\.\.33, file has 32"):
        movingai_instance(EMPTY8, scen, 4, first=30)
    with pytest.raises(ValueError, match=r"asked for agents -1"):
        movingai_instance(EMPTY8, scen, 2, first=-1)


def test_mapfenv_movingai():
    scen = DATA / "empty-8-8-random-1.scen"
    starts, goals = read_scen(scen)
    for arg in (scen, str(scen), [scen]):
        env = MAPFEnv.movingai(EMPTY8, arg, 3)
        td = env.reset()
        assert td["positions"].tolist() == starts[:3].tolist()
        assert td["goals"].tolist() == goals[:3].tolist()
        assert td["observation"].shape == (64,)
    # Several scenario files make a pool; each batch element holds one of them.
    scens = [DATA / f"empty-8-8-random-{k}.scen" for k in (1, 2)]
    env = MAPFEnv.movingai(EMPTY8, scens, 2, batch_size=(16,), seed=0)
    td = env.reset()
    options = [read_scen(p)[0][:2].tolist() for p in scens]
    seen = {options.index(p) for p in td["positions"].tolist()}
    assert seen == {0, 1}
    again = MAPFEnv.movingai(EMPTY8, scens, 2, batch_size=(16,), seed=0).reset()
    assert torch.equal(td["positions"], again["positions"])


def test_mapfenv_movingai_32_map_blocks_in_observation():
    env = MAPFEnv.movingai(RANDOM32, DATA / "random-32-32-10-random-3.scen", 4)
    obs = env.reset()["observation"].view(32, 32)
    grid = torch.as_tensor(read_map(RANDOM32))
    assert bool((obs[grid] == 2).all())
    assert torch.equal(env.grid, grid)


# --------------------------------------------------------------------------- malformed MovingAI files

GOOD_MAP = "type octile\nheight 3\nwidth 4\nmap\n....\n.@..\n....\n"


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_small_good_map_and_crlf(tmp_path):
    grid = read_map(write(tmp_path, "good.map", GOOD_MAP))
    assert grid.tolist() == [[False] * 4, [False, True, False, False], [False] * 4]
    crlf = read_map(write(tmp_path, "crlf.map", GOOD_MAP.replace("\n", "\r\n")))
    assert np.array_equal(grid, crlf)
    other = read_map(write(tmp_path, "chars.map", "type octile\nheight 1\nwidth 7\nmap\n.GS@OTW\n"))
    assert other.tolist() == [[False, False, False, True, True, True, True]]


@pytest.mark.parametrize(
    "text,match",
    [
        ("", r"header needs integer 'height' and 'width'"),
        ("type octile\nwidth 4\nmap\n....\n", r"header needs integer 'height' and 'width'"),
        ("type octile\nheight x\nwidth 4\nmap\n....\n", r"header needs integer 'height' and 'width'"),
        ("type octile extra\nheight 1\nwidth 4\nmap\n....\n", r"malformed header line 1"),
        ("type octile\nheight 2\nwidth 4\nmap\n....\n...\n", r"map row 1 has 3 characters, expected 4"),
        ("type octile\nheight 2\nwidth 4\nmap\n....\n.....\n", r"map row 1 has 5 characters, expected 4"),
        ("type octile\nheight 1\nwidth 4\nmap\n..X.\n", r"unknown map character 'X' at row 0, column 2"),
        ("type octile\nheight 3\nwidth 4\nmap\n....\n....\n", r"expected 3 map rows after 'map', found 2"),
        ("type octile\nheight 1\nwidth 4\n", r"expected 1 map rows after 'map', found 0"),
    ],
)
def test_malformed_map(tmp_path, text, match):
    path = write(tmp_path, "bad.map", text)
    with pytest.raises(ValueError, match=match):
        read_map(path)


SCEN_HEAD = "version 1\n"
SCEN_LINE = "0\tgood.map\t4\t3\t{sx}\t{sy}\t{gx}\t{gy}\t1.0\n"


@pytest.mark.parametrize(
    "text,match",
    [
        ("", r"starts with a 'version' line"),
        ("0\tgood.map\t4\t3\t0\t0\t1\t0\t1.0\n", r"starts with a 'version' line"),
        (SCEN_HEAD, r"no agents in scenario"),
        (SCEN_HEAD + "0\tgood.map\t4\t3\t0\t0\t1\t0\n", r"line 2 has 8 tab-separated columns, expected 9"),
        (SCEN_HEAD + "0 good.map 4 3 0 0 1 0 1.0\n", r"line 2 has 1 tab-separated columns, expected 9"),
        (SCEN_HEAD + "0\tgood.map\t4\t3\t0\ta\t1\t0\t1.0\n", r"line 2: start/goal coordinates must be integers"),
        (
            SCEN_HEAD + SCEN_LINE.format(sx=0, sy=0, gx=1, gy=0) + "0\tgood.map\t4\t3\t0\t1.5\t1\t0\t1.0\n",
            r"line 3: start/goal coordinates must be integers",
        ),
    ],
)
def test_malformed_scen(tmp_path, text, match):
    path = write(tmp_path, "bad.scen", text)
    with pytest.raises(ValueError, match=match):
        read_scen(path)


def test_small_scen_transposes(tmp_path):
    path = write(tmp_path, "good.scen", SCEN_HEAD + SCEN_LINE.format(sx=3, sy=0, gx=0, gy=2))
    starts, goals = read_scen(path)
    assert starts.tolist() == [[0, 3]] and goals.tolist() == [[2, 0]]


@pytest.mark.parametrize(
    "line,match",
    [
        (SCEN_LINE.format(sx=4, sy=0, gx=0, gy=0), r"agent 0 start \(0, 4\) is off the 3x4 grid"),
        (SCEN_LINE.format(sx=0, sy=0, gx=0, gy=3), r"agent 0 goal \(3, 0\) is off the 3x4 grid"),
        (SCEN_LINE.format(sx=1, sy=1, gx=0, gy=0), r"agent 0 start \(1, 1\) is on a block"),
        (SCEN_LINE.format(sx=0, sy=0, gx=1, gy=1), r"agent 0 goal \(1, 1\) is on a block"),
    ],
)
def test_scen_inconsistent_with_map(tmp_path, line, match):
    map_path = write(tmp_path, "good.map", GOOD_MAP)
    scen_path = write(tmp_path, "bad.scen", SCEN_HEAD + line)
    with pytest.raises(ValueError, match=match):
        movingai_instance(map_path, scen_path, 1)
    with pytest.raises(ValueError, match=match):
        MAPFEnv.movingai(map_path, scen_path, 1)


def test_scen_for_another_map_is_refused():
    with pytest.raises(ValueError, match=r"off the 8x8 grid"):
        movingai_instance(EMPTY8, DATA / "empty-16-16-random-1.scen", 32)


def test_movingai_bad_map_reaches_env(tmp_path):
    map_path = write(tmp_path, "bad.map", "type octile\nheight 2\nwidth 4\nmap\n....\n")
    scen_path = write(tmp_path, "good.scen", SCEN_HEAD + SCEN_LINE.format(sx=0, sy=0, gx=1, gy=0))
    with pytest.raises(ValueError, match=r"expected 2 map rows"):
        MAPFEnv.movingai(map_path, scen_path, 1)


# --------------------------------------------------------------------------- seed instances


def is_walled(grid) -> bool:
    grid = np.asarray(grid, dtype=bool)
    return bool(grid[0].all() and grid[-1].all() and grid[:, 0].all() and grid[:, -1].all())


def check_instance(grid, starts, goals):
    """Free, distinct, reachable starts and goals (numpy or torch inputs)."""
    grid = np.asarray(grid, dtype=bool)
    starts, goals = np.asarray(starts), np.asarray(goals)
    n = len(starts)
    assert len({tuple(s) for s in starts.tolist()}) == n, "starts not distinct"
    assert len({tuple(g) for g in goals.tolist()}) == n, "goals not distinct"
    assert not grid[starts[:, 0], starts[:, 1]].any(), "start on a block"
    assert not grid[goals[:, 0], goals[:, 1]].any(), "goal on a block"
    for s, g in zip(starts, goals):
        assert bfs_distance_map(grid, g)[s[0], s[1]] < UNREACHABLE, "goal unreachable"


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_seed_instances_valid_and_walled(n):
    inst = seed_instance(n)
    assert inst.shape == (10, 10) and inst.num_agents == n
    assert inst.grid.dtype == bool
    assert is_walled(inst.grid)
    check_instance(inst.grid, inst.starts, inst.goals)
    assert not (inst.starts == inst.goals).all(-1).any()
    # The first n agents of the largest instance.
    big = seed_instance(4)
    assert np.array_equal(inst.starts, big.starts[:n]) and np.array_equal(inst.goals, big.goals[:n])
    # Re-validating gives the same instance.
    again = validate_instance(inst.grid.astype(int), inst.starts, inst.goals)
    assert np.array_equal(again.grid, inst.grid)


def test_seed_map_doors():
    grid = seed_instance(2).grid
    # The dividing wall on row 4 has one-cell doors at columns 3 and 6.
    assert [c for c in range(10) if not grid[4, c]] == [3, 6]


@pytest.mark.parametrize("n", [0, 5])
def test_seed_instance_agent_count(n):
    with pytest.raises(ValueError, match=r"1 to 4 agents"):
        seed_instance(n)


def test_parse_ascii_map():
    assert parse_ascii_map(["#.", ".@"]).tolist() == [[1, 0], [0, 1]]
    with pytest.raises(ValueError, match=r"'#', '@' or '\.'"):
        parse_ascii_map(["#x"])
    with pytest.raises(ValueError, match=r"ragged"):
        parse_ascii_map(["#.", "."])


def test_instance_pool_checks():
    with pytest.raises(ValueError, match=r"at least one instance"):
        InstancePool([])
    with pytest.raises(ValueError, match=r"same agent count"):
        InstancePool([seed_instance(2), seed_instance(3)])
    small = validate_instance([[0, 0], [0, 0]], [(0, 0), (1, 1)], [(1, 1), (0, 0)])
    with pytest.raises(ValueError, match=r"same grid shape.*pad=True"):
        InstancePool([seed_instance(2), small])


# --------------------------------------------------------------------------- random instances


def sample(count, seed, **kwargs):
    source = RandomInstances(**kwargs, chunk=1)  # generate exactly ``count``
    g = torch.Generator().manual_seed(seed)
    return source.sample(count, g, torch.device("cpu"))


@pytest.mark.parametrize("height,width,n,density", [(10, 10, 3, 0.2), (7, 12, 2, 0.35), (5, 5, 4, 0.1)])
def test_random_instance_properties(height, width, n, density):
    blocked, starts, goals, dist = sample(120, 0, height=height, width=width, num_agents=n, density=density)
    assert blocked.shape == (120, height, width) and blocked.dtype == torch.bool
    assert starts.shape == goals.shape == (120, n, 2) and starts.dtype == torch.long
    assert dist.shape == (120, n, height, width)
    for b in range(120):
        grid = blocked[b].numpy()
        assert is_walled(grid)
        check_instance(grid, starts[b].numpy(), goals[b].numpy())
        cells = {tuple(c) for c in starts[b].tolist()} | {tuple(c) for c in goals[b].tolist()}
        assert len(cells) == 2 * n, "an agent starts on a goal"
    # The BFS fields handed to the env are the true shortest-path distances.
    for b in range(0, 120, 30):
        for i in range(n):
            expected = bfs_distance_map(blocked[b].numpy(), goals[b, i].numpy())
            assert np.array_equal(dist[b, i].numpy(), expected)


@pytest.mark.parametrize("density", [0.0, 0.15, 0.3])
def test_random_density_roughly_right(density):
    blocked, *_ = sample(200, 1, height=10, width=10, num_agents=2, density=density)
    interior = blocked[:, 1:-1, 1:-1].float().mean().item()
    if density == 0.0:
        assert interior == 0.0
    else:
        assert abs(interior - density) < 0.02
    # Not all the same grid.
    assert len({tuple(g.flatten().tolist()) for g in blocked}) > 150 or density == 0.0


def test_random_mixed_sizes_and_densities():
    """min_size / min_density: each map a walled h x w grid in the top-left corner, the rest blocks."""
    blocked, starts, goals, dist = sample(300, 4, height=16, width=12, num_agents=3, density=0.3, min_size=6,
                                          min_density=0.05)
    assert blocked.shape == (300, 16, 12)
    # Each map's sides: one past its last free row and column, then its wall.
    heights = torch.stack([(~b).any(1).nonzero().max() + 2 for b in blocked])
    widths = torch.stack([(~b).any(0).nonzero().max() + 2 for b in blocked])
    assert heights.min() >= 6 and widths.min() >= 6 and heights.max() <= 16 and widths.max() <= 12
    assert len(set(heights.tolist())) > 6 and len(set(widths.tolist())) > 4  # sizes do vary
    densities = []
    for b in range(300):
        h, w = int(heights[b]), int(widths[b])
        assert blocked[b, h - 1:].all() and blocked[b, :, w - 1:].all()  # the wall and the padding
        grid = blocked[b, :h, :w].numpy()
        assert is_walled(grid)
        check_instance(grid, starts[b].numpy(), goals[b].numpy())
        densities.append(blocked[b, 1:h - 1, 1:w - 1].float().mean().item())
    assert min(densities) < 0.1 and max(densities) > 0.25
    for b in range(0, 300, 60):
        for i in range(3):
            assert np.array_equal(dist[b, i].numpy(), bfs_distance_map(blocked[b].numpy(), goals[b, i].numpy()))
    # Without them, the stream is the fixed-size one, draw for draw.
    fixed = sample(20, 4, height=16, width=12, num_agents=3, density=0.3)
    again = sample(20, 4, height=16, width=12, num_agents=3, density=0.3, min_size=None, min_density=None)
    assert all(torch.equal(x, y) for x, y in zip(fixed, again))


@pytest.mark.parametrize("kwargs,match", [
    (dict(min_size=2), r"min_size must be in \[3, 10\]"),
    (dict(min_size=11), r"min_size must be in \[3, 10\]"),
    (dict(min_density=0.5), r"min_density must be in \[0, density=0.2\]"),
    (dict(min_size=4, num_agents=3), r"3 agents need 6 distinct start and goal cells, the 4x4 interior has 4"),
])
def test_random_mixed_sizes_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RandomInstances(**{**dict(height=10, width=10, num_agents=2, density=0.2), **kwargs})


def test_random_instances_reproducible_from_seed():
    a = sample(50, 7, height=8, width=9, num_agents=3, density=0.2)
    b = sample(50, 7, height=8, width=9, num_agents=3, density=0.2)
    c = sample(50, 8, height=8, width=9, num_agents=3, density=0.2)
    for x, y in zip(a, b):
        assert torch.equal(x, y)
    assert not torch.equal(a[0], c[0])


def test_random_source_streams_in_chunks_and_reseeds():
    source = RandomInstances(8, 8, 2, 0.2, chunk=10)
    g = torch.Generator().manual_seed(3)
    first = [source.sample(4, g, torch.device("cpu"))[0] for _ in range(5)]  # crosses chunk boundaries
    for x in first:
        assert x.shape == (4, 8, 8)
    stacked = torch.cat(first)
    assert len({tuple(x.flatten().tolist()) for x in stacked}) == 20  # every instance is new
    source.reseed()
    g = torch.Generator().manual_seed(3)
    again = [source.sample(4, g, torch.device("cpu"))[0] for _ in range(5)]
    assert all(torch.equal(x, y) for x, y in zip(first, again))
    # More at once than one chunk holds.
    big = source.sample(25, g, torch.device("cpu"))
    assert big[0].shape == (25, 8, 8)


def test_random_instances_reachable_at_high_density():
    blocked, starts, goals, dist = sample(100, 2, height=10, width=10, num_agents=3, density=0.45)
    for b in range(100):
        check_instance(blocked[b].numpy(), starts[b].numpy(), goals[b].numpy())
    at_start = dist.flatten(2).gather(2, (starts[..., 0] * 10 + starts[..., 1]).unsqueeze(-1))
    assert bool((at_start < UNREACHABLE).all())


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(density=1.0), r"density must be in \[0, 1\)"),
        (dict(height=2), r"height and width >= 3"),
        (dict(height=4, width=4, num_agents=3), r"3 agents need 6 distinct start and goal cells, the 4x4 interior"),
        (dict(num_agents=0), r"num_agents must be a positive integer"),
        (dict(num_agents=1.5), r"num_agents must be a positive integer"),
    ],
)
def test_random_instances_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RandomInstances(**kwargs)


def test_infeasible_density_raises_instead_of_placing_agents_on_blocks():
    from mapf_torchrl.envs.grid import sample_random_instances

    g = torch.Generator().manual_seed(0)
    with pytest.raises(ValueError, match="lower the density"):
        sample_random_instances(8, 10, 10, 4, 0.95, g)
    blocked, starts, goals = sample_random_instances(64, 10, 10, 4, 0.6, g)
    b = torch.arange(64).unsqueeze(-1)
    assert not bool(blocked[b, starts[..., 0], starts[..., 1]].any())
    assert not bool(blocked[b, goals[..., 0], goals[..., 1]].any())
