"""pyproject.toml lists every package folder, so a wheel ships them all and setuptools has nothing to warn about."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_folder_is_a_listed_package():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    folders = {"mapf_torchrl." + ".".join(p.relative_to(ROOT / "mapf_torchrl").parts)
               for p in (ROOT / "mapf_torchrl").rglob("*") if p.is_dir() and p.name not in ("__pycache__", "data")}
    folders |= {"mapf_torchrl.conf." + ".".join(p.relative_to(ROOT / "conf").parts)
                for p in (ROOT / "conf").rglob("*") if p.is_dir() and any(p.glob("*.yaml"))}
    assert folders | {"mapf_torchrl", "mapf_torchrl.conf"} == listed
    assert cfg["package-dir"] == {"mapf_torchrl.conf": "conf"}
