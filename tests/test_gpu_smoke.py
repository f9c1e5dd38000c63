"""``benchmarks/gpu_smoke.py``: a clean exit without CUDA, its checks against the CPU, and exit 1 on disagreement."""

from __future__ import annotations

import subprocess
import sys

import torch
from conftest import BENCHMARKS, cli_env, load_benchmark

SCRIPT = BENCHMARKS / "gpu_smoke.py"


def load_script():
    return load_benchmark("gpu_smoke")


def test_without_cuda_it_says_so_and_exits_0(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT)], cwd=tmp_path, env=cli_env(), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip() == "no CUDA device; nothing to check"


def test_its_checks_pass_against_the_cpu_and_count_cancelled_moves():
    gpu_smoke = load_script()
    d = gpu_smoke.check_dynamics(torch.device("cpu"), instances=64, steps=4)
    assert d["agent_steps"] == 64 * 4 * sum(n for _, _, n, _ in gpu_smoke.CASES)
    assert d["cancelled"] > 0 and d["crowded"] > 0, "the crowded cases cancel moves, some in cascades"
    e = gpu_smoke.check_env(torch.device("cpu"), batch=8, steps=4)
    assert e["env_steps"] == 32


def test_a_disagreement_exits_1(monkeypatch, capsys):
    gpu_smoke = load_script()
    right, calls = gpu_smoke.resolve_framed_moves, []

    def second_call_wrong(here, actions, free, width):  # the second of each pair stands for the device's
        cells, collided = right(here, actions, free, width)
        calls.append(1)
        return (cells, ~collided) if len(calls) % 2 == 0 else (cells, collided)

    monkeypatch.setattr(gpu_smoke, "resolve_framed_moves", second_call_wrong)
    assert gpu_smoke.main(["--device", "cpu", "--instances", "8", "--steps", "1"]) == 1
    assert "DISAGREEMENT" in capsys.readouterr().err
