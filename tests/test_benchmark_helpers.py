"""The summaries the benchmarks share (mapf_torchrl.metrics), why an episode failed, and the atomic JSON writer."""

from __future__ import annotations

import json
import math

import torch

from mapf_torchrl.envs.dynamics import STAY, resolve_moves
from mapf_torchrl.metrics import (
    MOVE_OUTCOMES,
    finite,
    first_reaching,
    format_mean_std,
    loop_period,
    mean_std,
    median,
    move_outcomes,
    wait_conventions,
)
from mapf_torchrl.utils import write_json_atomic


def test_summaries_skip_none_and_nan():
    values = [1.0, None, math.nan, 3.0]
    assert finite(values) == [1.0, 3.0]
    assert mean_std(values) == (2.0, math.sqrt(2.0), 2)  # sample standard deviation, as statistics.stdev
    assert format_mean_std(values) == "2.000 ± 1.414"
    assert format_mean_std([0.5], digits=2) == "0.50"
    assert format_mean_std([None, math.nan]) == "–"
    assert mean_std([])[2] == 0 and math.isnan(mean_std([])[0])
    assert median([3, None, 1, 2]) == 2
    assert math.isnan(median([None]))


def test_first_reaching_reads_a_learning_curve():
    curve = [{"frames": 1, "success_rate": 0.5, "soc_ratio": 1.0},
             {"frames": 2, "success_rate": 1.0, "soc_ratio": 1.3},
             {"frames": 3, "success_rate": 1.0, "soc_ratio": None},
             {"frames": 4, "success_rate": 1.0, "soc_ratio": 1.05}]
    assert first_reaching(curve)["frames"] == 2
    assert first_reaching(curve, max_soc_ratio=1.10)["frames"] == 4
    assert first_reaching(curve, max_soc_ratio=1.0) is None
    assert first_reaching([]) is None


def test_write_json_atomic_writes_strict_json(tmp_path):
    path = tmp_path / "sub" / "out.json"
    write_json_atomic(path, {"x": math.nan, "rows": [(1, 2)], "path": tmp_path})
    text = path.read_text()
    assert text.endswith("\n") and "NaN" not in text
    assert json.loads(text) == {"x": None, "rows": [[1, 2]], "path": str(tmp_path)}
    assert [p.name for p in path.parent.iterdir()] == ["out.json"]  # no temp file left behind


def test_move_outcomes_name_each_kind_of_move():
    blocked = torch.zeros(5, 5, dtype=torch.bool)
    blocked[0, 4] = True
    # up 0, down 1, right 2, left 3, stay 4
    cells_actions = [((0, 0), 2), ((0, 1), 3),  # a swap
                     ((2, 0), 2), ((2, 2), 3),  # both into (2, 1)
                     ((4, 4), 4), ((4, 3), 2),  # into an agent staying on its goal
                     ((1, 4), 0),  # into the block
                     ((4, 0), 4), ((3, 0), 1),  # into an agent that stays off its goal
                     ((3, 2), 2), ((3, 3), 2)]  # following an agent that moves, which moves into a free cell
    positions = torch.tensor([c for c, _ in cells_actions])
    actions = torch.tensor([a for _, a in cells_actions])
    at_goal = torch.zeros(len(actions), dtype=torch.bool)
    at_goal[4] = True
    kinds = [MOVE_OUTCOMES[k] for k in move_outcomes(positions, actions, at_goal, blocked)]
    assert kinds == ["swap", "swap", "same cell", "same cell", "stays", "into an agent on its goal", "into a block",
                     "stays", "into a staying agent", "into a moving agent", "free"]


def test_move_outcomes_agree_with_the_classic_rule():
    """Random states: the outcomes that cancel a move under the classic rule never move, a free move always does."""
    g = torch.Generator().manual_seed(0)
    B, n, H, W = 512, 6, 4, 4
    blocked = torch.rand(B, H, W, generator=g) < 0.2
    cells = torch.stack([torch.randperm(H * W, generator=g)[:n] for _ in range(B)])
    blocked.view(B, -1).scatter_(1, cells, False)
    positions = torch.stack([cells // W, cells % W], -1)
    actions = torch.randint(0, 5, (B, n), generator=g)
    kinds = move_outcomes(positions, actions, torch.rand(B, n, generator=g) < 0.3, blocked)
    moved = (resolve_moves(positions, actions, blocked)[0] != positions).any(-1)
    index = {k: i for i, k in enumerate(MOVE_OUTCOMES)}
    for kind in ("stays", "into a block", "swap", "same cell", "into an agent on its goal", "into a staying agent"):
        assert not moved[kinds == index[kind]].any(), kind
    assert moved[kinds == index["free"]].all()
    assert all((kinds == i).any() for i in index.values())  # every kind occurs


def test_loop_period_finds_deadlocks_and_livelocks():
    start, a, b = [0, 0], [0, 1], [0, 2]

    def path(*cells):
        return torch.tensor([[c] for c in cells])  # (T + 1, n = 1, 2)

    assert int(loop_period(path(start, a, a, a))) == 1  # the last two steps stand still
    assert int(loop_period(path(start, a, b, a, b))) == 2  # (b, a) came two steps before
    assert int(loop_period(path(start, a, b))) == 0
    assert int(loop_period(path(start, a, a))) == 0  # (a, a) is new: the step before came from start
    both = torch.stack([path(start, a, a, a), path(start, a, b, a, a)[1:]])  # a batch of two
    assert loop_period(both).tolist() == [1, 0]


def test_wait_conventions_count_who_waits_beside_whom():
    # Step 0: agent 1 waits beside agent 0 (a lower index, less far to go); agent 2 waits alone (none within 2);
    # agent 0 moves. Step 1: agent 0 waits beside agent 1 (higher index, as far to go); agent 2 waits on its goal.
    positions = torch.tensor([[[0, 0], [0, 1], [5, 5]], [[1, 0], [1, 2], [5, 5]]])
    actions = torch.tensor([[1, STAY, STAY], [STAY, 1, STAY]])
    at_goal = torch.tensor([[False, False, False], [False, False, True]])
    to_go = torch.tensor([[2.0, 3.0, 4.0], [3.0, 3.0, 0.0]])
    assert wait_conventions(positions, actions, at_goal, to_go) == {
        "waits": 2, "neighbour_lower_index": 1, "neighbour_higher_index": 1, "waiter_further": 1,
        "waiter_nearer": 0, "equal_distance": 1}
    assert wait_conventions(positions, actions, at_goal, to_go, radius=0)["waits"] == 0
