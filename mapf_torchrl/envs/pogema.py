"""The POGEMA benchmark's instance sets, their published results, and the instance-file loader.

The sets ship in ``mapf_torchrl/data/pogema`` (``SOURCE.md`` there says how POGEMA itself made them);
each file's sha256 is listed in that ``SOURCE.md`` and checked on load. A user's own instances use the
same format, a JSON list (optionally gzipped) of records::

    {"map_name": "my-map", "seed": 0, "grid": [[0, 1, ...], ...], "starts": [[row, col], ...], "goals": [...]}

``grid`` holds rows of 0 (free) and 1 (block); agent ``i`` starts at ``starts[i]`` and ends at ``goals[i]``.
"""

from __future__ import annotations

import dataclasses
import gzip
import hashlib
import json
import os
import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..utils import atomic_path
from .grid import Instance, validate_instance

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "pogema"


@dataclasses.dataclass(frozen=True)
class PogemaSet:
    """One instance set of the benchmark: its step limit and the maps its own summary script drops."""

    folder: str
    max_steps: int
    excluded_maps: tuple[str, ...] = ()


#: The benchmark's sets by the name ``env.set`` / ``suite=`` take.
POGEMA_SETS = {
    "puzzles": PogemaSet("05-puzzles", 128, ("puzzle-06",)),
    "random": PogemaSet("01-random", 128),
    "mazes": PogemaSet("02-mazes", 128),
    "warehouse": PogemaSet("03-warehouse", 128),
    "movingai": PogemaSet("04-movingai", 256),
}


@dataclasses.dataclass(frozen=True)
class BenchmarkInstance(Instance):
    """An :class:`Instance` with the map it was made on and the seed that placed its agents."""

    map_name: str = ""
    seed: int | None = None


def check_set(set_name: str) -> PogemaSet:
    """The :class:`PogemaSet` called ``set_name``; a ``ValueError`` naming the sets otherwise."""
    if set_name not in POGEMA_SETS:
        raise ValueError(f"unknown POGEMA set {set_name!r}: choose one of {', '.join(POGEMA_SETS)}")
    return POGEMA_SETS[set_name]


@lru_cache(maxsize=None)
def _listed_hashes() -> dict[str, str]:
    text = (DATA_DIR / "SOURCE.md").read_text()
    block = re.search(r"<!-- hashes -->\n```\n(.*?)```", text, re.S)
    return {name: digest for digest, name in (line.split() for line in block.group(1).splitlines() if line.strip())}


def _read_data(name: str):
    """A shipped data file, decoded, after checking its sha256 against ``SOURCE.md``."""
    path = DATA_DIR / name
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ValueError(f"POGEMA data file {path} cannot be read ({err.strerror})") from None
    expected = _listed_hashes().get(name)
    if hashlib.sha256(data).hexdigest() != expected:
        raise ValueError(f"POGEMA data file {path} does not match its sha256 in {DATA_DIR / 'SOURCE.md'}: "
                         "it is corrupted or not the shipped file; reinstall, or re-export it with "
                         "benchmarks/pogema_export.py")
    return json.loads(gzip.decompress(data))


def _records_to_instances(records, where: str) -> list[BenchmarkInstance]:
    if not isinstance(records, list) or not records:
        raise ValueError(f"{where}: expected a non-empty JSON list of instance records")
    out = []
    for k, rec in enumerate(records):
        if not isinstance(rec, dict) or not {"grid", "starts", "goals"} <= rec.keys():
            raise ValueError(f"{where}: record {k} needs the keys grid, starts and goals")
        try:
            inst = validate_instance(rec["grid"], rec["starts"], rec["goals"])
        except ValueError as err:
            raise ValueError(f"{where}: record {k} ({rec.get('map_name', 'unnamed')}): {err}") from None
        out.append(BenchmarkInstance(inst.grid, inst.starts, inst.goals, str(rec.get("map_name", f"instance-{k}")),
                                     rec.get("seed")))
    return out


def _select(instances: list[BenchmarkInstance], num_agents: int | None, what: str) -> list[BenchmarkInstance]:
    if num_agents is None:
        return instances
    counts = sorted({i.num_agents for i in instances})
    if num_agents not in counts:
        raise ValueError(f"{what} has no {num_agents}-agent instances; its agent counts are "
                         f"{', '.join(map(str, counts))}")
    return [i for i in instances if i.num_agents == num_agents]


def pogema_benchmark(set_name: str, num_agents: int | None = None) -> list[BenchmarkInstance]:
    """Every instance of a POGEMA set (``puzzles``, ``random``, ``mazes``, ``warehouse``, ``movingai``).

    Args:
        set_name: a key of :data:`POGEMA_SETS`.
        num_agents: keep only the instances with this many agents (one the set has).

    Returns:
        The instances in the set's order (map, agent count, seed), maps excluded by the benchmark's own
        summary (``puzzle-06``) included: :data:`POGEMA_SETS` names them.
    """
    check_set(set_name)
    return _select(list(_set_instances(set_name)), num_agents, f"POGEMA set {set_name!r}")


@lru_cache(maxsize=None)
def _set_instances(set_name: str) -> tuple[BenchmarkInstance, ...]:
    return tuple(_records_to_instances(_read_data(f"{set_name}.json.gz"), f"POGEMA set {set_name}"))


def load_instances(path: str | os.PathLike, num_agents: int | None = None) -> list[BenchmarkInstance]:
    """A user's instance file (the module's JSON format, ``.gz`` allowed), each record validated."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ValueError(f"instance file {path} cannot be read ({err.strerror})") from None
    try:
        records = json.loads(gzip.decompress(data) if data[:2] == b"\x1f\x8b" else data)
    except (ValueError, OSError, EOFError) as err:
        raise ValueError(f"instance file {path} is not JSON (or gzipped JSON): {err}") from None
    return _select(_records_to_instances(records, f"instance file {path}"), num_agents, f"instance file {path}")


def instance_records(instances) -> list[dict]:
    """The module's JSON records of ``instances`` (:class:`Instance` or :class:`BenchmarkInstance`)."""
    return [{"map_name": getattr(inst, "map_name", "") or f"instance-{k}", "seed": getattr(inst, "seed", None),
             "grid": np.asarray(inst.grid).astype(int).tolist(), "starts": np.asarray(inst.starts).tolist(),
             "goals": np.asarray(inst.goals).tolist()} for k, inst in enumerate(instances)]


def write_instances(path: str | os.PathLike, instances) -> Path:
    """Write ``instances`` as an instance file :func:`load_instances` reads (gzipped where ``path`` ends in
    ``.gz``), atomically; each is validated first, so a file written is a file that loads."""
    instances = list(instances)
    if not instances:
        raise ValueError("write_instances: no instances to write")
    records = instance_records(instances)
    _records_to_instances(records, f"instance file {path}")  # one ValueError naming the bad record
    data = json.dumps(records, separators=(",", ":")).encode()
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(gzip.compress(data, mtime=0) if path.suffix == ".gz" else data)
    return path


def published_results(set_name: str) -> dict[str, list[dict]]:
    """The published per-instance results of a set: ``{algorithm: [{map_name, num_agents, seed, CSR, …}]}``."""
    check_set(set_name)
    return _read_data(f"{set_name}.published.json.gz")
