"""Learning-curve pictures, written atomically.

Figures are made with ``matplotlib.figure.Figure`` rather than pyplot, so importing
the package never switches the backend of a notebook or another program.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from matplotlib.figure import Figure

from .utils import atomic_path


def save_figure(fig: Figure, path: str | Path) -> None:
    """Write ``fig`` to ``path`` as PNG, atomically."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")


def save_learning_curve(curve: Sequence[dict], path: str | Path, title: str = "") -> None:
    """Greedy success rate and SOC/optimal against frames, from a run's evaluation points."""
    fig = Figure(figsize=(10, 3.6))
    ax1, ax2 = fig.subplots(1, 2)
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
    save_figure(fig, path)


def save_ratio_histogram(ratios: Sequence[float], path: str | Path) -> None:
    """Distribution of per-episode SOC / optimal over solved episodes."""
    fig = Figure(figsize=(5, 3.4))
    ax = fig.subplots()
    if ratios:
        ax.hist(ratios, bins=20, color="tab:blue", edgecolor="white")
    ax.axvline(1.0, color="grey", lw=0.8, ls="--")
    ax.set(xlabel="SOC / optimal (solved episodes)", ylabel="episodes", title=f"{len(ratios)} solved episodes")
    fig.tight_layout()
    save_figure(fig, path)
