"""``python -m mapf_torchrl.evaluate`` on a finished run and ``python -m mapf_torchrl.compare`` on a multirun."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import refused_in_process, run_cli, run_in_process, tiny
from mapf_torchrl import compare as C
from mapf_torchrl.evaluation import OptimumCache
from mapf_torchrl.planners import Plan, chain_plans, reference_plan, validate_plan
from mapf_torchrl.reporting import paired_soc, reference_note, summarize_rows

METRICS = ("success_rate", "sum_of_costs", "optimal_sum_of_costs", "soc_ratio", "makespan", "collisions_per_episode")


def evaluate_dirs(run_dir: Path) -> set[Path]:
    return {p for p in (run_dir / "evaluate").glob("*") if p.is_dir()} if (run_dir / "evaluate").is_dir() else set()


# --------------------------------------------------------------------------------------------- references


def crowded_instance(n=12, size=16, seed=0):
    """``n`` agents with random distinct starts and goals on an empty ``size``² grid."""
    cells = np.random.default_rng(seed).choice(size * size, 2 * n, replace=False)
    rc = np.stack([cells // size, cells % size], -1)
    return np.zeros((size, size), dtype=np.int64), rc[:n], rc[n:]


def test_reference_falls_back_to_lacam_where_cbs_times_out():
    grid, starts, goals = crowded_instance()
    # 1 µs ends CBS before its first node (12 agents need 11 nodes); LaCAM gets its own 10 s
    assert not OptimumCache(1e-6)(grid, starts, goals).solved
    cache = OptimumCache(1e-6, fallback="lacam")
    plan = cache(grid, starts, goals)
    assert plan.solved and plan.algorithm == "lacam" and not plan.optimal
    validate_plan(grid, starts, goals, plan.paths)
    assert cache(grid, starts, goals) is plan  # cached
    assert OptimumCache(10.0, fallback="lacam")(grid, starts, goals).algorithm == "cbs"  # CBS first where it finishes


def test_reference_plans_persist_in_the_plan_cache(tmp_path, monkeypatch):
    """With cache_dir, a second OptimumCache (another evaluation) reads the plans the first one wrote."""
    import mapf_torchrl.evaluation as E

    grid, starts, goals = crowded_instance(n=4, size=8)
    first = OptimumCache(1e-6, fallback="lacam", cache_dir=tmp_path)(grid, starts, goals)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cbs-1e-06s", "lacam-10s"]  # the benchmark's layout
    monkeypatch.setattr(E, "solve", lambda *a, **k: pytest.fail("planned again"))
    again = OptimumCache(1e-6, fallback="lacam", cache_dir=tmp_path)(grid, starts, goals)
    assert (again.status, again.algorithm, again.sum_of_costs) == (first.status, first.algorithm, first.sum_of_costs)
    assert again.paths == [[list(c) for c in p] for p in first.paths]


def test_metrics_count_each_reference():
    row = dict(success=True, isr=1.0, soc=12, makespan=6, collisions=0, density=0.0)
    rows = [{**row, "opt_soc": 10, "opt_makespan": 5, "reference": "cbs"},
            {**row, "opt_soc": 12, "opt_makespan": 6, "reference": "lacam"},
            {**row, "opt_soc": None, "opt_makespan": None, "reference": None}]
    m = summarize_rows(rows)
    assert m["optimal_solved"] == pytest.approx(1 / 3) and m["reference_solved"] == pytest.approx(2 / 3)
    assert m["soc_ratio"] == pytest.approx((1.2 + 1.0) / 2)
    assert reference_note(m) == " | reference: CBS 33%, lacam 33%, none 33%"
    assert reference_note(summarize_rows(rows[:1])) == ""


def test_paired_soc_compares_two_policies_on_the_instances_both_solved():
    row = dict(isr=1.0, makespan=6, collisions=0, density=0.0, opt_makespan=5, reference="cbs")
    mine = [{**row, "instance": "a", "success": True, "soc": 11, "opt_soc": 10},
            {**row, "instance": "b", "success": True, "soc": 30, "opt_soc": 20},  # the other failed it
            {**row, "instance": "c", "success": True, "soc": 12, "opt_soc": None},  # no reference
            {**row, "instance": "d", "success": False, "soc": 0, "opt_soc": 10}]
    other = [{**row, "instance": "d", "success": True, "soc": 10, "opt_soc": 10},
             {**row, "instance": "a", "success": True, "soc": 10, "opt_soc": 10},  # order does not matter
             {**row, "instance": "b", "success": False, "soc": 0, "opt_soc": 20},
             {**row, "instance": "c", "success": True, "soc": 12, "opt_soc": None}]
    one = paired_soc(mine, other)
    assert one["episodes"] == 1 and one["soc_ratio"] == pytest.approx(1.1) and one["other_soc_ratio"] == 1.0
    assert math.isnan(one["difference_se"]), "no spread from one instance"
    assert summarize_rows(mine)["soc_ratio"] == pytest.approx((1.1 + 1.5) / 2), "the plain mean takes b in"
    none = paired_soc(mine, other[2:])
    assert none["episodes"] == 0 and math.isnan(none["soc_ratio"]) and math.isnan(none["difference_se"])
    # two instances both solved, differences 0.1 and 0.3: mean 0.2, sample std 0.1414, standard error 0.1
    other[2] = {**row, "instance": "b", "success": True, "soc": 24, "opt_soc": 20}
    two = paired_soc(mine, other)
    assert two["episodes"] == 2 and two["soc_ratio"] - two["other_soc_ratio"] == pytest.approx(0.2)
    assert two["difference_se"] == pytest.approx(0.1)


def test_reference_note_never_rounds_a_share_to_0_or_100_percent():
    rows = [{"reference": "cbs"}] * 999 + [{"reference": None}]
    assert reference_note({"rows": rows}) == " | reference: CBS >99%, none <1%"
    rows = [{"reference": "cbs"}] * 199 + [{"reference": "lacam"}]  # 99.5 % and 0.5 %
    assert reference_note({"rows": rows}) == " | reference: CBS >99%, lacam <1%"
    rows = [{"reference": "cbs"}] * 3 + [{"reference": "lacam"}]
    assert reference_note({"rows": rows}) == " | reference: CBS 75%, lacam 25%"


def test_reference_chain_goes_on_only_where_there_may_still_be_a_plan():
    """One chain serves OptimumCache and the benchmark: the next planner where no plan was found, none after a
    plan or a proof that there is none; each step solves all its items by planner at once."""
    solved = Plan("optimal", "cbs", "", 0.0, 2, 1, [[(0, 0)]])
    outcome = {"a": solved, "b": Plan("timeout", "cbs", "", 0.0), "c": Plan("infeasible", "exhaustive", "", 0.0)}
    calls = []

    def solve_group(items, algorithm, step):
        calls.append((step, algorithm, items))
        return [outcome[names[k]] if algorithm == "first" else Plan("feasible", "lacam", "", 0.0, 3, 2, [[(0, 0)]])
                for k in items]

    names = ["a", "b", "c", "b"]
    chains = [("first", "second")] * 3 + [("first",)]
    out = chain_plans(chains, solve_group)
    assert calls == [(0, "first", [0, 1, 2, 3]), (1, "second", [1])]
    assert out[0] is solved and out[1].algorithm == "lacam" and out[2].status == "infeasible"
    assert out[3].status == "timeout"  # its chain has no second planner
    assert chain_plans([()], solve_group) == [None]
    grid, starts, goals = crowded_instance()
    plan = reference_plan(grid, starts, goals, ("cbs", "lacam"), time_limit=(1e-6, 10.0))
    assert plan.solved and plan.algorithm == "lacam"
    with pytest.raises(ValueError, match="2 limits for the 1 planners"):
        reference_plan(grid, starts, goals, ("cbs",), time_limit=(1.0, 2.0))


def test_unknown_reference_fallback_is_a_value_error():
    with pytest.raises(ValueError, match="reference_fallback='nope'.*lacam"):
        OptimumCache(1.0, fallback="nope")
    with pytest.raises(ValueError, match="other than CBS"):
        OptimumCache(1.0, fallback="cbs")


# --------------------------------------------------------------------------------------------- evaluate


@pytest.mark.parametrize(
    "args,seed,env_kind",
    [
        (["episodes=4", "seed=123"], 123, "random"),  # held-out random 10x10 instances of another stream
        (["episodes=2", "env=seed_2", "gif=false"], None, "seed"),  # another env option with the same grid size
        (["episodes=4", "loop_break=true", "loop_escape=distance"], None, "random"),  # the history-aware policy
    ],
    ids=["random_seed123", "env_seed_2", "loop_break"],
)
def test_evaluate_reloads_the_checkpoint_and_writes_its_files(trained_run, tmp_path, args, seed, env_kind):
    run = trained_run.run_dir
    proc = run_in_process("evaluate", f"run_dir={run}", *args, cwd=tmp_path)
    assert "Traceback" not in proc.stderr
    summary = proc.stdout.strip().splitlines()[-1]
    out = Path(summary.split("|")[-1].strip())  # the summary line ends with the output dir
    assert out.parent == run / "evaluate" and out.is_dir(), summary
    result = json.loads((out / "eval.json").read_text())
    for key in METRICS:
        assert key in result, f"evaluate eval.json lacks {key}"
    assert result["episodes"] == int(args[0].split("=")[1])
    assert result["env"]["kind"] == env_kind
    assert result["frames"] == 2048
    if seed is not None:
        assert result["seed"] == seed
    assert result["loop_break"] == ("loop_break=true" in args)
    assert result["loop_escape"] == ("distance" if "loop_escape=distance" in args else None)
    assert 0.0 <= result["success_rate"] <= 1.0 and result["optimal_sum_of_costs"] > 0
    assert (out / "soc_ratio_hist.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "rollout.gif").is_file() == ("gif=false" not in args)
    assert not (tmp_path / "outputs").exists(), "evaluate writes only below the run dir"
    # The training run itself is left untouched.
    assert json.loads((run / "eval.json").read_text())["frames"] == 2048


@pytest.mark.parametrize("case", ["missing_run_dir", "corrupt_checkpoint", "agent_count_mismatch", "no_run_dir",
                                  "zero_episodes", "density_out_of_range", "shield_on_a_joint_run"])
def test_evaluate_bad_input_is_one_error_line(trained_run, tmp_path, case):
    if case == "missing_run_dir":
        target = tmp_path / "no_such_run"
        args, needles = [f"run_dir={target}"], ("run_dir=", "no_such_run")
    elif case == "corrupt_checkpoint":
        target = tmp_path / "garbled"
        target.mkdir()
        (target / "config.yaml").write_text((trained_run.run_dir / "config.yaml").read_text())
        (target / "checkpoint.pt").write_bytes(b"not a checkpoint at all" * 8)
        args, needles = [f"run_dir={target}"], ("garbled", "corrupt")
    elif case == "agent_count_mismatch":  # trained with 2 agents: another joint action space
        args, needles = [f"run_dir={trained_run.run_dir}", "env=seed_3", "episodes=1"], ("2 agents",)
    elif case == "zero_episodes":  # declared ranges, checked before Hydra creates <run_dir>/evaluate/…
        args, needles = [f"run_dir={trained_run.run_dir}", "episodes=0"], ("episodes=0: must be >= 1",)
    elif case == "density_out_of_range":
        args, needles = [f"run_dir={trained_run.run_dir}", "density=1.5"], ("density=1.5: must be in [0, 1)",)
    elif case == "shield_on_a_joint_run":  # the trained run is the joint dqn: no per-agent Q-values to order
        args, needles = [f"run_dir={trained_run.run_dir}", "shield=pibt", "episodes=1"], ("per-agent",)
    else:
        args, needles = [], ("run_dir",)
    before = evaluate_dirs(trained_run.run_dir)
    if case in ("missing_run_dir", "no_run_dir", "zero_episodes", "density_out_of_range"):  # before Hydra
        proc = refused_in_process("evaluate", *args, cwd=tmp_path)
    else:
        proc = run_in_process("evaluate", *args, cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, proc.stderr[-3000:]
    assert any(n in errors[0] for n in needles), errors[0]
    if case == "missing_run_dir":
        assert not target.exists(), "evaluate must not create the missing run dir"
    assert not any((p / "eval.json").exists() for p in evaluate_dirs(trained_run.run_dir) - before)
    if case in ("zero_episodes", "density_out_of_range"):
        assert evaluate_dirs(trained_run.run_dir) == before, "no output dir for a value out of range"


# --------------------------------------------------------------------------------------------- compare


def test_multirun_heuristics_then_compare(tmp_path):
    sweep = tmp_path / "multi"
    run_cli("train", "--multirun", "heuristic=none,manhattan", "seed=0,1", "env=tiny_4x4",
            *tiny("total_frames=1024", "gif=false"), f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    results = [json.loads(p.read_text()) for p in sorted(sweep.glob("*/eval.json"))]
    assert sorted((r["heuristic"], r["seed"]) for r in results) == [
        ("manhattan", 0), ("manhattan", 1), ("none", 0), ("none", 1)]

    proc = run_cli("compare", str(sweep), cwd=tmp_path)
    assert "Traceback" not in proc.stderr
    for name in ("compare.md", "compare.csv"):
        assert (sweep / name).is_file() and (sweep / name).read_text().strip()
    assert (sweep / "compare_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = {r["group"]: r for r in csv.DictReader((sweep / "compare.csv").open())}
    assert sorted(rows) == ["heuristic=manhattan", "heuristic=none"]
    for group, row in rows.items():
        assert int(row["seeds"]) == 2
        heuristic = group.split("=")[1]
        finals = [r["success_rate"] for r in results if r["heuristic"] == heuristic]
        assert math.isclose(float(row["success_rate_mean"]), sum(finals) / 2)
        for col in ("success_rate", "soc_ratio", "frames_to_success", "wall_s_to_success"):
            assert {f"{col}_mean", f"{col}_std"} <= set(row)
    md = (sweep / "compare.md").read_text()
    assert "heuristic=none" in md and "heuristic=manhattan" in md and "±" in md


def _fake_job(root: Path, num: int, heuristic: str, seed: int, curve: list[tuple[int, float, float]], soc: float):
    job = root / str(num)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"heuristic={heuristic}", f"seed={seed}"]))
    points = [{"frames": f, "wall_time_s": w, "success_rate": s} for f, w, s in curve]
    result = {"success_rate": curve[-1][2], "soc_ratio": soc, "heuristic": heuristic, "seed": seed, "curve": points}
    (job / "eval.json").write_text(json.dumps(result))
    return job


def test_compare_aggregates_mean_std_over_seeds(tmp_path):
    """Known numbers: mean ± std per heuristic, and frames/wall time to the first 100 % evaluation."""
    _fake_job(tmp_path, 0, "bfs", 0, [(1000, 1.0, 0.5), (2000, 2.0, 1.0), (3000, 3.0, 1.0)], 1.2)
    _fake_job(tmp_path, 1, "bfs", 1, [(1000, 1.5, 1.0), (2000, 3.0, 1.0), (3000, 4.5, 1.0)], 1.0)
    _fake_job(tmp_path, 2, "none", 0, [(1000, 1.0, 0.0), (2000, 2.0, 0.5), (3000, 3.0, 0.5)], 1.5)
    job = _fake_job(tmp_path, 3, "none", 1, [(1000, 1.0, 0.0), (2000, 2.0, 1.0), (3000, 3.0, 1.0)], 1.1)
    # An evaluate/ output inside a run dir is not a training job and must be ignored.
    (job / "evaluate" / "2026-01-01_00-00-00").mkdir(parents=True)
    (job / "evaluate" / "2026-01-01_00-00-00" / "eval.json").write_text(json.dumps({"success_rate": 0.0}))

    C.main([str(tmp_path)])
    rows = {r["group"]: r for r in csv.DictReader((tmp_path / "compare.csv").open())}
    assert sorted(rows) == ["heuristic=bfs", "heuristic=none"]
    bfs, none = rows["heuristic=bfs"], rows["heuristic=none"]
    assert int(bfs["seeds"]) == 2 and int(none["seeds"]) == 2
    assert float(bfs["success_rate_mean"]) == 1.0 and float(bfs["success_rate_std"]) == 0.0
    assert math.isclose(float(bfs["soc_ratio_mean"]), 1.1) and math.isclose(float(bfs["soc_ratio_std"]), 0.1)
    assert float(bfs["frames_to_success_mean"]) == 1500.0 and float(bfs["frames_to_success_std"]) == 500.0
    assert float(bfs["wall_s_to_success_mean"]) == 1.75
    assert float(none["success_rate_mean"]) == 0.75
    assert float(none["frames_to_success_mean"]) == 2000.0 and int(none["frames_to_success_n"]) == 1
    md = (tmp_path / "compare.md").read_text()
    assert "1500 ± 500" in md and "(1/2)" in md
    assert (tmp_path / "compare_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_on_a_missing_dir_is_one_error_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        C.main([str(tmp_path / "nope")])
    assert info.value.code != 0
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
