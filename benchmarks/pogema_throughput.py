"""POGEMA 1.4.0 single-environment throughput, for ``benchmarks/env_throughput.py``.

Runs inside the separate POGEMA venv (``benchmarks/.pogema-venv``, whose pins clash
with this project's), so it must not import ``mapf_torchrl``: the caller passes the
map, starts and goals on the command line and reads one JSON object from stdout.

The configuration mirrors ``MAPFEnv`` on the same instance as closely as POGEMA allows:

* the same walled grid (its walls are map obstacles) and the same starts and goals
  (``agents_xy`` / ``targets_xy``, POGEMA's ``(x, y)`` is our ``(row, col)``);
* ``on_target="nothing"``: agents stay on the map at their goals and the episode
  terminates when all of them stand on their goals at once, as ``MAPFEnv`` terminates;
* ``collision_system="soft"``: vertex and edge conflicts cancel moves and cancellations
  cascade, the nearest of POGEMA's rules to classic MAPF;
* ``max_episode_steps`` equal to ``MAPFEnv``'s ``max_steps`` (64);
* POGEMA's default egocentric observation (``obs_radius=5``, three 11x11 planes per
  agent); ``MAPFEnv`` instead emits the whole map plus state tensors;
* uniform random per-agent actions drawn with numpy, and a reset whenever every agent
  is terminated or truncated (POGEMA has no vectorised or auto-reset mode outside
  its SampleFactory integration).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", required=True, help="rows joined by '/', '#' block, '.' free")
    parser.add_argument("--starts", required=True, help="JSON list of [row, col]")
    parser.add_argument("--goals", required=True, help="JSON list of [row, col]")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--max-steps", type=int, default=64)
    parser.add_argument("--obs-radius", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import pogema
    from pogema import GridConfig, pogema_v0

    rows = args.map.split("/")
    starts, goals = json.loads(args.starts), json.loads(args.goals)
    config = GridConfig(
        map=[[int(ch == "#") for ch in row] for row in rows],
        agents_xy=starts,
        targets_xy=goals,
        num_agents=len(starts),
        on_target="nothing",
        collision_system="soft",
        max_episode_steps=args.max_steps,
        obs_radius=args.obs_radius,
        seed=args.seed,
    )
    env = pogema_v0(grid_config=config)
    n = len(starts)
    rng = np.random.default_rng(args.seed)

    def run(steps: int) -> int:
        episodes = 0
        for actions in rng.integers(0, 5, size=(steps, n)).tolist():
            _, _, terminated, truncated, _ = env.step(actions)
            if all(t or u for t, u in zip(terminated, truncated)):
                env.reset()
                episodes += 1
        return episodes

    env.reset()
    run(args.warmup)
    start = time.perf_counter()
    episodes = run(args.steps)
    elapsed = time.perf_counter() - start
    print(
        json.dumps(
            {
                "pogema_version": pogema.__version__,
                "num_agents": n,
                "steps": args.steps,
                "episodes": episodes,
                "seconds": elapsed,
                "steps_per_s": args.steps / elapsed,
                "agent_steps_per_s": args.steps * n / elapsed,
            }
        )
    )


if __name__ == "__main__":
    main()
