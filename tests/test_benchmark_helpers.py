"""The summaries the benchmarks share (mapf_torchrl.metrics) and the atomic JSON writer (mapf_torchrl.utils)."""

from __future__ import annotations

import json
import math

from mapf_torchrl.metrics import finite, first_reaching, format_mean_std, mean_std, median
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
