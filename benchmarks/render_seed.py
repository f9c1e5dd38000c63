"""Render the seed instances (2, 3, 4 agents) and a random-policy rollout on the 2-agent one.

Writes ``seed_instance_{n}.png`` and ``random_rollout_seed2.gif`` to ``--out``
(default ``benchmarks/figures``)::

    python benchmarks/render_seed.py
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from mapf_torchrl.envs import MAPFEnv, seed_instance
from mapf_torchrl.render import render_rollout_gif, render_state, save_png

FIGURES = Path(__file__).resolve().parent / "figures"


def seed_env(num_agents: int, max_steps: int = 64, seed: int = 0) -> MAPFEnv:
    """An unbatched MAPFEnv on the seed instance with ``num_agents`` agents."""
    inst = seed_instance(num_agents)
    return MAPFEnv(inst.grid, inst.starts, inst.goals, max_steps=max_steps, seed=seed)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=FIGURES, help="output folder")
    parser.add_argument("--cell", type=int, default=48, help="pixels per grid cell")
    parser.add_argument("--steps", type=int, default=64, help="random rollout length (episode cap)")
    parser.add_argument("--fps", type=float, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    for n in (2, 3, 4):
        env = seed_env(n)
        path = save_png(render_state(env.reset(), env, cell=args.cell), args.out / f"seed_instance_{n}.png")
        print(f"wrote {path}")

    torch.manual_seed(args.seed)  # the random policy samples from the action spec with torch's global RNG
    env = seed_env(2, max_steps=args.steps, seed=args.seed)
    rollout = env.rollout(args.steps)
    path = render_rollout_gif(rollout, env, args.out / "random_rollout_seed2.gif", fps=args.fps, cell=args.cell)
    steps = int(rollout["next", "step_count"][-1])
    print(f"wrote {path} ({steps} steps, {int(rollout['next', 'collisions'][-1])} cancelled moves)")


if __name__ == "__main__":
    main()
