"""GPU smoke check: the env, one training batch and an evaluation on CUDA, and CPU/CUDA agreement of the dynamics.

The test suite hides CUDA from its subprocesses (the exact-equality tests assume CPU), so the
CUDA-only paths are checked here, by hand on a machine with a GPU::

    python benchmarks/gpu_smoke.py                 # exit 0 and "no CUDA device; nothing to check" without a GPU
    python benchmarks/gpu_smoke.py --instances 20000
    python benchmarks/gpu_smoke.py --compile       # also a compile=true cudagraphs=true training batch

Agreement: for many random instances (random 10x10 grids and crowded open grids, 2 to 8 agents)
and uniform random actions, :func:`~mapf_torchrl.envs.dynamics.resolve_framed_moves` gives the same
cells and the same cancelled moves on CUDA as on the CPU, step after step. On CUDA the
vertex-conflict cascade of ``_cancel_conflicts`` runs all its rounds instead of stopping at the
first round without a clash, which this exercises. The env stepped on CUDA must move its agents as
the CPU rules do. Any disagreement prints the first case and exits 1. ``--device cpu`` runs the same
script against the CPU itself (a check of the script, not of CUDA).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

from mapf_torchrl.cli import compose_config
from mapf_torchrl.envs.dynamics import decode_joint_action, framed_cells, framed_free_cells, resolve_framed_moves
from mapf_torchrl.envs.grid import sample_random_instances
from mapf_torchrl.envs.instances import RandomInstances
from mapf_torchrl.envs.mapf_env import MAPFEnv
from mapf_torchrl.train import train

#: (height, width, agents, density): walled random maps, and open grids crowded enough for long cascades.
CASES = ((10, 10, 2, 0.15), (10, 10, 4, 0.2), (10, 10, 8, 0.3), (5, 5, 4, 0.0), (6, 6, 6, 0.0), (7, 7, 8, 0.0))


class Disagreement(Exception):
    pass


def check_dynamics(device: torch.device, instances: int, steps: int, seed: int = 0) -> dict:
    """Step random instances with random actions on the CPU and on ``device``; count what the rules did."""
    gen, totals = torch.Generator().manual_seed(seed), {"agent_steps": 0, "cancelled": 0, "crowded": 0}
    for height, width, n, density in CASES:
        blocked, starts, _ = sample_random_instances(instances, height, width, n, density, gen)
        free = framed_free_cells(blocked)
        here = framed_cells(starts, width)
        for t in range(steps):
            actions = torch.randint(5, (instances, n), generator=gen)
            cells, collided = resolve_framed_moves(here, actions, free, width)
            cells_d, collided_d = resolve_framed_moves(here.to(device), actions.to(device), free.to(device), width)
            bad = (cells_d.cpu() != cells).any(-1) | (collided_d.cpu() != collided).any(-1)
            if bool(bad.any()):
                b = int(bad.nonzero()[0])
                raise Disagreement(
                    f"{height}x{width}, {n} agents, step {t}, instance {b}: cells {here[b].tolist()} actions "
                    f"{actions[b].tolist()} -> cpu {cells[b].tolist()} {collided[b].tolist()}, {device} "
                    f"{cells_d[b].cpu().tolist()} {collided_d[b].cpu().tolist()}")
            totals["agent_steps"] += instances * n
            totals["cancelled"] += int(collided.sum())
            totals["crowded"] += int((collided.sum(-1) > 2).sum())  # likely cascades: 3+ moves cancelled
            here = cells
    return totals


def check_env(device: torch.device, batch: int, steps: int) -> dict:
    """The env on ``device`` with random joint actions: its moves are the CPU rules' on its own instances."""
    env = MAPFEnv(source=RandomInstances(10, 10, 3, 0.2), batch_size=(batch,), seed=0, device=device,
                  observation="distance", max_steps=steps)
    td, gen, finished = env.reset(), torch.Generator().manual_seed(1), 0
    for t in range(steps):
        td["action"] = torch.randint(125, (batch,), generator=gen).to(device)
        here = framed_cells(td["positions"].cpu(), env.width)
        free = framed_free_cells(td["grid"].cpu())
        per_agent = decode_joint_action(td["action"].cpu(), 3)
        cells, collided = resolve_framed_moves(here, per_agent, free, env.width)
        td = env.step(td)
        nxt = td["next"]
        if not torch.equal(framed_cells(nxt["positions"].cpu(), env.width), cells) or \
                not torch.equal(nxt["collided"].cpu(), collided):
            raise Disagreement(f"env on {device}, step {t}: its moves differ from the CPU rules")
        finished += int(nxt["done"].sum())
        td = nxt
    return {"env_steps": batch * steps, "episodes_done": finished}


def check_training(device: torch.device, compiled: bool = False) -> dict:
    """One batch of training (one update) and the final greedy evaluation, with and without loop_break, on ``device``.

    ``compiled``: also once with ``compile=true`` (and ``cudagraphs=true`` on CUDA).
    """
    overrides = ["experiment=random_10x10", f"device={device.type}", "total_frames=512", "frames_per_batch=512",
                 "env.num_envs=64", "env.max_steps=16", "updates_per_batch=1", "replay.memory_capacity=1024",
                 "replay.batch_size=64", "eval_episodes=8", "eval_interval=512", "checkpoint_interval=1000000",
                 "stop_on_success=false", "progress=false", "gif=false", "time_limit_s=null"]
    modes = {"greedy": ["loop_break=false"], "loop_break": ["loop_break=true"]}
    if compiled:
        modes["compiled"] = ["compile=true"] + (["cudagraphs=true"] if device.type == "cuda" else [])
    out = {}
    for mode, extra in modes.items():
        cfg = compose_config(*overrides, *extra)
        with tempfile.TemporaryDirectory() as run_dir:
            result = train(cfg, Path(run_dir))
        out[mode] = {k: result[k] for k in ("frames", "updates", "success_rate", "soc_ratio", "collisions_per_episode")}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda", help="the device checked against the CPU (default cuda)")
    parser.add_argument("--instances", type=int, default=4096, help="random instances per case")
    parser.add_argument("--steps", type=int, default=16, help="random-action steps per instance")
    parser.add_argument("--compile", action="store_true",
                        help="also train with compile=true (and cudagraphs=true on CUDA): about a minute more")
    args = parser.parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print("no CUDA device; nothing to check")
        return 0
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(f"device: {device} ({name}), torch {torch.__version__}")
    try:
        start = time.perf_counter()
        d = check_dynamics(device, args.instances, args.steps)
        print(f"dynamics: {len(CASES)} cases x {args.instances} instances x {args.steps} steps, "
              f"{d['agent_steps']:,} agent-steps, {d['cancelled']:,} cancelled moves, "
              f"{d['crowded']:,} instance-steps with 3+ cancelled moves: cpu and {device} agree "
              f"({time.perf_counter() - start:.1f}s)")
        e = check_env(device, batch=256, steps=32)
        print(f"env: {e['env_steps']:,} env-steps on {device}, {e['episodes_done']:,} done flags, moves as on cpu")
        for mode, r in check_training(device, args.compile).items():
            print(f"train+evaluate ({mode}) on {device}: {r['frames']} frames, {r['updates']} update(s), "
                  f"success {r['success_rate']:.3f}, SOC ratio {r['soc_ratio']:.3f}, "
                  f"collisions/ep {r['collisions_per_episode']:.2f}")
    except Disagreement as err:
        print(f"DISAGREEMENT: {err}", file=sys.stderr)
        return 1
    print("ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
