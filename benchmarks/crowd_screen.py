"""Screen ways of playing one run's weights on the validation split's crowded cells, each against the run as trained::

    python benchmarks/crowd_screen.py benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed \\
        --set model.max_neighbours=4 --set model.comm_radius=7 \\
        --ensemble benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed,benchmarks/results/pogema/runs/...

A variant is the run with one play option changed (``--set KEY=VALUE``, one of ``runs.PLAY_OPTIONS``: no weight
changes) or the mean Q-values of several runs (``--ensemble``, comma-separated, greedy on the mean). Each plays
``val-random`` with 32, 48 and 64 agents and ``val-mazes`` with 32 and 64 (640 instances, where the shipped model
fails most; POGEMA's collision rule, 128 steps, pure) through ``benchmark.play``, on one thread. Each variant's
per-instance CSR goes to ``--out/<variant>.json`` (a variant already there is read, not played again); the table
is ``tables.crowd_screen_table``. A screen chooses what to play on the whole split (``validate.py``), not what ships.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable

import torch
from omegaconf import OmegaConf

from mapf_torchrl.benchmark import BenchmarkConfig, play
from mapf_torchrl.envs import load_instances
from mapf_torchrl.runs import Run, ensemble_of, load_per_agent_runs, parse_play_options, play_config
from mapf_torchrl.utils import provenance, write_json_atomic

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import tables  # noqa: E402

CELLS = (("val-random", 32), ("val-random", 48), ("val-random", 64), ("val-mazes", 32), ("val-mazes", 64))


@dataclasses.dataclass(frozen=True)
class Player:
    """What ``benchmark.play`` reads of a run: its algorithm, its config (the env's settings) and an actor factory."""

    algo: Any
    cfg: Any
    make_actor: Callable


def variant_player(base, kind: str, value: str) -> Player:
    """One variant of ``base`` (a loaded per-agent run) as a :class:`Player`."""
    if kind == "base":
        return Player(base.algo, base.cfg, base.make_actor)
    if kind == "set":
        cfg = OmegaConf.merge(base.cfg, play_config(base, parse_play_options([value])))
        run = Run(base.run_dir, cfg, base.checkpoint, base.key)
        return Player(run.algo, run.cfg, run.make_actor)
    run = ensemble_of(value.split(","))
    return Player(run.algo, run.cfg, run.make_actor)


def screen(base, name: str, kind: str, value: str, player: Player, out: Path) -> dict:
    """Play ``player`` (one variant of ``base``), or read it; returns its ``{"cells": {cell: [CSR, …]}, …}``."""
    path = out / f"{name}.json"
    if path.is_file():
        return json.loads(path.read_text())
    cfg = OmegaConf.structured(BenchmarkConfig)
    cfg.suite, cfg.policy, cfg.progress, cfg.batch = "screen", str(base.run_dir), False, 128
    cells, start = {}, time.perf_counter()
    for set_name, n in CELLS:
        instances = [i for i in load_instances(HERE / "validation" / f"{set_name}.json.gz") if i.num_agents == n]
        cells[f"{set_name} {n}"] = [row["CSR"] for row in play(cfg, instances, 128, "pogema", player)]
    result = {"run": base.run_dir.as_posix(), "variant": name, "kind": kind, "value": value, "cells": cells,
              "wall_s": time.perf_counter() - start, **provenance()}
    write_json_atomic(path, result)
    print(f"{name}: {result['wall_s']:.0f} s -> {path}", file=sys.stderr)
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a per-agent run directory")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a play-option variant")
    parser.add_argument("--ensemble", action="append", default=[], metavar="RUN,RUN,...", help="a mean-Q variant")
    parser.add_argument("--out", type=Path, default=tables.CROWD_SCREEN)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    variants = [("base", "base", "")] + [(s.replace("model.", ""), "set", s) for s in args.set]
    variants += [(f"ensemble{len(e.split(','))}", "ensemble", e) for e in args.ensemble]
    try:
        base = load_per_agent_runs([args.run], key="run")[0]
        players = [variant_player(base, kind, value) for _, kind, value in variants]  # every refusal before playing
    except ValueError as e:
        sys.exit(f"error: {e}")
    for (name, kind, value), player in zip(variants, players):
        screen(base, name, kind, value, player, args.out)
    print(tables.crowd_screen_table(args.out, [v[0] for v in variants]))


if __name__ == "__main__":
    main()
