"""Write the POGEMA tables of README.md and benchmarks/RESULTS.md from the committed benchmark results.

Reads ``benchmarks/results/pogema/<suite>-<tag>/benchmark.json`` (made by ``benchmarks/pogema_suite.sh``,
each with its command in ``config``) and ``benchmarks/results/pogema/check.json`` (``pogema_check.py``), and
rewrites the text between the ``<!-- pogema:… -->`` markers::

    python benchmarks/pogema_tables.py           # rewrite README.md and benchmarks/RESULTS.md
    python benchmarks/pogema_tables.py --check   # exit 1 if either differs from what the results give
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

from mapf_torchrl.utils import write_text_atomic

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "pogema"
#: Published rows shown in the README's compact table (RESULTS.md shows them all).
README_PUBLISHED = ("LaCAM", "SCRIMP", "DCC", "MAPF-GPT-DDG-2M", "MAPF-GPT-2M", "QPLEX", "IQL")


def load_runs() -> dict[str, list[dict]]:
    """``{suite: [benchmark.json, …]}``, in a fixed order (by directory name)."""
    runs: dict[str, list[dict]] = {}
    for path in sorted(RESULTS.glob("*/benchmark.json")):
        result = json.loads(path.read_text())
        result["dir"] = path.parent.relative_to(ROOT).as_posix()
        runs.setdefault(result["suite"], []).append(result)
    return runs


def command(result: dict) -> str:
    cfg = result["config"]
    args = [f"suite={cfg['suite']}", f"policy={cfg['policy']}"]
    args += ["loop_break=true"] if cfg["loop_break"] else []
    return "python -m mapf_torchrl.benchmark " + " ".join(args)


def cell(entry: dict | None, ratio: bool = True) -> str:
    if entry is None or entry.get("CSR") is None:
        return "–"
    text = f"{entry['CSR']:.3f}"
    r = entry.get("SoC_over_ref")
    if ratio and r is not None and not (isinstance(r, float) and math.isnan(r)):
        text += f" ({r:.2f})"
    return text


def compact_table(suite: str, results: list[dict], published_names=README_PUBLISHED) -> list[str]:
    """Rows: our runs, then published algorithms; columns: agent counts; cell: CSR (SoC over the reference)."""
    counts = sorted({s["num_agents"] for r in results for s in r["summary"]})
    lines = [f"| `{suite}` | " + " | ".join(f"{n} agents" for n in counts) + " |",
             "|---|" + "---|" * len(counts)]
    for r in results:
        by_n = {s["num_agents"]: s for s in r["summary"]}
        lines.append(f"| **{r['label']}** | " + " | ".join(cell(by_n.get(n)) for n in counts) + " |")
    published = results[0]["published"]
    for name in published_names or sorted(published):
        if name in published:
            by_n = {s["num_agents"]: s for s in published[name]}
            lines.append(f"| {name} (published) | " + " | ".join(cell(by_n.get(n)) for n in counts) + " |")
    return lines


def readme_block(runs) -> str:
    lines = []
    for suite in ("puzzles", "random", "mazes"):
        if suite in runs:
            lines += compact_table(suite, runs[suite]) + [""]
    return "\n".join(lines)


def results_block(runs) -> str:
    lines = []
    for suite, results in runs.items():
        lines += [f"### `{suite}`", ""]
        lines += compact_table(suite, results, published_names=None) + [""]
        lines += ["| run | command | instances | wall s | results |", "|---|---|---|---|---|"]
        for r in results:
            lines.append(f"| {r['label']} | `{command(r)}` | {len(r['rows'])} | {r['wall_s']:.0f} | `{r['dir']}` |")
        lines.append("")
    speed = RESULTS / "throughput_collisions.json"
    if speed.is_file():
        data = json.loads(speed.read_text())
        rows = {(r["batch_size"], r["num_agents"], r["collisions"]): r["mapf_torchrl_agent_steps_per_s"]
                for r in data["results"] if r["device"] == "cpu"}
        lines += ["### The collision rules' cost", "",
                  f"`python benchmarks/env_throughput.py --skip-pogema --batch-sizes 1024 8192 --agents 2 4 "
                  f"--repeats 5 --collisions classic pogema` ({data['date'][:10]}, {data['machine']}):", "",
                  "| B | n | classic agent-steps/s | pogema agent-steps/s | pogema / classic |", "|---|---|---|---|---|"]
        for (b, n, rule), rate in rows.items():
            if rule == "classic" and (b, n, "pogema") in rows:
                other = rows[(b, n, "pogema")]
                lines.append(f"| {b} | {n} | {rate:,.0f} | {other:,.0f} | {other / rate:.3f} |")
        lines.append("")
    check = RESULTS / "check.json"
    if check.is_file():
        data = json.loads(check.read_text())
        lines += ["### Are these the benchmark's instances?", "", f"`{data['command']}` ({data['date']}):", "",
                  "| set | agents | instances | proven optimum (exhaustive / CBS) | = LaCAM | < LaCAM | > LaCAM | "
                  "proven infeasible |", "|---|---|---|---|---|---|---|---|"]
        for e in data["results"]:
            lines.append(f"| {e['set']} | {e['num_agents']} | {e['instances']} | {e['proven_optimal']} "
                         f"({e['by']['exhaustive']} / {e['by']['cbs']}) | {e['equal_to_lacam']} | "
                         f"{e['below_lacam']} | {e['above_lacam']} | {e['proven_infeasible']} |")
        lines.append("")
    return "\n".join(lines)


def replace_block(text: str, name: str, block: str) -> str:
    pattern = re.compile(rf"(<!-- pogema:{name} -->\n)(.*?)(<!-- /pogema:{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"error: no <!-- pogema:{name} --> … <!-- /pogema:{name} --> markers")
    return pattern.sub(lambda m: m.group(1) + block + m.group(3), text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 on a difference")
    args = parser.parse_args()
    runs = load_runs()
    targets = {ROOT / "README.md": ("table", readme_block(runs)),
               ROOT / "benchmarks" / "RESULTS.md": ("results", results_block(runs))}
    stale = []
    for path, (name, block) in targets.items():
        text = path.read_text()
        new = replace_block(text, name, block)
        if new != text:
            stale.append(path.name)
            if not args.check:
                write_text_atomic(path, new)
    if args.check and stale:
        print(f"error: {', '.join(stale)} differ from benchmarks/results/pogema; run benchmarks/pogema_tables.py",
              file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
