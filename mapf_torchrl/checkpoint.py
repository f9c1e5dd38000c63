"""Checkpoints: everything a run needs to continue exactly, written atomically."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import numpy as np
import torch

from .utils import atomic_path

CHECKPOINT = "checkpoint.pt"
REPLAY_DIR = "replay_buffer"


def rng_state(env_generator: torch.Generator) -> dict:
    """Python, NumPy, torch and env RNG states as plain tensors/lists (loadable with ``weights_only=True``)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": random.getstate(),
        "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, cached],
        "torch": torch.get_rng_state(),
        "env": env_generator.get_state(),
    }


def set_rng_state(state: dict, env_generator: torch.Generator) -> None:
    random.setstate(state["python"])
    kind, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"])
    env_generator.set_state(state["env"])


def save_checkpoint(run_dir: str | Path, payload: dict, replay=None) -> Path:
    """Write ``payload`` to ``run_dir/checkpoint.pt`` (and the replay buffer beside it) atomically."""
    run_dir = Path(run_dir)
    if replay is not None:
        tmp = run_dir / f".{REPLAY_DIR}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        replay.dumps(tmp)
        shutil.rmtree(run_dir / REPLAY_DIR, ignore_errors=True)
        tmp.rename(run_dir / REPLAY_DIR)
    path = run_dir / CHECKPOINT
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_checkpoint(run_dir: str | Path, key: str = "resume") -> dict:
    """Load ``run_dir/checkpoint.pt`` with ``weights_only=True``; ``ValueError`` if missing or corrupt.

    ``key`` names the option the directory came from in the error messages.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{key}={run_dir}: no such run directory")
    path = run_dir / CHECKPOINT
    if not path.is_file():
        raise ValueError(f"{key}={run_dir}: it has no {CHECKPOINT}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a truncated/corrupt file
        raise ValueError(f"{path} is corrupt or not a mapf_torchrl checkpoint ({type(err).__name__})") from None
