"""Learning-curve pictures (matplotlib, Agg backend), written atomically."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .utils import atomic_path  # noqa: E402


def save_learning_curve(curve: Sequence[dict], path: str | Path, title: str = "") -> None:
    """Greedy success rate and SOC/optimal against frames, from a run's evaluation points."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
    frames = [p["frames"] for p in curve]
    ax1.plot(frames, [p["success_rate"] for p in curve], marker="o")
    ax1.set(xlabel="frames", ylabel="greedy success rate", ylim=(-0.05, 1.05))
    ax2.plot(frames, [p["soc_ratio"] for p in curve], marker="o", color="tab:orange")
    ax2.axhline(1.0, color="grey", lw=0.8, ls="--")
    ax2.set(xlabel="frames", ylabel="SOC / optimal (solved episodes)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def save_ratio_histogram(ratios: Sequence[float], path: str | Path) -> None:
    """Distribution of per-episode SOC / optimal over solved episodes."""
    fig, ax = plt.subplots(figsize=(5, 3.4))
    if ratios:
        ax.hist(ratios, bins=20, color="tab:blue", edgecolor="white")
    ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    ax.set(xlabel="SOC / optimal (solved episodes)", ylabel="episodes", title=f"{len(ratios)} solved episodes")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
