"""``python -m mapf_torchrl.train`` from outside: outputs, determinism, signals, resume, bad input, sweeps, learning."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import shutil
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import torch
import yaml

from conftest import TRAINED_RUN_ARGS, compose_train, popen_cli, refused_in_process, run_cli, run_in_process, tiny
from mapf_torchrl import builders as B
from mapf_torchrl.config import TrainConfig
from mapf_torchrl.train import train

EVAL_KEYS = ("success_rate", "sum_of_costs", "optimal_sum_of_costs", "soc_ratio", "makespan",
             "collisions_per_episode", "frames", "wall_time_s")
WALL_TIME_KEYS = {"wall_time_s", "eval_s"}


def scalars(run_dir: Path) -> Path:
    return run_dir / "logs" / "metrics" / "scalars"


def csv_rows(path: Path) -> list[tuple[int, float]]:
    """The (step, value) rows of a TorchRL CSVLogger file."""
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            step, value = line.split(",")[:2]
            rows.append((int(float(step)), float(value)))
    return rows


def without_wall_time(result: dict) -> dict:
    out = {k: v for k, v in result.items() if k not in WALL_TIME_KEYS}
    out["curve"] = [{k: v for k, v in p.items() if k not in WALL_TIME_KEYS} for p in result.get("curve", [])]
    return out


def assert_no_traceback(proc_stderr: str) -> None:
    assert "Traceback" not in proc_stderr, proc_stderr[-3000:]


# --------------------------------------------------------------------------------------------- outputs


def test_run_writes_its_files_into_the_hydra_run_dir(trained_run):
    run = trained_run.run_dir
    assert run.is_relative_to(trained_run.cwd / "outputs"), "the default run dir is relative to the caller's cwd"
    for name in ("config.yaml", "checkpoint.pt", "eval.json", "learning_curve.png", "rollout.gif"):
        assert (run / name).is_file(), f"{name} missing in {run}"
    assert (run / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (run / "rollout.gif").read_bytes()[:4] == b"GIF8"

    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["env"]["kind"] == "random" and saved["total_frames"] == 2048 and saved["seed"] == 0
    assert set(saved) >= {f.name for f in dataclasses.fields(TrainConfig)}

    for group, name in (("train", "loss"), ("train", "epsilon"), ("train", "return"), ("eval", "success_rate"),
                        ("eval", "soc_ratio"), ("time", "wall_s"), ("time", "frames_per_s")):
        path = scalars(run) / group / f"{name}.csv"
        assert path.is_file() and csv_rows(path), f"{path} missing or empty"
    assert [s for s, _ in csv_rows(scalars(run) / "train" / "loss.csv")] == [512, 1024, 1536, 2048]
    assert [s for s, _ in csv_rows(scalars(run) / "eval" / "success_rate.csv")] == [1024, 2048]

    result = json.loads((run / "eval.json").read_text())
    for key in EVAL_KEYS:
        assert key in result, f"eval.json lacks {key}"
    assert result["frames"] == 2048
    assert 0.0 <= result["success_rate"] <= 1.0
    assert result["optimal_sum_of_costs"] > 0 and result["wall_time_s"] > 0
    assert [p["frames"] for p in result["curve"]] == [1024, 2048]

    ckpt = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ckpt["counters"]["frames"] == 2048 and ckpt["counters"]["updates"] == 4

    lines = [line for line in trained_run.proc.stdout.splitlines() if line.strip()]
    assert lines[-1].startswith("done: 2048 frames") and str(run) in lines[-1], "one-line summary at the end"
    assert_no_traceback(trained_run.proc.stderr)
    assert sorted(p.name for p in trained_run.cwd.iterdir()) == ["outputs"], "nothing else lands in the cwd"


def test_same_seed_same_config_gives_identical_metrics(trained_run, tmp_path):
    run_in_process("train", *TRAINED_RUN_ARGS, f"hydra.run.dir={tmp_path / 'again'}", cwd=tmp_path)
    a, b = trained_run.run_dir, tmp_path / "again"
    for group in ("train", "eval"):
        names = sorted(p.name for p in (scalars(a) / group).glob("*.csv"))
        assert names == sorted(p.name for p in (scalars(b) / group).glob("*.csv"))
        for name in names:
            assert (scalars(a) / group / name).read_text() == (scalars(b) / group / name).read_text(), f"{group}/{name}"
    ra, rb = (json.loads((d / "eval.json").read_text()) for d in (a, b))
    assert json.dumps(without_wall_time(ra), sort_keys=True) == json.dumps(without_wall_time(rb), sort_keys=True)
    wa, wb = (torch.load(d / "checkpoint.pt", weights_only=True)["actor"] for d in (a, b))
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


# --------------------------------------------------------------------------------------------- signals


def start_until_first_batch(tmp_path: Path, run_dir: Path, *extra: str):
    """Start a long training and wait until its first metrics row is on disk (the signal handlers are set)."""
    out, err = open(tmp_path / "stdout.txt", "w"), open(tmp_path / "stderr.txt", "w")
    proc = popen_cli("train", "env=tiny_4x4", *tiny("total_frames=100000000", "gif=false"),
                     f"hydra.run.dir={run_dir}", *extra, cwd=tmp_path, stdout=out, stderr=err)
    first = scalars(run_dir) / "train" / "epsilon.csv"
    deadline = time.monotonic() + 120
    while not (first.is_file() and first.read_text().strip()):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            stderr = (tmp_path / "stderr.txt").read_text()[-3000:]
            pytest.fail(f"training ended or stalled before its first batch:\n{stderr}")
        time.sleep(0.1)
    return proc, out, err


def interrupt(tmp_path: Path, run_dir: Path, signum: int) -> tuple[int, str]:
    proc, out, err = start_until_first_batch(tmp_path, run_dir)
    proc.send_signal(signum)
    try:
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        out.close(), err.close()
    return code, (tmp_path / "stderr.txt").read_text()


def assert_clean_interrupt(run_dir: Path, code: int, stderr: str, signum: int) -> dict:
    """Exit 0, no traceback, the hint to resume, and a checkpoint taken after the last logged batch."""
    assert code == 0, stderr[-3000:]
    assert_no_traceback(stderr)
    assert f"{signal.Signals(signum).name}: checkpoint written" in stderr
    assert f"resume={run_dir}" in stderr
    counters = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=True)["counters"]
    assert 0 < counters["frames"] < 100_000_000 and counters["frames"] % 512 == 0
    steps = [s for s, _ in csv_rows(scalars(run_dir) / "train" / "epsilon.csv")]
    assert steps[-1] == counters["frames"], "the checkpoint is taken after the last logged batch"
    return counters


def test_sigterm_writes_a_checkpoint_and_exits_cleanly(tmp_path):
    run_dir = tmp_path / "run"
    code, stderr = interrupt(tmp_path, run_dir, signal.SIGTERM)
    assert_clean_interrupt(run_dir, code, stderr, signal.SIGTERM)


def test_sigint_then_resume_continues_counters_and_csvs_to_exactly_total_frames(tmp_path):
    run_dir = tmp_path / "run"
    code, stderr = interrupt(tmp_path, run_dir, signal.SIGINT)
    before = assert_clean_interrupt(run_dir, code, stderr, signal.SIGINT)
    frames = before["frames"]
    # A crash between logging and checkpointing leaves rows past the checkpoint; resume must drop them.
    stale = 12345.0
    for path in scalars(run_dir).rglob("*.csv"):
        with path.open("a") as f:
            f.write(f"{frames + 512},{stale}\n")

    # Not a multiple of frames_per_batch=512: the run rounds up to the next batch, F + 1024.
    total = frames + 1000
    proc = run_in_process("train", f"resume={run_dir}", f"total_frames={total}",
                   f"hydra.run.dir={tmp_path / 'resume_hydra'}", cwd=tmp_path)
    assert_no_traceback(proc.stderr)
    expected = frames + 1024
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["frames"] == expected
    assert result["updates"] == before["updates"] + 2  # updates_per_batch=1, two more batches
    assert result["train_episodes"] >= before["train_episodes"]
    assert result["wall_time_s"] >= before["wall_time_s"]
    after = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=True)["counters"]
    assert after["frames"] == expected
    saved = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert saved["resume"] is None and saved["total_frames"] == 100_000_000, "config.yaml stays the original run's"

    for group in ("train", "eval", "time"):
        files = sorted((scalars(run_dir) / group).glob("*.csv"))
        assert files, group
        for path in files:
            rows = csv_rows(path)
            steps = [s for s, _ in rows]
            assert steps == sorted(set(steps)), f"{path}: steps not strictly increasing / duplicated: {steps}"
            assert stale not in [v for _, v in rows], f"{path}: a row logged after the checkpoint survived"
            assert steps[-1] <= expected
    for name in ("epsilon", "loss"):
        steps = [s for s, _ in csv_rows(scalars(run_dir) / "train" / f"{name}.csv")]
        assert steps == list(range(512, expected + 1, 512)), f"train/{name}.csv has gaps or duplicates"
    assert csv_rows(scalars(run_dir) / "eval" / "success_rate.csv")[-1][0] == expected
    assert proc.stdout.strip().splitlines()[-1].startswith(f"done: {expected} frames")


# --------------------------------------------------------------------------------------------- bad input


def _corrupt_run(trained_run, tmp_path: Path) -> Path:
    bad = tmp_path / "garbled"
    bad.mkdir()
    (bad / "config.yaml").write_text((trained_run.run_dir / "config.yaml").read_text())
    (bad / "checkpoint.pt").write_bytes(b"\x00garbage, not a checkpoint\xff" * 16)
    return bad


#: case → (overrides on top of TINY, words the error line must contain)
#: Through the command line, each kind of failure once: one ``error:`` line on stderr, no traceback, no checkpoint.
BAD_TRAIN = {
    "unknown_group_option": (["env=nope"], ("env", "nope")),
    "unknown_key": (["foo=1"], ("foo",)),
    "wrong_type": (["total_frames=abc"], ("total_frames", "abc")),
    "cuda_without_gpu": (["device=cuda"], ("cuda",)),
    "resume_nowhere": (["resume={tmp}/nowhere"], ("resume=", "nowhere")),
    "resume_corrupt": (["resume={corrupt}"], ("garbled", "corrupt")),
    # Declared ranges and cross checks (mapf_torchrl.config.validate), checked before Hydra creates the run dir.
    "gamma_above_one": (["gamma=1.5"], ("gamma=1.5: must be in (0, 1]",)),
    "fov_with_the_joint_dqn": (["observation=fov", "model=comm"], ("algo=dqn", "iql, vdn or qmix")),
    "an_ensemble": (["algo=iql", "observation=fov", "model=comm", "model.ensemble=2"],
                    ("model.ensemble=2", "runs trained one by one", "not trained")),
}

#: The cases rejected by the declared ranges: no Hydra run dir at all.
RANGE_CASES = ("gamma_above_one", "fov_with_the_joint_dqn", "an_ensemble")
#: Refused before Hydra starts a job (overrides, ranges): run in-process; the others run the real command line.
BEFORE_HYDRA = ("unknown_group_option", "unknown_key", "wrong_type", *RANGE_CASES)

#: More of what ``validate`` rejects, in-process: the command line prints the same message after ``error:``
#: (the cases above show that path once for a range and once for a cross check).
BAD_CONFIG = {
    "zero_total_frames": (["total_frames=0"], ("total_frames",)),
    "negative_total_frames": (["total_frames=-512"], ("total_frames",)),
    "memory_below_batch": (["replay.memory_capacity=32", "replay.batch_size=64"], ("memory_capacity", "batch_size")),
    "unknown_reference_fallback": (["reference_fallback=nope"], ("reference_fallback", "nope")),
    "loop_break_too_many_agents": (["loop_break=true", "algo=vdn", "experiment=random_10x10", "env.num_agents=6"],
                                   ("loop_break", "num_agents=6")),
    "unknown_loop_escape": (["loop_escape=nearest"], ("loop_escape", "nearest")),
    "distance_prior_without_distance_planes": (["model.distance_prior=0.2"],
                                               ("distance_prior", "observation=distance")),
    "no_envs": (["experiment=random_10x10", "env.num_envs=-4"], ("env.num_envs=-4: must be >= 1",)),
    "no_threads": (["threads=0"], ("threads=0: must be >= 1",)),
    "multisync_without_workers": (["collector=multisync", "collector.num_workers=0"], ("collector.num_workers=0",)),
    "nan_heuristic_weight": (["heuristic.weight=nan"], ("heuristic.weight=nan", "finite")),
    "zero_eval_interval": (["eval_interval=0"], ("eval_interval=0", "null for no periodic evaluation")),
    "plus_key": (["+foo=1"], ("foo: not a key of this config",)),
    "value_the_model_does_not_read": (["model.channels=[8]"], ("model.channels=[8]", "model=mlp does not read it")),
    "an_ensemble_of_another_model": (["model.ensemble=2"], ("model.ensemble=2", "model=comm does")),
    "unknown_compile_mode": (["compile=true", "compile.mode=fastest"], ("compile.mode=fastest", "max-autotune")),
}


@pytest.mark.parametrize("case", list(BAD_CONFIG))
def test_bad_config_is_one_value_error(case):
    from mapf_torchrl.config import validate

    args, needles = BAD_CONFIG[case]
    with pytest.raises(ValueError) as info:
        validate(compose_train(*tiny(*args)))
    assert all(n in str(info.value) for n in needles), str(info.value)
    assert "\n" not in str(info.value), "one line"


@pytest.fixture(scope="module")
def bad_train_runs(trained_run, tmp_path_factory):
    """Every bad-input case run once, two processes at a time (each is mostly torch's import time)."""
    root = tmp_path_factory.mktemp("bad_input")
    corrupt = _corrupt_run(trained_run, root)
    corrupt_bytes = (corrupt / "checkpoint.pt").read_bytes()

    def one(case: str, cli=functools.partial(run_cli, check=False)):
        cwd = root / case
        cwd.mkdir()
        args = [a.format(tmp=cwd, corrupt=corrupt) for a in BAD_TRAIN[case][0]]
        return cwd, cli("train", *tiny(*args), f"hydra.run.dir={cwd / 'run'}", cwd=cwd)

    others = [c for c in BAD_TRAIN if c not in BEFORE_HYDRA]
    with ThreadPoolExecutor(max_workers=2) as pool:
        runs = dict(zip(others, pool.map(one, others)))
    runs.update({case: one(case, refused_in_process) for case in BEFORE_HYDRA})
    return runs, corrupt, corrupt_bytes


@pytest.mark.parametrize("case", list(BAD_TRAIN))
def test_bad_input_is_one_error_line(case, bad_train_runs):
    runs, corrupt, corrupt_bytes = bad_train_runs
    cwd, proc = runs[case]
    needles = BAD_TRAIN[case][1]
    assert proc.returncode != 0
    assert_no_traceback(proc.stderr)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, proc.stderr[-3000:]
    assert all(n in errors[0] for n in needles), errors[0]
    assert not (cwd / "run" / "checkpoint.pt").exists()
    if case in RANGE_CASES:
        assert not (cwd / "run").exists(), "checked before Hydra creates the run dir"
    assert (corrupt / "checkpoint.pt").read_bytes() == corrupt_bytes, "a corrupt checkpoint is left as it was"


def _run_files(run_dir: Path) -> dict[str, bytes]:
    """Every file of a run dir, by relative path (the checkpoint, eval.json, config.yaml, the CSV metrics, …)."""
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


def test_resume_below_the_frames_done_is_an_error_and_leaves_the_run_as_it_was(trained_run, tmp_path):
    run_dir = tmp_path / "finished"
    shutil.copytree(trained_run.run_dir, run_dir)  # a copy: the shared run must survive a regression here
    before = _run_files(run_dir)
    assert "checkpoint.pt" in before and "eval.json" in before and any(k.endswith(".csv") for k in before)
    proc = run_in_process("train", f"resume={run_dir}", "total_frames=1024", f"hydra.run.dir={tmp_path / 'hydra'}",
                          cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert_no_traceback(proc.stderr)
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "total_frames=1024" in errors[0] and "2048 frames" in errors[0], proc.stderr[-3000:]
    assert _run_files(run_dir) == before, "the finished run's files are byte-identical"


def test_resume_with_the_frames_done_ends_at_once(trained_run, tmp_path):
    run_dir = tmp_path / "finished"
    shutil.copytree(trained_run.run_dir, run_dir)
    loss = (scalars(run_dir) / "train" / "loss.csv").read_text()
    proc = run_in_process("train", f"resume={run_dir}", "total_frames=2048", f"hydra.run.dir={tmp_path / 'hydra'}",
                          cwd=tmp_path)
    assert proc.stdout.strip().splitlines()[-1].startswith("done: 2048 frames")
    assert json.loads((run_dir / "eval.json").read_text())["frames"] == 2048
    assert (scalars(run_dir) / "train" / "loss.csv").read_text() == loss, "no batch was collected"


# --------------------------------------------------------------------------------------------- sweeps


def test_joblib_multirun(tmp_path):
    sweep = tmp_path / "multi"
    proc = run_cli("train", "--multirun", "hydra/launcher=joblib_local", "seed=0,1", "env=tiny_4x4",
                   *tiny("total_frames=1024", "gif=false"), f"hydra.sweep.dir={sweep}", cwd=tmp_path)
    assert_no_traceback(proc.stderr)
    seeds = sorted(json.loads(p.read_text())["seed"] for p in sweep.glob("*/eval.json"))
    assert seeds == [0, 1]
    for job in sweep.glob("*/eval.json"):
        assert json.loads(job.read_text())["frames"] == 1024
        assert (job.parent / "checkpoint.pt").is_file() and (job.parent / "config.yaml").is_file()
    assert not (tmp_path / "outputs").exists() and not (tmp_path / "multirun").exists()


# --------------------------------------------------------------------------------------------- learning


#: Settings the schema may or may not have (added while the defaults are tuned): pinned where they exist,
#: at the values under which the configuration below was found.
OPTIONAL_PINS = {("n_steps",): "1", ("reward_scale",): "1.0", ("model", "dueling"): "false"}


def _has_field(path: tuple[str, ...]) -> bool:
    cls = TrainConfig
    for name in path:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if name not in fields:
            return False
        cls = fields[name].default_factory if fields[name].default_factory is not dataclasses.MISSING else None
    return True


def _learning_args() -> list[str]:
    """A configuration pinned here (not the tuned defaults) that learns tiny_4x4 for seeds 0-5 in ≤ 35k frames."""
    args = [
        "env=tiny_4x4", "env.num_envs=64", "heuristic=bfs", "heuristic.weight=1.0",
        "model=mlp", "model.hidden=[256,256]", "model.input=onehot", "model.init_std=null",
        "exploration=linear", "exploration.eps_init=1.0", "exploration.eps_end=0.05",
        "exploration.annealing_frames=30000", "target_update=hard", "target_update.interval=100",
        "replay=uniform", "replay.memory_capacity=100000", "replay.batch_size=256",
        "collector=single", "lr=0.001", "gamma=0.99", "double_dqn=true", "loss_function=smooth_l1",
        "max_grad_norm=10.0", "init_random_frames=0", "frames_per_batch=512", "updates_per_batch=8",
        "total_frames=81920", "eval_interval=2048", "eval_episodes=2", "stop_on_success=true",
        "stop_soc_ratio=100", "checkpoint_interval=1000000", "seed=0", "progress=false", "gif=false", "device=cpu",
        "threads=1",
    ]
    args += [f"{'.'.join(k)}={v}" for k, v in OPTIONAL_PINS.items() if _has_field(k)]
    return args


def test_learns_tiny_4x4_within_a_frame_budget(tmp_path):
    run_dir = tmp_path / "run"
    run_in_process("train", *_learning_args(), f"hydra.run.dir={run_dir}", cwd=tmp_path)
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["success_rate"] == 1.0, f"greedy policy did not solve tiny_4x4 in 81920 frames: {result['curve']}"
    assert result["frames"] < 81920, "stop_on_success stops at the first solved evaluation"
    assert math.isfinite(result["soc_ratio"]) and result["soc_ratio"] >= 1.0
    assert result["sum_of_costs"] >= result["optimal_sum_of_costs"] == 12.0
    first = next(p["frames"] for p in result["curve"] if p["success_rate"] == 1.0)
    assert first == result["frames"]


def test_sigint_ends_the_whole_multirun_not_only_its_current_job(tmp_path):
    sweep = tmp_path / "sweep"
    out, err = open(tmp_path / "stdout.txt", "w"), open(tmp_path / "stderr.txt", "w")
    proc = popen_cli("train", "--multirun", "seed=0,1", "env=tiny_4x4", *tiny("total_frames=100000000", "gif=false"),
                     f"hydra.sweep.dir={sweep}", cwd=tmp_path, stdout=out, stderr=err)
    first = sweep / "0" / "logs" / "metrics" / "scalars" / "train" / "epsilon.csv"
    deadline = time.monotonic() + 120
    while not (first.is_file() and first.read_text().strip()):
        assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "stderr.txt").read_text()[-3000:]
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        out.close(), err.close()
    stderr = (tmp_path / "stderr.txt").read_text()
    assert code == 0 and "SIGINT: checkpoint written" in stderr, stderr[-3000:]
    assert_no_traceback(stderr)
    assert (sweep / "0" / "checkpoint.pt").is_file()
    assert not (sweep / "1").exists(), "the sweep went on to its next job after Ctrl-C"


# --------------------------------------------------------------------------------------------- resume equivalence


#: The buffer in the checkpoint, 3 updates per batch and a hard target copy every 4 updates (the target
#: updater's counter is mid-cycle at the interruption), evaluations at 1024 and 2048 frames, and episodes
#: of at most 12 steps, so that the interruption after 16 steps per env cuts through episodes.
RESUME_ARGS = tiny("gif=false", "replay.save=true", "updates_per_batch=3", "target_update.interval=4",
                   "eval_interval=1024", "env.max_steps=12")


def _stopped_and_resumed(tmp_path: Path, *extra: str) -> tuple[Path, Path]:
    """An uninterrupted 2048-frame run, and one stopped at 1024 frames then resumed to 2048 by ``resume=``.

    The first two run in this process (cheaper than a fresh torch each); the resume is the train command's.
    """
    full, half = tmp_path / "full", tmp_path / "half"
    for total, run_dir in ((2048, full), (1024, half)):
        run_dir.mkdir()
        train(compose_train(*RESUME_ARGS, *extra, f"total_frames={total}"), run_dir)
    assert (half / "replay_buffer").is_dir(), "replay.save=true writes the buffer beside the checkpoint"
    run_in_process("train", f"resume={half}", "total_frames=2048", f"hydra.run.dir={tmp_path / 'resume_hydra'}",
                   cwd=tmp_path)
    return full, half


#: tiny_4x4 with prioritized replay (its sampler state goes with the buffer); random 5x5 instances (a stream
#: drawn in chunks) with random actions for the first 1536 frames.
RESUME_CASES = {"tiny_4x4_prioritized": ("env=tiny_4x4", "replay=prioritized", "replay.memory_capacity=4096",
                                         "replay.batch_size=64"),
                "random_5x5_init_random_frames": ("env.kind=random", "env.height=5", "env.width=5", "env.density=0.1",
                                                  "init_random_frames=1536")}


@pytest.mark.parametrize("extra", list(RESUME_CASES.values()), ids=list(RESUME_CASES))
def test_resume_at_half_equals_an_uninterrupted_run(tmp_path, extra):
    """Stopping at N/2 and resuming to N gives the uninterrupted run's actor weights and eval.json.

    The checkpoint has to carry, besides weights, optimizer, ε, buffer and RNGs: the hard target
    updater's counter, the collector's in-flight episodes (and the env's instance of each, and the
    instance stream's buffered draws), and how many of ``init_random_frames`` are already played
    (random actions until 1536 frames: the resumed collector must play only 512 more of them).
    """
    full, half = _stopped_and_resumed(tmp_path, *extra)
    wa, wb = (torch.load(d / "checkpoint.pt", weights_only=True) for d in (full, half))
    assert wa["counters"]["frames"] == wb["counters"]["frames"] == 2048
    assert wa["actor"].keys() == wb["actor"].keys()
    for k in wa["actor"]:
        assert torch.equal(wa["actor"][k], wb["actor"][k]), f"actor weight {k} differs after resume"
    ra, rb = (json.loads((d / "eval.json").read_text()) for d in (full, half))
    assert json.dumps(without_wall_time(ra), sort_keys=True) == json.dumps(without_wall_time(rb), sort_keys=True)


def test_tensorboard_resume_shows_each_step_once(tmp_path):
    """What the interrupted run logged after its checkpoint is purged, so the resumed curve has no step twice."""
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    args = tiny("gif=false", "logger=tensorboard", "eval_interval=null")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    train(compose_train(*args, "total_frames=1024"), run_dir)
    stray = B.make_logger(compose_train(*args), run_dir)  # logged after the checkpoint, then a crash
    stray.log_scalar("time/wall_s", 99.0, step=1536)
    stray.experiment.close()
    train(compose_train(*args, "total_frames=2048", f"resume={run_dir}"), run_dir)
    (events,) = {p.parent for p in (run_dir / "logs").rglob("events.out.tfevents.*")}
    acc = EventAccumulator(str(events))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("time/wall_s")]
    assert steps == sorted(set(steps)) == [512, 1024, 1536, 2048]
    assert 99.0 not in [e.value for e in acc.Scalars("time/wall_s")]
