"""Record POGEMA 1.4.0 episodes for ``tests/test_pogema.py``: random actions, every position at every step.

Runs inside the separate POGEMA venv (its pins clash with this project's), so it must not
import ``mapf_torchrl``::

    python3 -m venv benchmarks/.pogema-venv && benchmarks/.pogema-venv/bin/pip install pogema==1.4.0
    benchmarks/.pogema-venv/bin/python benchmarks/pogema_record.py --out tests/data/pogema_episodes.json

Each episode is a random map (POGEMA's own generator, ``size`` and ``density`` drawn per
episode) with ``on_target="nothing"`` and ``collision_system="soft"``, the benchmark's
settings. Actions are drawn uniformly, most of them moves, so that agents meet often.
Positions are read without POGEMA's border padding, as ``(row, col)`` (POGEMA's ``(x, y)``),
and actions are written in this project's ids (seed Table 2: up, down, right, left, stay).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import numpy as np

#: POGEMA's action ids (stay, up, down, left, right) to this project's (up 0, down 1, right 2, left 3, stay 4).
POGEMA_TO_OURS = (4, 0, 1, 3, 2)


def record(size: int, density: float, num_agents: int, seed: int, steps: int, rng) -> dict:
    from pogema import GridConfig, pogema_v0

    config = GridConfig(size=size, density=density, num_agents=num_agents, seed=seed, max_episode_steps=steps,
                        on_target="nothing", collision_system="soft", observation_type="MAPF", obs_radius=2)
    env = pogema_v0(grid_config=config)
    env.reset()
    grid = np.asarray(env.grid.get_obstacles(ignore_borders=True)).astype(int)
    positions = [env.grid.get_agents_xy(ignore_borders=True)]
    goals = env.grid.get_targets_xy(ignore_borders=True)
    actions = []
    for _ in range(steps):
        # Stay with probability 0.1: blocked movers and waiting occupants both happen.
        act = rng.choice(5, size=num_agents, p=[0.1, 0.225, 0.225, 0.225, 0.225]).tolist()
        _, _, terminated, truncated, _ = env.step(list(act))
        actions.append([POGEMA_TO_OURS[a] for a in act])
        positions.append(env.grid.get_agents_xy(ignore_borders=True))
        if all(terminated) or all(truncated):
            break
    return {
        "size": size, "density": density, "seed": seed,
        "grid": grid.tolist(),
        "goals": [list(map(int, g)) for g in goals],
        "actions": actions,
        "positions": [[list(map(int, p)) for p in step] for step in positions],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--episodes", type=int, default=48)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--seed", type=int, default=20261216)
    args = parser.parse_args()

    import pogema

    rng = np.random.default_rng(args.seed)
    episodes = []
    for k in range(args.episodes):
        size = int(rng.choice([4, 5, 6, 8, 11]))
        density = float(rng.choice([0.0, 0.15, 0.3]))
        free = int(size * size * (1 - density))
        num_agents = int(rng.integers(2, min(8, free // 3) + 1))
        episodes.append(record(size, density, num_agents, seed=k, steps=args.steps, rng=rng))
    payload = {"pogema_version": pogema.__version__, "seed": args.seed, "collision_system": "soft",
               "on_target": "nothing", "episodes": episodes}
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(args.out)) or ".", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(payload, f, separators=(",", ":"))
    os.chmod(tmp, 0o644)
    os.replace(tmp, args.out)
    moves = sum(len(e["actions"]) for e in episodes)
    print(f"{len(episodes)} episodes, {moves} joint steps, pogema {pogema.__version__} -> {args.out}")


if __name__ == "__main__":
    main()
