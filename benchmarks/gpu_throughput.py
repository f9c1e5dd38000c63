"""Issue 17, item 5: the env at B = 65,536 and two trainings on CUDA, each beside the same on the CPU, one script.

Run it on a machine with a GPU (a few minutes; the budget of a lent device is short)::

    python benchmarks/gpu_throughput.py --json benchmarks/results/gpu_throughput.json

It measures, on ``--device`` (default cuda) and on the CPU, in this order:

- the env's agent-steps/s (``env_throughput.mapf_throughput``: random joint actions, auto-reset, seed map,
  2 agents) at B = 65,536 on the device, 8,192 on the CPU (the target: 100M agent-steps/s on the device);
- training frames/s, evaluations excluded, of the default run (``env=seed_2``) and of a 64-agent per-agent run
  (``experiment=random_mixed env.num_agents=64`` on 24×24 maps), each for a fixed number of frames with
  ``device=<device>`` and ``device=cpu``.

It prints one table with the card's name and writes the JSON atomically. Without CUDA it says so and exits 0;
``--device cpu`` runs the whole script on the CPU (a check of the script, not of a GPU: the tests do that).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from env_throughput import machine_note, mapf_throughput

from mapf_torchrl.cli import compose_config
from mapf_torchrl.train import train
from mapf_torchrl.utils import provenance, write_json_atomic

#: name -> overrides of the two trainings (their frames and batch come from the command line)
RUNS = {
    "default (env=seed_2)": ["env=seed_2"],
    "per-agent, 64 agents": ["experiment=random_mixed", "env.num_agents=64", "env.min_size=24"],
}
#: what keeps a timed training to its frames: no early stop, no checkpoints or GIF, one tiny final evaluation
QUIET = ["stop_on_success=false", "time_limit_s=null", "checkpoint_interval=1000000000", "gif=false",
         "progress=false", "eval_episodes=4", "eval_interval=1000000000", "cbs_time_limit=0.2"]


def training_rate(overrides: list[str], device: str, frames: int, threads: int) -> dict:
    """Frames/s of ``frames`` frames of the training ``overrides`` describe on ``device``, evaluations excluded.

    With no periodic evaluation (``QUIET``) the run's ``wall_time_s`` ends before its final one.
    """
    cfg = compose_config(*overrides, *QUIET, f"device={device}", f"total_frames={frames}", f"threads={threads}")
    with tempfile.TemporaryDirectory() as run_dir:
        result = train(cfg, Path(run_dir))
    seconds = result["wall_time_s"]
    return {"frames": result["frames"], "updates": result["updates"], "seconds": seconds,
            "frames_per_s": result["frames"] / seconds, "frames_per_batch": cfg.frames_per_batch,
            "num_envs": cfg.env.num_envs}


def measure(device: str, env_batch: int, cpu_batch: int, calls: int, warmup: int, frames: dict[str, int],
            threads: int) -> dict:
    """Each measure on ``device`` and on the CPU, keyed ``"device"`` and ``"cpu"``."""
    places = {"device": device, "cpu": "cpu"}
    env = {role: {"batch_size": b, "agent_steps_per_s": mapf_throughput(b, 2, calls, warmup, 1, places[role])[0]}
           for role, b in (("device", env_batch), ("cpu", cpu_batch))}
    runs = {name: {role: training_rate(overrides, d, frames[name], threads) for role, d in places.items()}
            for name, overrides in RUNS.items()}
    return {"env": env, "training": runs}


def table(result: dict, device: str) -> str:
    lines = [f"| measure | {device} | cpu | ratio |", "|---|---:|---:|---:|"]
    a, b = result["env"]["device"], result["env"]["cpu"]
    lines.append(f"| env agent-steps/s (B = {a['batch_size']:,} / {b['batch_size']:,}, 2 agents) "
                 f"| {a['agent_steps_per_s']:,.0f} | {b['agent_steps_per_s']:,.0f} | "
                 f"{a['agent_steps_per_s'] / b['agent_steps_per_s']:.1f}× |")
    for name, by_device in result["training"].items():
        a, b = by_device["device"], by_device["cpu"]
        lines.append(f"| training frames/s, {name} ({a['frames']:,} frames) | {a['frames_per_s']:,.0f} | "
                     f"{b['frames_per_s']:,.0f} | {a['frames_per_s'] / b['frames_per_s']:.1f}× |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda", help="the device measured beside the CPU (default cuda)")
    parser.add_argument("--env-batch", type=int, default=65536, help="env batch on the device")
    parser.add_argument("--cpu-batch", type=int, default=8192, help="env batch on the CPU")
    parser.add_argument("--calls", type=int, default=300, help="timed env calls")
    parser.add_argument("--warmup", type=int, default=200, help="untimed env calls first")
    parser.add_argument("--default-frames", type=int, default=262144, help="frames of the default training")
    parser.add_argument("--per-agent-frames", type=int, default=8192, help="frames of the 64-agent training")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads, the trainings' too (default 1)")
    parser.add_argument("--json", metavar="OUT", help="also write the results to this JSON file (atomically)")
    args = parser.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        print("no CUDA device; nothing to measure")
        return 0
    torch.set_num_threads(args.threads)
    card = torch.cuda.get_device_name(args.device) if args.device.startswith("cuda") else "cpu"
    frames = {"default (env=seed_2)": args.default_frames, "per-agent, 64 agents": args.per_agent_frames}
    result = measure(args.device, args.env_batch, args.cpu_batch, args.calls, args.warmup, frames, args.threads)
    info = {**provenance(), "machine": machine_note(), "card": card, "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(), "device": args.device, **result}
    print(f"{card}; {info['machine']}; torch {torch.__version__}, {torch.get_num_threads()} CPU thread(s)\n")
    print(table(result, args.device))
    if args.json:
        write_json_atomic(args.json, info)
    return 0


if __name__ == "__main__":
    sys.exit(main())
