"""``benchmarks/make_validation.py`` and ``validate.py``: the committed split is the script's draws, cropped
exactly, and its committed results are read and paired, not played again."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mapf_torchrl.envs import load_instances

from conftest import BENCHMARKS, load_benchmark


def test_cropping_keeps_every_free_cell_and_moves_the_agents_with_the_map():
    val = load_benchmark("make_validation")
    blocked = torch.ones(6, 7, dtype=torch.bool)
    blocked[2:4, 1:5] = False
    blocked[4, 3] = False
    starts, goals = torch.tensor([[2, 1], [4, 3]]), torch.tensor([[3, 4], [2, 2]])
    inst = val.cropped(blocked, starts, goals, "m", 5)
    assert inst.grid.shape == (3, 4) and int((~inst.grid).sum()) == int((~blocked).sum())
    assert inst.starts.tolist() == [[0, 0], [2, 2]] and inst.goals.tolist() == [[1, 3], [0, 1]]
    assert (inst.map_name, inst.seed) == ("m", 5)


def test_the_committed_files_are_the_scripts_draws(monkeypatch):
    val = load_benchmark("make_validation")
    for name, (factory, counts, per_count) in val.SPLITS.items():
        committed = load_instances(BENCHMARKS / "validation" / f"{name}.json.gz")
        assert [i.num_agents for i in committed] == [n for n in counts for _ in range(per_count)]
        assert len({(i.grid.tobytes(), i.starts.tobytes(), i.goals.tobytes()) for i in committed}) == len(committed)
    # The first instances of two of them, drawn again (a source hands out a chunk's first ones whatever the count).
    for name, n in (("val-small", 4), ("val-random", 8)):
        factory, _, _ = val.SPLITS[name]
        monkeypatch.setitem(val.SPLITS, name, (factory, (n,), 3))
        drawn = val.split_instances(name, 20261225)
        committed = [i for i in load_instances(BENCHMARKS / "validation" / f"{name}.json.gz") if i.num_agents == n]
        for a, b in zip(drawn, committed[:3], strict=True):
            assert (a.map_name, a.seed) == (b.map_name, b.seed)
            assert np.array_equal(a.grid, b.grid) and np.array_equal(a.starts, b.starts)
            assert np.array_equal(a.goals, b.goals)


RUNS = BENCHMARKS / "results" / "pogema" / "runs"
BASE, SEED1 = "iql-ft1800-small6ip-w192-mixed", "iql-ft1800-small6ip-w192-mixed-s1"


def test_validate_reads_committed_results_and_pairs_them(capsys):
    """The RESULTS numbers: nothing is played again, and the sum row is the difference of the two sums."""
    load_benchmark("validate").main([str(RUNS / BASE), str(RUNS / SEED1)])
    out = capsys.readouterr().out
    sums = {name: float(line.rsplit("|", 2)[1]) for line in out.splitlines() for name in (BASE, SEED1)
            if line.startswith(f"| `{name}` |")}
    total = next(line for line in out.splitlines() if line.startswith("| sum |"))
    assert float(total.split("|")[4].split("±")[0]) == pytest.approx(sums[SEED1] - sums[BASE], abs=2e-3)
    assert sum(line.startswith("| `val-") for line in out.splitlines()) == 15  # 3 + 6 + 6 cells, paired


def test_validate_refuses_what_is_not_a_run_in_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit, match=f"error: {tmp_path} is neither a run directory"):
        load_benchmark("validate").main([str(tmp_path), "rule"])
    with pytest.raises(SystemExit, match="share a directory name"):
        load_benchmark("validate").main(["rule", "rule"])
