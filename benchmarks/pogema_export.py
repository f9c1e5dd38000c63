"""Export the POGEMA benchmark's instance sets with POGEMA's own generator, and its published results.

Runs inside the separate POGEMA venv (its pins clash with this project's), so it must not
import ``mapf_torchrl``::

    python3 -m venv benchmarks/.pogema-venv
    benchmarks/.pogema-venv/bin/pip install pogema==1.4.0 pyyaml
    benchmarks/.pogema-venv/bin/python benchmarks/pogema_export.py --shared ../shared/pogema-benchmark

For every (map, agent count, seed) of a set's evaluation config it builds
``GridConfig(map=<the map>, num_agents=N, seed=S, max_episode_steps=<the set's>,
on_target="nothing", collision_system="soft", observation_type="MAPF")``, resets, and reads
the obstacles, starts and targets without POGEMA's border padding. It writes, under
``mapf_torchrl/data/pogema/``:

* ``<set>.json.gz``: the instances, a list of ``{"map_name", "seed", "grid", "starts", "goals"}``
  records (the format ``mapf_torchrl.envs.load_instances`` reads; cells are ``(row, col)``);
* ``<set>.published.json.gz``: every published per-instance result, ``{algorithm: [record, …]}``
  with ``map_name``, ``num_agents``, ``seed`` (null where the source did not record it), ``CSR``,
  ``ISR``, ``SoC``, ``makespan``;
* the sha256 of each file, between the ``hashes`` markers of ``SOURCE.md``, which the loader checks.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import itertools
import json
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import yaml

SETS = {"puzzles": "05-puzzles", "random": "01-random", "mazes": "02-mazes", "warehouse": "03-warehouse",
        "movingai": "04-movingai"}
OUT = Path(__file__).resolve().parent.parent / "mapf_torchrl" / "data" / "pogema"
METRICS = ("CSR", "ISR", "SoC", "makespan")


def grid_values(spec):
    """A config entry: a ``grid_search`` list or one value."""
    return list(spec["grid_search"]) if isinstance(spec, dict) else [spec]


def export_instances(folder: Path) -> tuple[list[dict], int]:
    from pogema import GridConfig, pogema_v0

    env_cfg = yaml.safe_load((folder / f"{folder.name}.yaml").read_text())["environment"]
    maps = yaml.safe_load((folder / "maps.yaml").read_text())
    records = []
    for map_name, num_agents, seed in itertools.product(
        grid_values(env_cfg["map_name"]), grid_values(env_cfg["num_agents"]), grid_values(env_cfg["seed"])
    ):
        config = GridConfig(map=maps[map_name], num_agents=num_agents, seed=seed,
                            max_episode_steps=env_cfg["max_episode_steps"], on_target="nothing",
                            collision_system="soft", observation_type="MAPF")
        env = pogema_v0(grid_config=config)
        env.reset()
        grid = np.asarray(env.grid.get_obstacles(ignore_borders=True)).astype(int)
        records.append({
            "map_name": map_name, "seed": int(seed), "grid": grid.tolist(),
            "starts": [list(map(int, p)) for p in env.grid.get_agents_xy(ignore_borders=True)],
            "goals": [list(map(int, p)) for p in env.grid.get_targets_xy(ignore_borders=True)],
        })
    return records, int(env_cfg["max_episode_steps"])


def published(folder: Path) -> dict:
    env_cfg = yaml.safe_load((folder / f"{folder.name}.yaml").read_text())["environment"]
    default_seed = env_cfg["seed"] if not isinstance(env_cfg["seed"], dict) else None
    out = {}
    for path in sorted(folder.glob("*.json")):
        rows = []
        for rec in json.loads(path.read_text()):
            g = rec["env_grid_search"]
            rows.append({"map_name": g.get("map_name", env_cfg["map_name"]), "num_agents": int(g["num_agents"]),
                         "seed": g.get("seed", default_seed),  # None: not recorded (EPH on warehouse)
                         **{k: rec["metrics"][k] for k in METRICS}})
        out[path.stem] = rows
    return out


def write_gz(path: Path, payload) -> str:
    data = gzip.compress(json.dumps(payload, separators=(",", ":")).encode(), mtime=0)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)
    return hashlib.sha256(data).hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "pogema-benchmark"))
    parser.add_argument("--sets", nargs="+", default=list(SETS))
    args = parser.parse_args()

    import pogema

    OUT.mkdir(parents=True, exist_ok=True)
    hashes = {}
    for name in args.sets:
        folder = Path(args.shared) / SETS[name]
        records, steps = export_instances(folder)
        hashes[f"{name}.json.gz"] = write_gz(OUT / f"{name}.json.gz", records)
        hashes[f"{name}.published.json.gz"] = write_gz(OUT / f"{name}.published.json.gz", published(folder))
        print(f"{name}: {len(records)} instances, {steps} steps (pogema {pogema.__version__})")
    source = OUT / "SOURCE.md"
    text = source.read_text()
    block = re.search(r"<!-- hashes -->\n```\n(.*?)```\n<!-- /hashes -->", text, re.S)
    old = dict(line.split()[::-1] for line in block.group(1).splitlines() if line.strip())
    old.update(hashes)
    lines = "".join(f"{h}  {f}\n" for f, h in sorted(old.items()))
    source.write_text(text[: block.start(1)] + lines + text[block.end(1):])
    print(f"hashes -> {source}")


if __name__ == "__main__":
    main()
