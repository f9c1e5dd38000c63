"""``benchmarks/crowd_screen.py``: play-time variants of one run on the validation split's crowded cells."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import pytest
import torch

from conftest import load_benchmark

ROOT = Path(__file__).resolve().parent.parent
RUN = ROOT / "benchmarks" / "results" / "pogema" / "runs" / "iql-ft1800-small6ip-w192-mixed"
SCREEN = ROOT / "benchmarks" / "results" / "crowd_screen"


def test_the_committed_screen_is_read_and_paired(capsys):
    """The committed variants are read, not played; the table's difference is the difference of the sums."""
    load_benchmark("crowd_screen").main([str(RUN), "--set", "model.max_neighbours=4"])
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| `model.max_neighbours=4`"))
    data = {n: json.loads((SCREEN / f"{n}.json").read_text()) for n in ("base", "max_neighbours=4")}
    assert data["base"]["run"] == data["max_neighbours=4"]["run"] == RUN.relative_to(ROOT).as_posix()
    sums = {n: sum(statistics.fmean(v) for v in d["cells"].values()) for n, d in data.items()}
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[-3] == f"{sums['max_neighbours=4']:.3f}"
    assert cells[-2].startswith(f"{sums['max_neighbours=4'] - sums['base']:+.3f} ± ")


@pytest.mark.parametrize("args, message", [
    (["--set", "model.hidden=[64]"], "model.hidden: not a play option"),
    (["--set", "model.max_neighbours"], "give KEY=VALUE"),
    (["--set", "model.max_neighbours=0"], "model.max_neighbours=0: must be >= 1"),
    (["--ensemble", "nowhere,nowhere"], "no such run directory"),
    (["--ensemble", str(RUN)], "make an ensemble of two runs or more, not 1"),
])
def test_refusals_come_before_anything_is_played(args, message, tmp_path):
    with pytest.raises(SystemExit, match=f"^error: .*{message}"):
        load_benchmark("crowd_screen").main([str(RUN), *args, "--out", str(tmp_path)])
    assert list(tmp_path.iterdir()) == []


def test_an_ensemble_of_one_network_plays_as_that_network():
    from mapf_torchrl.runs import load_run

    run = load_run(RUN)
    twice = load_benchmark("crowd_screen").variant_player(run, "ensemble", f"{RUN},{RUN}")
    env = run.make_env(num_envs=3, seed=5)
    td = env.reset()
    alone = run.make_actor(env)(td.clone())
    both = twice.make_actor(env)(td.clone())
    assert torch.allclose(both["agents", "action_value"], alone["agents", "action_value"], atol=1e-6)
    assert torch.equal(both["agents", "action"], alone["agents", "action"])


def _screen(root: Path, name: str, run: str, cells: dict[str, list[float]]) -> None:
    root.mkdir(exist_ok=True)
    (root / f"{name}.json").write_text(json.dumps({
        "run": run, "variant": name, "kind": "base" if name == "base" else "set", "value": f"model.{name}",
        "cells": cells, "wall_s": 1.0, "command": f"crowd_screen.py {run}", "commit": "0000000", "date": "2026-12-25",
        "machine": "test"}))


def test_the_gains_table_pairs_each_network_with_its_own_base(tmp_path):
    """One row per network; each variant's difference is from that network as trained, not from another's."""
    tables = load_benchmark("tables")
    _screen(tmp_path / "a", "base", "runs/a", {"x 32": [1, 0, 0, 0], "y 64": [0, 0]})
    _screen(tmp_path / "a", "max_neighbours=4", "runs/a", {"x 32": [1, 1, 1, 0], "y 64": [1, 0]})
    _screen(tmp_path / "b", "base", "runs/b", {"x 32": [1, 1, 1, 1], "y 64": [1, 1]})
    _screen(tmp_path / "b", "max_neighbours=4", "runs/b", {"x 32": [1, 1, 1, 1], "y 64": [0, 1]})
    text = tables.crowd_screen_gains((("net a", tmp_path / "a"), ("net b", tmp_path / "b")), ("max_neighbours=4",))
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")[1:]]
            for line in text.splitlines() if line.startswith("| net")}
    assert rows["net a"][0] == "0.250" and rows["net a"][1].startswith("1.250 (+1.000 ± ")
    assert rows["net b"][0] == "2.000" and rows["net b"][1].startswith("1.500 (-0.500 ± ")
    (tmp_path / "b" / "max_neighbours=4.json").unlink()
    with pytest.raises(SystemExit, match="max_neighbours=4: no such variant"):
        tables.crowd_screen_gains((("net b", tmp_path / "b"),), ("max_neighbours=4",))
