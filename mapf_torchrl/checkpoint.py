"""Checkpoints: everything a run needs to continue exactly, written atomically."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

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


#: MAPFEnv's per-element instance buffers, refilled at each (partial) reset: the instances of the episodes in flight.
ENV_BUFFERS = ("_blocked", "_starts", "_goals", "_dist", "_static_obs", "_free", "_goal_cells", "_agent_static")


def episode_state(collector, env) -> dict | None:
    """The episodes in flight at a batch boundary, which a fresh collector would otherwise reset.

    The single collector's carry (each element's state, ``episode_reward``), the env's instance
    of each element and its last output, and the random instance stream's buffered draws. ``None``
    for a collector without a carry here (multisync: the episodes live in its worker processes).
    """
    carrier = getattr(collector, "_carrier", None)
    if not isinstance(carrier, TensorDict) or env._last is None:
        return None
    state = {"carrier": carrier.clone().to_dict(), "last": env._last.clone().to_dict(),
             "env": {k: getattr(env, k).clone() for k in ENV_BUFFERS if hasattr(env, k)}}
    if getattr(env.source, "_buffer", None) is not None:
        state["stream"] = {"buffer": list(env.source._buffer), "next": env.source._next}
    return state


def set_episode_state(state: dict | None, collector, env) -> None:
    """Put back what :func:`episode_state` took (a no-op for ``None`` or a collector without a carry)."""
    carrier = getattr(collector, "_carrier", None)
    if state is None or not isinstance(carrier, TensorDict):
        return
    carrier.update(TensorDict(state["carrier"], batch_size=carrier.batch_size, device=carrier.device))
    env._last = TensorDict(state["last"], batch_size=env.batch_size, device=env.device)
    for key, value in state["env"].items():
        setattr(env, key, value.to(env.device))
    if "stream" in state:
        env.source._buffer = tuple(t.to(env.device) for t in state["stream"]["buffer"])
        env.source._next = state["stream"]["next"]
