"""Replay bytes per transition, observations stored as float32 against the compact uint8 codec.

Builds the training pipeline's own learner (``algorithms``: ``Algorithm.build``) for a per-agent run
(``algo=iql``, agent-centric ``distance`` planes) and the joint ``dqn``, fills its buffer with a few
random-action transitions and reads the bytes of one stored row, with
:class:`~mapf_torchrl.samplers.CompactObservations` and without it::

    python benchmarks/replay_memory.py            # n = 2, 16, 64 (64 on 20x20 maps)

Prints a markdown table and writes ``benchmarks/results/replay_memory.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from mapf_torchrl import builders as B
from mapf_torchrl.algorithms import get_algo
from mapf_torchrl.cli import compose_config
from mapf_torchrl.samplers import make_replay
from mapf_torchrl.utils import provenance, write_json_atomic

#: (algo, agents, map side): the per-agent planes grow with n·H·W, the joint ones with (1 + 2n)·H·W.
CASES = (("dqn", 2, 10), ("iql", 2, 10), ("iql", 16, 10), ("iql", 64, 20))


def row_bytes(replay) -> int:
    """Bytes of one stored transition (the storage is allocated at capacity: one row of each entry)."""
    stored = replay.storage._storage
    return sum(v[0].numel() * v.element_size() for v in stored.values(True, True))


def measure(algo: str, n: int, side: int) -> dict:
    cfg = compose_config(f"algo={algo}", "experiment=random_10x10", f"env.num_agents={n}", f"env.height={side}",
                         f"env.width={side}", "replay.memory_capacity=1024", "replay.batch_size=8", "device=cpu")
    env = B.make_env(cfg, num_envs=8, device=torch.device("cpu"))
    learner = get_algo(cfg).build(env)
    plain = make_replay(cfg.replay, env.device)  # the same buffer without the codec
    td = env.reset()
    for _ in range(2):
        td = env.rand_step(td)
        learner.extend(td)
        plain.extend(td.select(*learner.replay_keys).reshape(-1))
        td = step_mdp(td)
    compact, full = row_bytes(learner.replay), row_bytes(plain)
    return {"algo": algo, "agents": n, "map": f"{side}x{side}", "observation": cfg.observation.name,
            "float32_bytes": full, "compact_bytes": compact, "ratio": full / compact,
            "gib_at_default_capacity_float32": full * 100_000 / 2**30,
            "gib_at_default_capacity_compact": compact * 100_000 / 2**30}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "replay_memory.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = [measure(*case) for case in CASES]
    print("| algo | agents | map | bytes/transition float32 | compact (uint8) | ratio | GiB at 100k float32 "
          "| compact |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['algo']} | {r['agents']} | {r['map']} | {r['float32_bytes']:,} | {r['compact_bytes']:,} | "
              f"{r['ratio']:.2f} | {r['gib_at_default_capacity_float32']:.2f} | "
              f"{r['gib_at_default_capacity_compact']:.2f} |")
    write_json_atomic(args.out, {**provenance(), "rows": rows})


if __name__ == "__main__":
    main()
