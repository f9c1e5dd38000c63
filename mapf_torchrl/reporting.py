"""What evaluation reports: per-episode rows aggregated into metrics, the reference note and the breakdown tables.

:func:`~mapf_torchrl.evaluation.evaluate` plays the episodes and writes one row per episode; this module owns
what is made of those rows: the metrics (:func:`summarize_rows`, :func:`scalar_metrics` without the
per-episode lists :data:`PER_EPISODE`), two policies' SOC on the instances both solved (:func:`paired_soc`),
the line that says which planner gave the references (:func:`reference_note`), and the success and
SOC/optimal tables per obstacle density and per optimal makespan (:func:`breakdown`, :data:`DENSITY_BINS`,
:data:`MAKESPAN_BINS`; as markdown by :func:`breakdown_markdown`).
"""

from __future__ import annotations

import math

import numpy as np


def _mean(xs) -> float:
    """The mean of ``xs``, nan where empty."""
    return float(np.mean(xs)) if len(xs) else math.nan


def summarize_rows(rows: list[dict]) -> dict:
    """Aggregate per-episode rows (see :func:`~mapf_torchrl.evaluation.evaluate`) into the reported metrics."""
    solved = [r for r in rows if r["success"]]
    ref = [r for r in solved if r["opt_soc"]]
    return {
        "episodes": len(rows),
        "success_rate": _mean([r["success"] for r in rows]),
        "csr": _mean([r["success"] for r in rows]),
        "isr": _mean([r["isr"] for r in rows]),
        "sum_of_costs": _mean([r["soc"] for r in solved]),
        "makespan": _mean([r["makespan"] for r in solved]),
        "optimal_sum_of_costs": _mean([r["opt_soc"] for r in ref]) if ref else _mean(
            [r["opt_soc"] for r in rows if r["opt_soc"]]
        ),
        "soc_ratio": _mean([r["soc"] / r["opt_soc"] for r in ref]),
        "makespan_ratio": _mean([r["makespan"] / r["opt_makespan"] for r in ref if r["opt_makespan"]]),
        "collisions_per_episode": _mean([r["collisions"] for r in rows]),
        "optimal_solved": _mean([r["reference"] == "cbs" for r in rows]),
        "reference_solved": _mean([r["opt_soc"] is not None for r in rows]),
        "soc_ratios": [r["soc"] / r["opt_soc"] for r in ref],
        "rows": rows,
    }


def paired_soc(rows: list[dict], other: list[dict]) -> dict:
    """SOC / reference of two policies on the instances both solved (matched by their ``instance`` key).

    A policy that solves more, and so harder, instances pays for them in its mean SOC ratio; on the
    instances both solved the two ratios compare like with like.

    Returns:
        ``{"episodes", "soc_ratio", "other_soc_ratio", "difference_se"}``: how many instances both solved with a
        reference, each policy's mean per-episode ratio on them (nan where none), and the standard error of the
        mean per-instance difference ``soc_ratio − other_soc_ratio`` (nan under two instances): a difference
        within about two of it is noise.
    """
    theirs = {r["instance"]: r for r in other if r["success"] and r["opt_soc"]}
    both = [(r, theirs[r["instance"]]) for r in rows if r["success"] and r["opt_soc"] and r["instance"] in theirs]
    mine = np.array([a["soc"] / a["opt_soc"] for a, _ in both])
    their = np.array([b["soc"] / b["opt_soc"] for _, b in both])
    se = float(np.std(mine - their, ddof=1) / math.sqrt(len(both))) if len(both) > 1 else math.nan
    return {"episodes": len(both), "soc_ratio": _mean(mine), "other_soc_ratio": _mean(their), "difference_se": se}


def reference_note(metrics: dict) -> str:
    """``""`` when CBS gave every reference; else the share of the episodes each reference covers."""
    refs = [r["reference"] or "none" for r in metrics["rows"]]
    if all(ref == "cbs" for ref in refs):
        return ""
    shares = {ref: refs.count(ref) / len(refs) for ref in sorted(set(refs), key=lambda x: (x != "cbs", x))}
    return " | reference: " + ", ".join(f"{'CBS' if ref == 'cbs' else ref} {percent(share)}"
                                        for ref, share in shares.items())


def percent(share: float) -> str:
    """``share`` as a whole percentage, except that a share above 0 never reads 0% nor one below 1 reads 100%."""
    text = f"{share:.0%}"
    if text == "0%" and share > 0:
        return "<1%"
    if text == "100%" and share < 1:
        return ">99%"
    return text


#: Per-episode entries of the metrics dict; :func:`scalar_metrics` drops them.
PER_EPISODE = ("soc_ratios", "rows")


def scalar_metrics(metrics: dict) -> dict:
    """The aggregate numbers of :func:`~mapf_torchrl.evaluation.evaluate`'s metrics, without the per-episode lists."""
    return {k: v for k, v in metrics.items() if k not in PER_EPISODE}


#: Bin edges of :func:`breakdown`: obstacle density and the optimal makespan (longest optimal path).
DENSITY_BINS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 1.0)
MAKESPAN_BINS = (1, 4, 7, 10, 13, 16, 20, 1_000_000)


def breakdown(rows: list[dict]) -> dict[str, list[dict]]:
    """Success and SOC/optimal per obstacle-density bin and per optimal-makespan bin (empty bins left out)."""

    def table(key, edges, fmt):
        out = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            part = [r for r in rows if r[key] is not None and lo <= r[key] < hi]
            if part:
                m = summarize_rows(part)
                out.append({"bin": fmt(lo, hi), "episodes": len(part), "success_rate": m["success_rate"],
                            "soc_ratio": m["soc_ratio"], "makespan_ratio": m["makespan_ratio"]})
        return out

    return {
        "by_density": table("density", DENSITY_BINS, lambda lo, hi: f"[{lo:.2f}, {hi:.2f})"),
        "by_optimal_makespan": table(
            "opt_makespan", MAKESPAN_BINS, lambda lo, hi: f"{lo}-{hi - 1}" if hi < 1_000_000 else f">={lo}"
        ),
    }


def breakdown_markdown(tables: dict) -> str:
    """The per-density and per-optimal-makespan tables of :func:`breakdown` as markdown."""
    lines = []
    for title, rows in (("obstacle density", tables["by_density"]),
                        ("optimal makespan", tables["by_optimal_makespan"])):
        lines += [f"| {title} | episodes | success | SOC/optimal |", "|---|---|---|---|"]
        lines += [f"| {r['bin']} | {r['episodes']} | {r['success_rate']:.3f} | {r['soc_ratio']:.3f} |" for r in rows]
        lines.append("")
    return "\n".join(lines)
