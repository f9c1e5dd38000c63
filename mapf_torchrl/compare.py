"""``python -m mapf_torchrl.compare <multirun dir>``: mean ± std over seeds per configuration.

Reads every ``eval.json`` below the directory (one per Hydra job), groups the
jobs by the overrides that differ between them, without ``seed`` (e.g. by heuristic), and writes
``compare.md``, ``compare.csv`` and ``compare_curves.png`` into that directory:
final greedy success, SOC/optimal, and frames and wall time to first reach
100 % greedy success (mean ± std over the seeds that reached it, with the count).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from .utils import fail, write_text_atomic

COLUMNS = ("success_rate", "soc_ratio", "frames_to_success", "wall_s_to_success")


def load_runs(root: str | Path) -> list[dict]:
    """One record per job: its group label, seed, final metrics and learning curve."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: no such directory")
    runs = []
    for path in sorted(root.rglob("eval.json")):
        if "evaluate" in path.relative_to(root).parts:
            continue  # evaluate.py outputs inside a run dir are not training jobs
        result = json.loads(path.read_text())
        overrides_file = path.parent / ".hydra" / "overrides.yaml"
        overrides = yaml.safe_load(overrides_file.read_text()) if overrides_file.exists() else []
        overrides = [o for o in overrides if not o.startswith(("seed=", "hydra"))]
        runs.append({"overrides": overrides, "seed": result.get("seed"),
                     "result": result, "curve": result.get("curve", []), "dir": str(path.parent)})
    if not runs:
        raise ValueError(f"{root}: no eval.json below it; point compare at a multirun directory")
    # Label each job by the overrides that vary across the jobs (what the sweep compares), not the shared ones.
    shared = set.intersection(*(set(r["overrides"]) for r in runs))
    for r in runs:
        label = " ".join(o for o in r["overrides"] if o not in shared)
        r["label"] = label or f"heuristic={r['result'].get('heuristic')}"
    return runs


def first_success(curve: list[dict]) -> tuple[float, float]:
    """Frames and wall seconds at the first evaluation with 100 % greedy success (nan if never)."""
    for p in curve:
        if p["success_rate"] >= 1.0:
            return float(p["frames"]), float(p["wall_time_s"])
    return math.nan, math.nan


def _mean_std(values: list[float]) -> tuple[float, float, int]:
    vals = [v for v in values if v is not None and not math.isnan(v)]  # eval.json writes NaN as null
    if not vals:
        return math.nan, math.nan, 0
    return float(np.mean(vals)), float(np.std(vals)), len(vals)


def table(runs: list[dict]) -> list[dict]:
    """Aggregate rows, one per group label."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        groups[r["label"]].append(r)
    rows = []
    for label, rs in sorted(groups.items()):
        firsts = [first_success(r["curve"]) for r in rs]
        values = {
            "success_rate": [r["result"]["success_rate"] for r in rs],
            "soc_ratio": [r["result"]["soc_ratio"] for r in rs],
            "frames_to_success": [f for f, _ in firsts],
            "wall_s_to_success": [w for _, w in firsts],
        }
        row = {"group": label, "seeds": len(rs)}
        for col in COLUMNS:
            row[f"{col}_mean"], row[f"{col}_std"], row[f"{col}_n"] = _mean_std(values[col])
        rows.append(row)
    return rows


def _fmt(mean: float, std: float, n: int, total: int, digits: int) -> str:
    if n == 0:
        return "—"
    text = f"{mean:.{digits}f} ± {std:.{digits}f}"
    return text if n == total else f"{text} ({n}/{total})"


def to_markdown(rows: list[dict]) -> str:
    head = "| group | seeds | final success | SOC / optimal | frames to 100% success | wall s to 100% success |\n"
    head += "|---|---|---|---|---|---|\n"
    lines = []
    for r in rows:
        cells = [_fmt(r[f"{c}_mean"], r[f"{c}_std"], r[f"{c}_n"], r["seeds"], d)
                 for c, d in zip(COLUMNS, (2, 3, 0, 1))]
        lines.append(f"| {r['group']} | {r['seeds']} | " + " | ".join(cells) + " |")
    note = "\nmean ± std over seeds; (k/n): only k of n seeds reached it or solved any episode.\n"
    return head + "\n".join(lines) + "\n" + note


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def plot_curves(runs: list[dict], path: Path) -> None:
    """Mean ± std greedy success against frames, per group (curves interpolated on a common grid)."""
    from .plots import Figure, save_figure

    groups: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        if r["curve"]:
            groups[r["label"]].append(r)
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    for label, rs in sorted(groups.items()):
        end = max(r["curve"][-1]["frames"] for r in rs)
        grid = np.linspace(0, end, 100)
        ys = np.stack([np.interp(grid, [p["frames"] for p in r["curve"]], [p["success_rate"] for p in r["curve"]])
                       for r in rs])
        mean, std = ys.mean(0), ys.std(0)
        ax.plot(grid, mean, label=f"{label} ({len(rs)} seeds)")
        ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
    ax.set(xlabel="frames", ylabel="greedy success rate", ylim=(-0.05, 1.05))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def compare(root: str | Path) -> list[dict]:
    """Write compare.md, compare.csv and compare_curves.png into ``root``; return the rows."""
    root = Path(root)
    runs = load_runs(root)
    rows = table(runs)
    write_text_atomic(root / "compare.md", to_markdown(rows))
    write_text_atomic(root / "compare.csv", to_csv(rows))
    plot_curves(runs, root / "compare_curves.png")
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m mapf_torchrl.compare", description=__doc__.split("\n")[0])
    parser.add_argument("multirun_dir", help="a Hydra multirun directory (or any folder of training runs)")
    args = parser.parse_args(argv)
    try:
        rows = compare(args.multirun_dir)
    except ValueError as err:
        fail(str(err))
    print(to_markdown(rows))
    print(f"wrote compare.md, compare.csv, compare_curves.png into {args.multirun_dir}")


if __name__ == "__main__":
    main()
