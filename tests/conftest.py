"""Shared fixtures for the tests: run ``python -m mapf_torchrl.<module>`` from outside, compose configs.

Every training here is tiny (a few thousand frames) and writes only below pytest's
temporary directories: the subprocesses run with ``cwd`` there and, where a test
needs a known place, ``hydra.run.dir=`` / ``hydra.sweep.dir=``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from mapf_torchrl.cli import CONFIG_DIR, expand_shorthands


def compose_train(*overrides: str, **kwargs):
    """The training config composed as ``python -m mapf_torchrl.train <overrides>`` would (no run)."""
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        return compose("config", overrides=expand_shorthands(overrides), **kwargs)


if os.environ.get("PYTEST_XDIST_WORKER"):  # -n auto: one worker per core, so one torch thread per worker
    import torch

    torch.set_num_threads(1)

#: A training that takes a few seconds: 4 batches of 512 frames, 1 update each, 2 evaluations.
#: Short episodes (env.max_steps=16) so that episodes end and the train/return metrics appear.
TINY = (
    "total_frames=2048",
    "frames_per_batch=512",
    "env.num_envs=64",
    "env.max_steps=16",
    "updates_per_batch=1",
    "replay.memory_capacity=4096",
    "replay.batch_size=64",
    "eval_episodes=2",
    "eval_interval=1024",
    "checkpoint_interval=1000000",
    "stop_on_success=false",
    "progress=false",
    "device=cpu",
    "threads=1",  # one per xdist worker: two workers with two threads each fight over the 2 cores
)



#: Group options that need others beside them: the cnn reads planes; the local views and the comm
#: network go together, with a per-agent algo.
OPTION_NEEDS = {("model", "cnn"): ("observation=distance",), ("observation", "fov"): ("algo=iql", "model=comm"),
                ("observation", "fov_priority"): ("algo=iql", "model=comm"),
                ("model", "comm"): ("algo=iql", "observation=fov"),
                ("env", "random_mixed"): ("algo=iql",),  # 8 agents: 5^8 joint actions are past the joint dqn
                ("env", "maze"): ("algo=iql",),
                # an existing directory is all that composing checks (test_demos.py pretrains on real ones)
                ("pretrain", "bc"): (f"demos.path={Path(__file__).resolve().parent}",)}


def tiny(*changes: str) -> list[str]:
    """:data:`TINY` with some of its keys replaced (or added): ``tiny("total_frames=1024")``."""
    keys = {c.split("=", 1)[0] for c in changes}
    return [a for a in TINY if a.split("=", 1)[0] not in keys] + list(changes)


#: The tiny training run shared by several tests (and re-run by the determinism test).
TRAINED_RUN_ARGS = ("experiment=random_10x10", "seed=0", *TINY, "gif=true")


#: the benchmark scripts (not part of the package)
BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def load_benchmark(name: str):
    """``benchmarks/<name>.py`` as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # what dataclasses look their module up in
    spec.loader.exec_module(module)
    return module


def cli_env() -> dict:
    """The subprocess environment: ours, minus anything that would change Hydra's error output, CUDA hidden.

    With a GPU present ``device=auto`` would train there, where the exact-equality tests do not hold;
    ``benchmarks/gpu_smoke.py`` checks the CUDA paths instead.
    """
    env = dict(os.environ)
    env.pop("HYDRA_FULL_ERROR", None)
    env["CUDA_VISIBLE_DEVICES"] = ""
    env["MPLBACKEND"] = "Agg"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_cli(module: str, *args: str, cwd: Path, timeout: float = 300,
            check: bool = True) -> subprocess.CompletedProcess:
    """``python -m mapf_torchrl.<module> args…`` in ``cwd``; with ``check``, a non-zero exit fails the test."""
    proc = subprocess.run(
        [sys.executable, "-m", f"mapf_torchrl.{module}", *args],
        cwd=cwd, env=cli_env(), capture_output=True, text=True, timeout=timeout,
    )
    if check and proc.returncode != 0:
        pytest.fail(
            f"mapf_torchrl.{module} {' '.join(args)} exited {proc.returncode}\n"
            f"--- stdout ---\n{proc.stdout[-3000:]}\n--- stderr ---\n{proc.stderr[-3000:]}"
        )
    return proc


def run_in_process(module: str, *args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    """``python -m mapf_torchrl.<module> args…`` run by the same ``main()`` in this process, in ``cwd``.

    Without the seconds of a fresh interpreter importing torch (most of a tiny run's time);
    :func:`run_cli` keeps real subprocesses for what needs one (the shipped entry points, signals,
    multirun launchers). The return code is ``main()``'s ``SystemExit`` code, 0 when it returns.
    The torch thread count a run sets is restored after it.
    """
    import contextlib
    import importlib
    import io

    import torch

    main = importlib.import_module(f"mapf_torchrl.{module}").main
    out, err, argv, here, threads = io.StringIO(), io.StringIO(), sys.argv, Path.cwd(), torch.get_num_threads()
    code = 0
    try:
        os.chdir(cwd)
        sys.argv = [f"mapf_torchrl.{module}", *args]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
            except SystemExit as exit_:
                code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    finally:
        sys.argv = argv
        os.chdir(here)
        torch.set_num_threads(threads)
    proc = subprocess.CompletedProcess([module, *args], code, out.getvalue(), err.getvalue())
    if check and code != 0:
        pytest.fail(f"mapf_torchrl.{module} {' '.join(args)} exited {code} (in process)\n"
                    f"--- stdout ---\n{proc.stdout[-3000:]}\n--- stderr ---\n{proc.stderr[-3000:]}")
    return proc


def refused_in_process(module: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """:func:`run_in_process` for input that must be refused (a non-zero exit, or the test fails)."""
    proc = run_in_process(module, *args, cwd=cwd, check=False)
    assert proc.returncode != 0, f"mapf_torchrl.{module} {' '.join(args)} was not refused:\n{proc.stdout[-2000:]}"
    return proc


def popen_cli(module: str, *args: str, cwd: Path, stdout, stderr) -> subprocess.Popen:
    """Start ``python -m mapf_torchrl.<module> args…`` without waiting (for the signal tests)."""
    return subprocess.Popen(
        [sys.executable, "-m", f"mapf_torchrl.{module}", *args],
        cwd=cwd, env=cli_env(), stdout=stdout, stderr=stderr, text=True,
    )


class TrainedRun:
    """A finished tiny training run: where it was started from, its run dir and its output."""

    def __init__(self, cwd: Path, run_dir: Path, proc: subprocess.CompletedProcess):
        self.cwd, self.run_dir, self.proc = cwd, run_dir, proc


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory) -> TrainedRun:
    """One tiny training on random 10x10 instances, started from a foreign directory with Hydra's default run dir."""
    cwd = tmp_path_factory.mktemp("trained")
    proc = run_cli("train", *TRAINED_RUN_ARGS, cwd=cwd)
    run_dirs = sorted(p.parent for p in cwd.glob("outputs/*/*/checkpoint.pt"))
    assert len(run_dirs) == 1, f"expected one run dir below {cwd}/outputs, found {run_dirs}"
    return TrainedRun(cwd, run_dirs[0], proc)
