"""The notebooks in ``notebooks/`` run top to bottom and are stored without outputs.

Each notebook is executed with nbclient in a fresh kernel on this interpreter (a kernelspec
written for the test, so an installed ``python3`` kernel of another environment is never
picked), on CPU, with the kernel's working directory and ``TMPDIR`` in pytest's temporary
directory: the notebooks train (or sweep) from scratch there and leave nothing behind. ``MAPF_NOTEBOOK_QUICK``
shortens their trainings to a smoke run (every cell still runs; the policies barely learn), so that
together they take about a minute on a 2-core CPU.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import AsyncKernelManager
from nbclient import NotebookClient

from mapf_torchrl.envs import HEURISTICS

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = ("inspect_rollouts.ipynb", "compare_heuristics.ipynb")
KERNEL_NAME = "mapf-torchrl-test"
CELL_TIMEOUT_S = 300
#: Variables that make the notebooks load existing runs instead of training, and a backend that would hide plots.
UNSET = ("MAPF_RUN_DIR", "MAPF_MULTIRUN_DIR", "MPLBACKEND")


@pytest.fixture(scope="module")
def kernel_dir(tmp_path_factory) -> Path:
    """A kernelspec directory whose one kernel runs ipykernel on ``sys.executable``."""
    root = tmp_path_factory.mktemp("kernels")
    spec = root / KERNEL_NAME
    spec.mkdir()
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    (spec / "kernel.json").write_text(json.dumps({"argv": argv, "display_name": KERNEL_NAME, "language": "python"}))
    return root


def execute(name: str, workdir: Path, kernel_dir: Path) -> nbformat.NotebookNode:
    """Run notebook ``name`` top to bottom in ``workdir``; a failing cell raises ``CellExecutionError``."""
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    specs = KernelSpecManager(kernel_dirs=[str(kernel_dir)])
    km = AsyncKernelManager(kernel_name=KERNEL_NAME, kernel_spec_manager=specs)
    client = NotebookClient(nb, km=km, timeout=CELL_TIMEOUT_S, resources={"metadata": {"path": str(workdir)}})
    env = {k: v for k, v in os.environ.items() if k not in UNSET}
    env.update(TMPDIR=str(workdir), PYTHONUNBUFFERED="1", CUDA_VISIBLE_DEVICES="", MAPF_NOTEBOOK_QUICK="1")
    client.execute(env=env)
    return nb


def outputs(nb: nbformat.NotebookNode, mime: str) -> list[str]:
    """The ``mime`` payloads of every display/result output of the executed notebook."""
    found = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if mime in out.get("data", {}):
                data = out["data"][mime]
                found.append("".join(data) if isinstance(data, list) else data)
    return found


def test_inspect_rollouts_runs_top_to_bottom(tmp_path, kernel_dir):
    nb = execute("inspect_rollouts.ipynb", tmp_path, kernel_dir)
    markdown = "\n".join(outputs(nb, "text/markdown"))
    # the rollout's key table, reward tables, top actions, heuristic sums and the replay batch tables
    assert "`next/reward_components/heuristic`" in markdown and "`action_value`" in markdown
    assert "**greedy policy**" in markdown and "**random policy**" in markdown
    assert all(f"| {h} |" in markdown for h in HEURISTICS), "every heuristic scores the CBS plan"
    assert "`next/observation`" in markdown and "| buffer index |" in markdown
    # inline plots (frames, reward components, Q heatmaps, heuristics) and the GIF animation
    assert len(outputs(nb, "image/png")) >= 5
    assert len(outputs(nb, "image/gif")) == 1


def test_compare_heuristics_runs_top_to_bottom(tmp_path, kernel_dir):
    nb = execute("compare_heuristics.ipynb", tmp_path, kernel_dir)
    markdown = "\n".join(outputs(nb, "text/markdown"))
    assert "| heuristic=none | 2 |" in markdown and "| heuristic=bfs | 2 |" in markdown, markdown
    assert len(outputs(nb, "image/png")) == 2, "learning curves and the success/SOC bars"
    assert not (tmp_path / "outputs").exists() and not (tmp_path / "multirun").exists()


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_stored_without_outputs(name):
    nb = nbformat.read(NOTEBOOK_DIR / name, as_version=4)
    nbformat.validate(nb)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name} cell {k} holds stale outputs"
