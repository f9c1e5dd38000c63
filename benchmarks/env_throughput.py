"""Environment throughput: MAPFEnv vs POGEMA 1.4.0, in agent-steps per second.

For each batch size ``B`` and agent count ``n`` the seed instance
(:func:`mapf_torchrl.envs.seed_instance`, the walled 10x10 map) is stepped with
uniform random joint actions and auto-reset (``env.step_and_maybe_reset``); an
agent-step is one agent moving once, so a call advances ``B * n`` of them. Drawing
the random actions is part of the timed loop on both sides.

POGEMA runs in its own venv (``benchmarks/.pogema-venv``, created on first use:
its pins, pydantic<=1.9.1 and gymnasium 0.28.1, clash with this project's) through
``benchmarks/pogema_throughput.py``, on the same map, starts and goals (its docstring
lists the settings). POGEMA steps one environment per call, so its column is the
single-environment rate, the same for every ``B``: B sequential POGEMA envs in one
process would take B times as long per batch, so that rate is what one process gives.

Usage::

    python benchmarks/env_throughput.py                      # full table
    python benchmarks/env_throughput.py --skip-pogema --batch-sizes 1024 8192 --agents 2
    python benchmarks/env_throughput.py --json benchmarks/results/env_throughput.json   # the README's table
    python benchmarks/env_throughput.py --skip-pogema --agents 2 4 --collisions classic pogema   # both rules
    python benchmarks/env_throughput.py --skip-pogema --batch-sizes 1024 --agents 2 --warmup 2000 --profile

Each row also measures the baseline of issue 17's item 2, MAPFEnv with TorchRL's own
partial-reset merge (``EnvBase._reset_proc_data``: a ``torch.where`` over every key of the
state), the two envs' timed runs alternating in one process.

Each number is the best of ``--repeats`` timed runs of ``--steps`` calls after
``--warmup`` untimed ones. ``--threads`` sets torch's CPU threads (default 1, as
training uses: on 2 cores a second thread only adds synchronisation). CUDA rows are
added when a GPU is available.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch

from torchrl.envs import EnvBase

from mapf_torchrl.envs import MAPFEnv, seed_instance
from mapf_torchrl.utils import provenance, write_json_atomic

ROOT = Path(__file__).resolve().parent.parent

POGEMA_VENV = ROOT / "benchmarks" / ".pogema-venv"
POGEMA_SCRIPT = ROOT / "benchmarks" / "pogema_throughput.py"
POGEMA_VERSION = "1.4.0"


class TorchRLMerge(MAPFEnv):
    """MAPFEnv with TorchRL's partial-reset merge (a ``torch.where`` per key) instead of its own: the baseline."""

    _reset_proc_data = EnvBase._reset_proc_data


def mapf_throughput(batch: int, agents: int, steps: int, warmup: int, repeats: int, device: str,
                    collisions: str = "classic", profile: bool = False,
                    envs: tuple[type[MAPFEnv], ...] = (MAPFEnv,)) -> list[float]:
    """Best agent-steps/s of each of ``envs`` on the seed instance with random actions and auto-reset.

    The envs' timed runs alternate, so that a drift of the machine's speed hits them alike.
    ``profile``: print cProfile's top entries (by cumulative time) of one more timed run of the first to stderr.
    """
    inst = seed_instance(agents)
    states = []
    for cls in envs:
        env = cls(inst.grid, inst.starts, inst.goals, batch_size=(batch,), device=device, seed=0,
                  collisions=collisions)
        gen = torch.Generator(device=device)
        gen.manual_seed(0)
        states.append([env, gen, env.reset()])

    def run(state: list, calls: int) -> None:
        env, gen, td = state
        num_actions = env.action_spec.space.n
        for _ in range(calls):
            td.set("action", torch.randint(num_actions, (batch,), generator=gen, device=device))
            _, td = env.step_and_maybe_reset(td)
        state[2] = td
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    for state in states:
        run(state, warmup)
    if profile:
        import cProfile
        import pstats

        with cProfile.Profile() as prof:
            run(states[0], steps)
        print(f"--- B={batch} n={agents} {collisions}: {steps} calls of step_and_maybe_reset after {warmup} warm-up",
              file=sys.stderr)
        pstats.Stats(prof, stream=sys.stderr).sort_stats("cumulative").print_stats(20)
    best = [float("inf")] * len(states)
    for _ in range(repeats):
        for i, state in enumerate(states):
            start = time.perf_counter()
            run(state, steps)
            best[i] = min(best[i], time.perf_counter() - start)
    return [steps * batch * agents / b for b in best]


def pogema_python() -> Path:
    """The POGEMA venv's interpreter, creating the venv and installing POGEMA on first use."""
    python = POGEMA_VENV / "bin" / "python"
    if not python.exists():
        print(f"creating {POGEMA_VENV} with pogema=={POGEMA_VERSION} ...", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", str(POGEMA_VENV)], check=True)
        subprocess.run([str(POGEMA_VENV / "bin" / "pip"), "install", "-q", f"pogema=={POGEMA_VERSION}"], check=True)
    return python


def pogema_throughput(agents: int, steps: int, warmup: int, repeats: int) -> dict:
    """Best single-env POGEMA run on the seed instance (the JSON of ``pogema_throughput.py``)."""
    inst = seed_instance(agents)
    args = [
        str(pogema_python()),
        str(POGEMA_SCRIPT),
        "--map", "/".join("".join("#" if b else "." for b in row) for row in inst.grid),
        "--starts", json.dumps(inst.starts.tolist()),
        "--goals", json.dumps(inst.goals.tolist()),
        "--steps", str(steps),
        "--warmup", str(warmup),
    ]
    runs = [json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout) for _ in range(repeats)]
    return max(runs, key=lambda r: r["agent_steps_per_s"])


def machine_note() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    note = f"{cpu}, {os.cpu_count()} logical CPUs"
    if hasattr(os, "getloadavg"):
        note += ", load average {:.2f} {:.2f} {:.2f} at start".format(*os.getloadavg())
    if torch.cuda.is_available():
        note += f", GPU {torch.cuda.get_device_name()}"
    return note


def int_list(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def fmt(rate: float | None) -> str:
    return "n/a" if rate is None else f"{rate:,.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description="MAPFEnv vs POGEMA environment throughput (agent-steps/s).")
    parser.add_argument(
        "--batch-sizes", type=int_list, nargs="+", default=[[1, 64, 1024, 8192]], help="e.g. 1 64 or 1,64"
    )
    parser.add_argument("--agents", type=int_list, nargs="+", default=[[2, 4]], help="e.g. 2 4 or 2,4")
    parser.add_argument("--steps", type=int, default=500, help="timed calls per run (POGEMA: 40x as many steps)")
    parser.add_argument("--warmup", type=int, default=50, help="untimed calls before timing")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per configuration; the best is kept")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    parser.add_argument("--skip-pogema", action="store_true", help="do not measure POGEMA")
    parser.add_argument("--collisions", nargs="+", default=["classic"], choices=["classic", "pogema"],
                        help="MAPFEnv's conflict rules to measure (each row names its rule)")
    parser.add_argument("--json", metavar="OUT", help="also write the results to this JSON file (atomically)")
    parser.add_argument("--profile", action="store_true",
                        help="print where MAPFEnv's calls spend their time (cProfile, to stderr)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    args.batch_sizes = [b for group in args.batch_sizes for b in group]
    args.agents = [n for group in args.agents for n in group]

    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    info = {
        **provenance(),
        "machine": machine_note(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "devices": devices,
        "steps": args.steps,
        "warmup": args.warmup,
        "repeats": args.repeats,
    }

    pogema: dict[int, dict] = {}
    if not args.skip_pogema:
        for n in args.agents:
            pogema[n] = pogema_throughput(n, 40 * args.steps, 10 * args.warmup, args.repeats)

    rows = []
    for device in devices:
        for batch in args.batch_sizes:
            for n in args.agents:
                for rule in args.collisions:
                    ours, merged = mapf_throughput(batch, n, args.steps, args.warmup, args.repeats, device, rule,
                                                   profile=args.profile, envs=(MAPFEnv, TorchRLMerge))
                    theirs = pogema[n]["agent_steps_per_s"] if n in pogema else None
                    rows.append(
                        {
                            "device": device,
                            "batch_size": batch,
                            "num_agents": n,
                            "collisions": rule,
                            "mapf_torchrl_agent_steps_per_s": ours,
                            "torchrl_merge_agent_steps_per_s": merged,
                            "pogema_agent_steps_per_s": theirs,
                            "ratio": None if theirs is None else ours / theirs,
                        }
                    )
                    print(f"  {device} B={batch} n={n} {rule}: {fmt(ours)} agent-steps/s, {fmt(merged)} with TorchRL's "
                          f"merge", file=sys.stderr, flush=True)

    print(f"Date: {info['date']}  ")
    print(f"torch {info['torch']}, {info['torch_threads']} threads; machine: {info['machine']}  ")
    print(
        f"Seed map (10x10 walled), random joint actions, auto-reset; best of {args.repeats} runs of "
        f"{args.steps} calls after {args.warmup} warm-up calls. "
        + (
            f"POGEMA {POGEMA_VERSION}: one env (its rate does not depend on B), on_target='nothing', "
            "collision_system='soft', obs_radius=5, same map, starts and goals."
            if pogema
            else "POGEMA skipped."
        )
    )
    print()
    print("| device | B | n | collisions | mapf_torchrl agent-steps/s | with TorchRL's reset merge | speed-up "
          "| POGEMA agent-steps/s | ratio |")
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|")
    for r in rows:
        ratio = "n/a" if r["ratio"] is None else f"{r['ratio']:.1f}x"
        ours, merged = r["mapf_torchrl_agent_steps_per_s"], r["torchrl_merge_agent_steps_per_s"]
        print(
            f"| {r['device']} | {r['batch_size']} | {r['num_agents']} | {r['collisions']} | {fmt(ours)} "
            f"| {fmt(merged)} "
            f"| {ours / merged:.2f}x | {fmt(r['pogema_agent_steps_per_s'])} | {ratio} |"
        )
    if len(args.collisions) > 1:
        print()
        by_key = {(r["device"], r["batch_size"], r["num_agents"], r["collisions"]): r for r in rows}
        for (device, batch, n, rule), r in by_key.items():
            if rule != args.collisions[0]:
                base = by_key[(device, batch, n, args.collisions[0])]["mapf_torchrl_agent_steps_per_s"]
                print(f"{device} B={batch} n={n}: {rule} / {args.collisions[0]} = "
                      f"{r['mapf_torchrl_agent_steps_per_s'] / base:.3f}")
    if args.json:
        write_json_atomic(args.json, {**info, "pogema": pogema, "results": rows})


if __name__ == "__main__":
    main()
