"""``benchmarks/gpu_throughput.py`` (issue 17, item 5): a clean exit without CUDA, and its measures on the CPU."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import BENCHMARKS, cli_env, load_benchmark

SCRIPT = BENCHMARKS / "gpu_throughput.py"


def load_script():
    return load_benchmark("gpu_throughput")


def test_without_cuda_it_says_so_and_exits_0(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT)], cwd=tmp_path, env=cli_env(), capture_output=True, text=True,
                          check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip() == "no CUDA device; nothing to measure"


def test_on_the_cpu_it_measures_each_training_for_its_frames(tmp_path, monkeypatch, capsys):
    """``--device cpu`` (a check of the script): every measure is there, positive, and each run trained its frames."""
    gpu = load_script()
    small = ["experiment=random_mixed", "env.num_agents=4", "env.height=8", "env.width=8", "env.num_envs=16",
             "frames_per_batch=256", "replay.batch_size=32"]
    monkeypatch.setattr(gpu, "RUNS", {"default (env=seed_2)": ["env=seed_2"], "per-agent, 64 agents": small})
    out = tmp_path / "gpu.json"
    assert gpu.main(["--device", "cpu", "--env-batch", "32", "--cpu-batch", "16", "--calls", "3", "--warmup", "1",
                     "--default-frames", "2048", "--per-agent-frames", "512", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["card"] == "cpu" and result["device"] == "cpu" and result["commit"]
    assert [result["env"][r]["batch_size"] for r in ("device", "cpu")] == [32, 16]
    assert all(result["env"][r]["agent_steps_per_s"] > 0 for r in ("device", "cpu"))
    for name, frames in (("default (env=seed_2)", 2048), ("per-agent, 64 agents", 512)):
        for role in ("device", "cpu"):
            run = result["training"][name][role]
            assert run["frames"] >= frames and run["updates"] > 0 and run["frames_per_s"] > 0, (name, role, run)
    table = capsys.readouterr().out
    assert "| training frames/s, per-agent, 64 agents (512 frames) |" in table
