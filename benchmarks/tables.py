"""Write the results tables of README.md and benchmarks/RESULTS.md from the committed results files.

Every generated table sits between ``<!-- NAME -->`` and ``<!-- /NAME -->`` markers; :data:`TABLES` maps each
NAME to its file and its renderer, which reads the table's results under ``benchmarks/results/`` (JSON written
by the benchmark that measured it, with its command, commit, date and machine)::

    python benchmarks/tables.py           # rewrite README.md and benchmarks/RESULTS.md
    python benchmarks/tables.py --check   # exit 1 if either differs from what the results give

Tables from long training runs whose result files are gone are not generated: the README labels them
"not regenerable" and names the commit that introduced their numbers.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import re
import statistics
import sys
from pathlib import Path

import yaml

from mapf_torchrl.utils import AVERAGED_FROM, EXPORTED_FROM, write_text_atomic

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "benchmarks" / "results"
POGEMA_RESULTS = RESULTS_DIR / "pogema"
VALIDATION_RESULTS = RESULTS_DIR / "validation"  #: benchmark runs on benchmarks/validation (make_validation.py)
VALIDATION_SETS = ("val-small.json.gz", "val-random.json.gz", "val-mazes.json.gz")
CROWD_SCREEN = RESULTS_DIR / "crowd_screen"  #: crowd_screen.py: play-time variants on validation's crowded cells
README = ROOT / "README.md"
MODEL_MD = ROOT / "mapf_torchrl" / "data" / "pretrained" / "MODEL.md"
RESULTS_MD = ROOT / "benchmarks" / "RESULTS.md"
#: Published rows shown in the README's compact table (RESULTS.md shows them all).
README_PUBLISHED = ("LaCAM", "SCRIMP", "DCC", "MAPF-GPT-DDG-2M", "MAPF-GPT-2M", "QPLEX", "IQL")
#: Our policies in the README's headline table, pure and with each execution option (RESULTS.md shows every run):
#: the shipped per-agent model (``policy=pretrained``), the seed's joint dqn, the no-learning rule, our planners.
SHIPPED_RUN = "iql-ft1800-small6ip-w192-mixed-k4"  #: the run ``policy=pretrained`` was exported from (its MODEL.md)
SHIPPED_HELD_OUT = "per_agent_random_10x10_small6_k4.json"  #: its ``per_agent_eval.py`` rows (held-out random 10×10)
#: The models shipped before it: (run, its ``per_agent_eval.py`` rows, when it was shipped).
PREVIOUS_SHIPPED = (("iql-ft-dagger2-mixed", "per_agent_random_10x10_fine_tune.json", "2026-12-20 – 24"),
                    ("iql-ft1800-small5i-w192-mixed", "per_agent_random_10x10_small5.json", "2026-12-24"),
                    ("iql-ft1800-small6ip-w192-mixed", "per_agent_random_10x10_small6.json", "2026-12-24 – 25"))


def standing_rows(*rows: tuple[str, str, str, str]) -> tuple[tuple[str, str, str, str], ...]:
    """:func:`standing_table` rows: the no-learning rule, each model shipped before the current one that ``rows`` do
    not list themselves, then ``rows``."""
    listed = {row[3] for row in rows}
    previous = tuple((f"shipped {when} (`{run}`)", held_out, f"iql {run}", run)
                     for run, held_out, when in PREVIOUS_SHIPPED if run != SHIPPED_RUN and run not in listed)
    rule = ("the no-learning rule (`joint` up to 5 agents)", "per_agent_random_10x10_wider.json", "rule (joint)",
            "rule")
    return (rule, *previous, *rows)


README_POLICIES = (SHIPPED_RUN, "dqn-bc-small", "rule", "lacam", "lacam_star")


#: The results files the renderers have read (tests/test_readme.py checks that each is committed).
READ: set[Path] = set()


def read_result(name: str) -> dict:
    """``benchmarks/results/<name>``, or a one-line error naming the command that makes it."""
    path = RESULTS_DIR / name
    READ.add(path)
    if not path.is_file():
        raise SystemExit(f"error: {path.relative_to(ROOT)} is missing; the table's caption says which benchmark "
                         "writes it")
    return json.loads(path.read_text())


def read_path(path: Path) -> str:
    """A committed file a renderer reads besides the results JSON (recorded like :func:`read_result`'s)."""
    READ.add(path)
    return path.read_text()


def command_line(data: dict) -> str:
    """The results file's command as run from the checkout (``provenance()`` records the script's bare name)."""
    command = data["command"]
    return f"python {command}" if command.startswith("benchmarks/") else f"python benchmarks/{command}"


def measured(data: dict) -> str:
    """``command`` (date, commit, machine): where a results file came from (``mapf_torchrl.utils.provenance``)."""
    commit = f", commit {data['commit']}" if data.get("commit") else ""
    machine = f"; {data['machine']}" if data.get("machine") else ""
    return f"`{command_line(data)}` ({data['date'][:10]}{commit}{machine})"


def rate(value: float | None) -> str:
    return "n/a" if value is None else f"{value:,.0f}"


@functools.lru_cache(maxsize=None)
def _benchmark_json(path: Path, mtime_ns: int) -> dict:
    """One parsed ``benchmark.json`` (keyed by its mtime too, so a rewritten file is read again): the renderers only
    read these, and a full run of this script would otherwise parse the 47 MB of them once per table."""
    result, where = json.loads(path.read_text()), path.parent.resolve()
    result["dir"] = (where.relative_to(ROOT) if where.is_relative_to(ROOT) else where).as_posix()
    return result


def load_runs(root: Path = POGEMA_RESULTS) -> dict[str, list[dict]]:
    """``{suite: [benchmark.json, …]}`` of the benchmark runs under ``root``, in a fixed order (by directory name)."""
    runs: dict[str, list[dict]] = {}
    for path in sorted(root.glob("*/benchmark.json")):
        result = _benchmark_json(path, path.stat().st_mtime_ns)
        runs.setdefault(result["suite"], []).append(result)
    return runs


def command(result: dict) -> str:
    cfg = result["config"]
    args = [f"suite={cfg['suite']}", f"policy={cfg['policy']}"]
    args += ["loop_break=true"] if cfg["loop_break"] else []
    args += [f"shield={cfg['shield']}"] if cfg.get("shield") else []
    args += [f"agents=[{','.join(map(str, cfg['agents']))}]"] if cfg.get("agents") else []
    args += [f"reference={cfg['reference']}"] if cfg.get("reference", "auto") != "auto" else []
    return "python -m mapf_torchrl.benchmark " + " ".join(args)


def cell(entry: dict | None, ratio: bool = True) -> str:
    if entry is None or entry.get("CSR") is None:
        return "–"
    text = f"{entry['CSR']:.3f}"
    r = entry.get("SoC_over_ref")
    if ratio and r is not None and not (isinstance(r, float) and math.isnan(r)):
        text += f" ({r:.2f})"
    return text


#: A run named ``…-n3`` is one member of a family of networks, one per agent count (the joint dqn):
#: the compact tables show the family as one row, each agent count from its own network.
FAMILY = re.compile(r"-n\d+\b")


def families(results: list[dict]) -> dict[str, dict[int, dict]]:
    """``{row label: {agent count: summary}}``, the ``-n<k>`` members of a family merged into one row
    (labelled ``…-n2/3/4``)."""
    rows: dict[str, dict[int, dict]] = {}
    members: dict[str, list[str]] = {}
    for r in results:
        family = FAMILY.sub("-n*", r["label"])
        rows.setdefault(family, {}).update({s["num_agents"]: s for s in r["summary"]})
        members.setdefault(family, []).extend(m.group()[2:] for m in FAMILY.finditer(r["label"]))
    return {family.replace("-n*", "-n" + "/".join(members[family])): by_n for family, by_n in rows.items()}


def published_rows(results: list[dict]) -> dict[str, dict[int, dict]]:
    """``{published algorithm: {agent count: summary}}``. Each result holds the published rows of its own
    agent counts, their SoC over that result's reference plans; each count's come from the result with the
    most reference plans there (the first by directory on a tie), whichever of them a table shows."""
    def references(r: dict, n: int) -> int:
        return sum(row.get("ref_SoC") is not None for row in r["rows"] if row["num_agents"] == n)

    published: dict[str, dict[int, dict]] = {}
    for n in sorted({s["num_agents"] for r in results for s in r["summary"]}):
        source = max((r for r in results if any(s["num_agents"] == n for s in r["summary"])),
                     key=lambda r: references(r, n))  # max keeps the first of equals
        for name, summary in source["published"].items():
            published.setdefault(name, {}).update({s["num_agents"]: s for s in summary if s["num_agents"] == n})
    return published


def compact_table(suite: str, results: list[dict], published_names=README_PUBLISHED,
                  published_from: list[dict] | None = None) -> list[str]:
    """Rows: our runs, then published algorithms (:func:`published_rows` of ``published_from``, default
    ``results``); columns: agent counts; cell: CSR (SoC over the reference)."""
    counts = sorted({s["num_agents"] for r in results for s in r["summary"]})
    lines = [f"| `{suite}` | " + " | ".join(f"{n} agents" for n in counts) + " |",
             "|---|" + "---|" * len(counts)]
    for label, by_n in families(results).items():
        lines.append(f"| **{label}** | " + " | ".join(cell(by_n.get(n)) for n in counts) + " |")
    published = published_rows(published_from or results)
    for name in published_names or sorted(published):
        if name in published:
            lines.append(f"| {name} (published) | " + " | ".join(cell(published[name].get(n)) for n in counts) + " |")
    return lines


def policy_name(result: dict) -> str:
    """The run's policy without its directory and ``-n<k>`` family suffix: ``dqn-bc-small``, ``rule``."""
    return FAMILY.sub("", Path(result["config"]["policy"]).name)


def pogema_readme(runs) -> str:
    lines = []
    for suite in ("puzzles", "random", "mazes"):
        if suite in runs:
            headline = [r for r in runs[suite] if policy_name(r) in README_POLICIES]
            lines += compact_table(suite, headline, published_from=runs[suite]) + [""]
    return "\n".join(lines)


def pogema_results(runs) -> str:
    lines = []
    for suite, results in runs.items():
        lines += [f"### `{suite}`", ""]
        lines += compact_table(suite, results, published_names=None) + [""]
        lines += ["| run | command | instances | wall s | results |", "|---|---|---|---|---|"]
        for r in results:
            lines.append(f"| {r['label']} | `{command(r)}` | {len(r['rows'])} | {r['wall_s']:.0f} | `{r['dir']}` |")
        lines.append("")
    speed = POGEMA_RESULTS / "throughput_collisions.json"
    if speed.is_file():
        data = json.loads(speed.read_text())
        rows = {(r["batch_size"], r["num_agents"], r["collisions"]): r["mapf_torchrl_agent_steps_per_s"]
                for r in data["results"] if r["device"] == "cpu"}
        lines += ["### The collision rules' cost", "",
                  f"`python benchmarks/env_throughput.py --skip-pogema --batch-sizes 1024 8192 --agents 2 4 "
                  f"--repeats 5 --collisions classic pogema` ({data['date'][:10]}, {data['machine']}):", "",
                  "| B | n | classic agent-steps/s | pogema agent-steps/s | pogema / classic |",
                  "|---|---|---|---|---|"]
        for (b, n, rule), rate in rows.items():
            if rule == "classic" and (b, n, "pogema") in rows:
                other = rows[(b, n, "pogema")]
                lines.append(f"| {b} | {n} | {rate:,.0f} | {other:,.0f} | {other / rate:.3f} |")
        lines.append("")
    check = POGEMA_RESULTS / "check.json"
    if check.is_file():
        data = json.loads(check.read_text())
        lines += ["### Are these the benchmark's instances?", "", f"{measured(data)}:", "",
                  "| set | agents | instances | proven optimum (exhaustive / CBS) | = LaCAM | < LaCAM | > LaCAM | "
                  "proven infeasible |", "|---|---|---|---|---|---|---|---|"]
        for e in data["results"]:
            lines.append(f"| {e['set']} | {e['num_agents']} | {e['instances']} | {e['proven_optimal']} "
                         f"({e['by']['exhaustive']} / {e['by']['cbs']}) | {e['equal_to_lacam']} | "
                         f"{e['below_lacam']} | {e['above_lacam']} | {e['proven_infeasible']} |")
        lines.append("")
    return "\n".join(lines)


def pogema_csr_table(rows: tuple[tuple[str, str], ...], sets: tuple[str, ...] = ("puzzles", "random", "mazes"),
                     root: Path = POGEMA_RESULTS, base: str | None = None) -> str:
    """RESULTS: per-agent runs side by side, pure CSR on each of ``sets`` and agent count, and its sum over them.

    ``rows``: (label, run name); each run's benchmark on each set (under ``root``) is the one without
    ``loop_break`` or a shield. ``base``: a last column, each sum's difference from run ``base``'s, instance by
    instance (:func:`paired_sum`).
    """
    runs = load_runs(root)
    suites = [s for s in sets if s in runs]
    counts = {s: sorted({x["num_agents"] for r in runs[s] for x in r["summary"]}) for s in suites}
    head, rule = (f" − `{base}`'s |", "---:|") if base else ("", "")
    lines = ["| run | " + " | ".join(f"`{s}` " + " / ".join(map(str, counts[s])) for s in suites) + " | sum |" + head,
             "|---|" + "---|" * len(suites) + "---:|" + rule]
    for label, name in rows:
        by_suite = pure_csr(runs, name, suites)
        cells = [" / ".join(f"{by_suite[s][n]:.3f}" for n in counts[s]) for s in suites]
        total = sum(by_suite[s][n] for s in suites for n in counts[s])
        run = f"{label} (`{name}`)" if label else f"`{name}`"
        diff = "{:+.3f} ± {:.3f}".format(*paired_sum(paired_cells(runs, base, name, suites))) \
            if base and name != base else ""
        lines.append(f"| {run} | " + " | ".join(cells) + f" | {total:.3f} |" + (f" {diff} |" if base else ""))
    return "\n".join(lines) + "\n"


def validation_csr_tables(*groups: tuple[tuple[str, str], ...]) -> str:
    """RESULTS: :func:`pogema_csr_table` on the validation split for each group of rows, each paired against its
    group's first run."""
    return "\n".join(pogema_csr_table(rows, VALIDATION_SETS, root=VALIDATION_RESULTS, base=rows[0][1])
                     for rows in groups)


def paired_cells(runs: dict[str, list[dict]], base: str, new: str, sets: tuple[str, ...]) -> list[tuple]:
    """``(set, agents, instances, mean CSR difference, its standard error, gained, lost)`` per set and agent count:
    run ``new``'s pure CSR minus run ``base``'s on the same instances (``runs``: :func:`load_runs`)."""
    cells = []
    for s in (s for s in sets if s in runs):
        solved = {name: {(x["map_name"], x["seed"], x["num_agents"]): x["CSR"]
                         for x in pure_benchmark(runs, name, s)["rows"]} for name in (base, new)}
        if solved[base].keys() != solved[new].keys():
            raise SystemExit(f"error: {base} and {new} played different {s} instances")
        for n in sorted({k[2] for k in solved[base]}):
            cells.append((s, n, *paired_cell([solved[new][k] - solved[base][k] for k in solved[base] if k[2] == n])))
    return cells


def paired_cell(diff: list[float]) -> tuple[int, float, float, int, int]:
    """``(instances, mean difference, its standard error, gained, lost)`` of per-instance differences."""
    return (len(diff), statistics.fmean(diff), statistics.stdev(diff) / math.sqrt(len(diff)),
            sum(d > 0 for d in diff), sum(d < 0 for d in diff))


def paired_sum(cells: list[tuple]) -> tuple[float, float]:
    """The difference of two runs' CSR sums and its standard error (the cells are independent draws)."""
    return sum(c[3] for c in cells), math.sqrt(sum(c[4] ** 2 for c in cells))


def play_gain_table(pairs: tuple[tuple[str, str, str], ...], played: str,
                    sets: tuple[str, ...] = ("puzzles", "random", "mazes"), root: Path = POGEMA_RESULTS) -> str:
    """RESULTS: for each ``(label, base run, new run)`` (a run and one way of playing it, ``played``), both pure CSR
    sums over ``sets``, the difference instance by instance (:func:`paired_sum`), and the largest agent count of each
    set but the first; then the mean over the pairs (its standard error from theirs, the pairs being independent)."""
    runs = load_runs(root)
    last = {s: max(pure_csr(runs, pairs[0][1], (s,))[s]) for s in sets[1:]}
    lines = [f"| network | as trained | {played} | difference | " + " | ".join(f"`{s}` {n}" for s, n in last.items())
             + " |", "|---|" + "---:|" * (3 + len(last))]
    totals = []
    for label, base, new in pairs:
        csr = {name: pure_csr(runs, name, sets) for name in (base, new)}
        sums = [csr_sum(runs, name, sets) for name in (base, new)]
        diff, se = paired_sum(paired_cells(runs, base, new, sets))
        totals.append((*sums, diff, se))
        lines.append(f"| {label} | {sums[0]:.3f} | {sums[1]:.3f} | {diff:+.3f} ± {se:.3f} | "
                     + " | ".join(f"{csr[base][s][n]:.3f} → {csr[new][s][n]:.3f}" for s, n in last.items()) + " |")
    k = len(totals)
    mean = [sum(t[i] for t in totals) / k for i in range(3)]
    lines.append(f"| mean of the {k} | {mean[0]:.3f} | {mean[1]:.3f} | {mean[2]:+.3f} ± "
                 f"{math.sqrt(sum(t[3] ** 2 for t in totals)) / k:.3f} |" + " |" * len(last))
    return "\n".join(lines) + "\n"


def pogema_paired_table(base: str, new: str, sets: tuple[str, ...] = ("puzzles", "random", "mazes"),
                        root: Path = POGEMA_RESULTS, total: bool = False) -> str:
    """RESULTS: run ``new``'s pure CSR minus run ``base``'s on the same POGEMA instances, per set and agent count.

    The standard error is of the mean per-instance difference (the two runs play identical instances, so the
    pairing removes the instances' own difficulty); gained / lost count the instances only one of them solved.
    ``total``: a last row, the difference of the CSR sums (:func:`paired_sum`).
    """
    what = "POGEMA" if root == POGEMA_RESULTS else "validation"
    cells = paired_cells(load_runs(root), base, new, sets)
    lines = [f"`{new}` against `{base}`, instance by instance (pure, the same {what} instances):", "",
             "| set | agents | instances | CSR difference ± standard error | solved by the new run only | "
             "by the base only |", "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| `{s}` | {n} | {k} | {mean:+.3f} ± {se:.3f} | {gained} | {lost} |"
              for s, n, k, mean, se, gained, lost in cells]
    if total:
        diff, se = paired_sum(cells)
        lines.append(f"| sum | | | {diff:+.3f} ± {se:.3f} | {sum(c[5] for c in cells)} | {sum(c[6] for c in cells)} |")
    return "\n".join(lines) + "\n"


def validation_table(base: str, rows: tuple[tuple[str, str], ...]) -> str:
    """RESULTS: each run's pure CSR sum on the validation split and on POGEMA, with its rank and its difference
    from run ``base``'s, instance by instance (:func:`paired_sum`); then the ranks' Spearman correlation.

    The validation split is for choosing runs; the ranks say whether it orders them as the benchmark does.
    """
    splits = ((VALIDATION_RESULTS, VALIDATION_SETS), (POGEMA_RESULTS, ("puzzles", "random", "mazes")))
    runs = {root: load_runs(root) for root, _ in splits}
    sums, ranks = {}, {}
    for root, sets in splits:
        sums[root] = {name: csr_sum(runs[root], name, sets) for _, name in rows}
        ranks[root] = {name: k + 1 for k, name in enumerate(sorted(sums[root], key=sums[root].get, reverse=True))}
    lines = [f"| run | validation sum (rank) | − `{base}`'s | POGEMA sum (rank) | − `{base}`'s |",
             "|---|---:|---:|---:|---:|"]
    for label, name in rows:
        cells = []
        for root, sets in splits:
            diff = paired_sum(paired_cells(runs[root], base, name, sets)) if name != base else None
            cells += [f"{sums[root][name]:.3f} ({ranks[root][name]})", "{:+.3f} ± {:.3f}".format(*diff) if diff else ""]
        lines.append(f"| {label} (`{name}`) | " + " | ".join(cells) + " |")
    n, square = len(rows), sum((ranks[VALIDATION_RESULTS][m] - ranks[POGEMA_RESULTS][m]) ** 2 for _, m in rows)
    if n < 3:  # two runs: the ranks agree or they do not
        return "\n".join(lines) + "\n"
    rho = 1 - 6 * square / (n * (n * n - 1))
    return "\n".join(lines) + f"\n\nSpearman's rank correlation of the two sums over these {n} runs: {rho:.2f}.\n"


def crowd_screen_results(root: Path, names: list[str] | None = None) -> tuple[dict[str, dict], list[str]]:
    """``crowd_screen.py``'s variants in ``root`` (``{name: result}``) and ``names`` (default: the base, then the
    rest sorted); an error where one is missing or screens another run or other cells than the base."""
    results = {p.stem: json.loads(read_path(p)) for p in sorted(root.glob("*.json"))}
    names = names or ["base", *sorted(n for n in results if n != "base")]
    if missing := [n for n in dict.fromkeys(["base", *names]) if n not in results]:
        raise SystemExit(f"error: {', '.join(missing)}: no such variant in {root} (crowd_screen.py writes them)")
    base = results["base"]
    for name in names:
        if results[name]["run"] != base["run"] or list(results[name]["cells"]) != list(base["cells"]):
            raise SystemExit(f"error: {root / name}.json screens another run or other cells than the base")
    return results, names


def screen_csr(result: dict) -> list[float]:
    """A screened variant's mean CSR per cell, in its cells' order."""
    return [statistics.fmean(v) for v in result["cells"].values()]


def screen_gain(result: dict, base: dict) -> tuple[list[float], float, float]:
    """A screened variant's CSR per cell, and its sum's difference from the base's ± standard error (paired)."""
    total, se = paired_sum([(c, None, *paired_cell([a - b for a, b in zip(result["cells"][c], base["cells"][c],
                                                                          strict=True)])) for c in base["cells"]])
    return screen_csr(result), total, se


def crowd_screen_table(root: Path = CROWD_SCREEN, names: list[str] | None = None) -> str:
    """RESULTS: each ``crowd_screen.py`` variant's CSR per crowded validation cell, its sum, the sum's difference
    from the base's, instance by instance (:func:`paired_sum`), and its seconds; ``names``: these, in this order."""
    results, names = crowd_screen_results(root, names)
    base = results["base"]
    cells = list(base["cells"])
    captions = list(dict.fromkeys(measured(results[n]) for n in names))
    lines = [";\n".join(captions) + ". Pure CSR, seconds of one thread beside other jobs:", "",
             "| variant | " + " | ".join(cells) + " | sum | − base's | s |", "|---|" + "---:|" * (len(cells) + 3)]
    for name in names:
        r = results[name]
        csr, total, se = screen_gain(r, base)
        label = {"base": "the run as trained", "set": f"`{r['value']}`"}.get(r["kind"]) or \
            "mean Q-values of " + ", ".join(f"`{Path(m).name}`" for m in r["value"].split(","))
        lines.append(f"| {label} | " + " | ".join(f"{v:.3f}" for v in csr) + f" | {sum(csr):.3f} | "
                     + ("" if name == "base" else f"{total:+.3f} ± {se:.3f}") + f" | {r['wall_s']:.0f} |")
    return "\n".join(lines) + "\n"


def crowd_screen_gains(screens: tuple[tuple[str, Path], ...], variants: tuple[str, ...]) -> str:
    """RESULTS: one row per screened network (``(label, crowd_screen.py --out dir)``): its sum as trained and each
    of ``variants``' sum with its paired difference from that, on the same crowded validation cells."""
    lines, captions, cells_of = [], [], None
    for label, root in screens:
        results, _ = crowd_screen_results(root, list(variants))
        base = results["base"]
        if cells_of not in (None, list(base["cells"])):
            raise SystemExit(f"error: {root} screens other cells than {screens[0][1]}")
        cells_of = list(base["cells"])
        captions += [measured(results[n]) for n in ("base", *variants)]
        cells = [f"{sum(screen_csr(base)):.3f}"]
        for name in variants:
            csr, total, se = screen_gain(results[name], base)
            cells.append(f"{sum(csr):.3f} ({total:+.3f} ± {se:.3f})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    head = ["| network | as trained | " + " | ".join(f"`model.{v}`" for v in variants) + " |",
            "|---|" + "---:|" * (len(variants) + 1)]
    return (";\n".join(dict.fromkeys(captions)) + f". The CSR summed over {', '.join(cells_of)}, pure, and in brackets"
            " its difference from the network as trained, instance by instance:\n\n"
            + "\n".join(head + lines) + "\n")


def pure_benchmark(runs: dict[str, list[dict]], name: str, suite: str) -> dict:
    """Run ``name``'s one benchmark on ``suite`` without ``loop_break`` or a shield (an error where not one)."""
    pure = [r for r in runs[suite] if policy_name(r) == name and not r["config"]["loop_break"]
            and not r["config"].get("shield")]
    if len(pure) != 1:
        raise SystemExit(f"error: {len(pure)} pure {suite} benchmarks of {name} in {RESULTS_DIR}")
    return pure[0]


def csr_sum(runs: dict[str, list[dict]], name: str, suites) -> float:
    """Run ``name``'s pure CSR summed over every set and agent count it played (:func:`pure_csr`)."""
    return sum(sum(by_n.values()) for by_n in pure_csr(runs, name, suites).values())


def pure_csr(runs: dict[str, list[dict]], name: str, suites) -> dict[str, dict[int, float]]:
    """``{set: {agent count: CSR}}`` of run ``name``'s pure benchmark per set (:func:`pure_benchmark`)."""
    return {s: {x["num_agents"]: x["CSR"] for x in pure_benchmark(runs, name, s)["summary"]} for s in suites}


def standing_table(rows: tuple[tuple[str, str, str, str | None], ...], agents=(2, 3, 4, 8),
                   sets: tuple[str, ...] = ("puzzles", "random", "mazes"), published_names=README_PUBLISHED) -> str:
    """README: the per-agent rows that matter side by side, pure: success / SOC over the CBS optimum on held-out
    random 10×10 at each of ``agents`` (``per_agent_eval.py``), and the CSR summed over POGEMA's ``sets``.

    ``rows``: (label, per_agent_eval results file, its policy name, the run's POGEMA benchmark name or ``None``);
    then the sums of ``published_names`` that the benchmark publishes on every set and count.
    """
    runs = load_runs()
    counts = {s: sorted({x["num_agents"] for r in runs[s] for x in r["summary"]}) for s in sets}
    captions = []
    lines = ["| policy | " + " | ".join(f"{n} agents" for n in agents) + " | POGEMA CSR sum |",
             "|---|" + "---:|" * (len(agents) + 1)]
    for label, name, policy, pogema in rows:
        data = read_result(name)
        if held_out_caption(data) not in captions:
            captions.append(held_out_caption(data))
        by_n = {r["agents"]: r for r in data["rows"] if r["policy"] == policy and r["shield"] is None}
        if not by_n:
            raise SystemExit(f"error: no pure rows of {policy!r} in benchmarks/results/{name}")
        cells = []
        for n in agents:
            r = by_n.get(n)
            soc = "" if r is None or r["soc_ratio"] is None else f" / {r['soc_ratio']:.3f}"
            cells.append("–" if r is None else f"{r['success_rate']:.3f}{soc}")
        total = "–"
        if pogema is not None:
            csr = pure_csr(runs, pogema, sets)
            total = f"{sum(csr[s][n] for s in sets for n in counts[s]):.3f}"
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {total} |")
    published = {s: published_rows(runs[s]) for s in sets}
    for name in published_names:  # only where the benchmark publishes every agent count of every set
        if all(n in published[s].get(name, {}) for s in sets for n in counts[s]):
            total = sum(published[s][name][n]["CSR"] for s in sets for n in counts[s])
            lines.append(f"| {name} (published) | " + " | ".join("–" for _ in agents) + f" | {total:.3f} |")
    return (";\n".join(captions) + ". Pure greedy policies, success / SOC over the CBS optimum; the POGEMA column "
            f"sums the pure CSR over {sum(len(counts[s]) for s in sets)} agent counts of `"
            + "`, `".join(sets) + "`, the published rows' over the same instances:\n\n" + "\n".join(lines) + "\n")


def read_run(run_dir: Path) -> tuple[dict, dict]:
    """A committed run's composed config and its ``eval.json`` (recorded like :func:`read_result`'s)."""
    return yaml.safe_load(read_path(run_dir / "config.yaml")), json.loads(read_path(run_dir / "eval.json"))


def exported_from(run_dir: Path) -> tuple[str, str] | None:
    """For a model exported with play options (:data:`EXPORTED_FROM`): its source run's name and the options as
    ``"`model.max_neighbours=4`"``; else ``None``."""
    if not (run_dir / EXPORTED_FROM).is_file():
        return None
    exported = json.loads(read_path(run_dir / EXPORTED_FROM))
    return Path(exported["run"]).name, ", ".join(f"`{k}={v}`" for k, v in exported["play"].items())


def lineage_table(run: str | None = None) -> str:
    """MODEL.md: the chain of committed runs behind ``run`` (default the shipped one), each started from the one
    above it (``init=``): its demonstration sets, their transitions, its cloning steps, rate and minutes. A model
    exported with play options (:data:`EXPORTED_FROM`) is its source run's chain, with a line on the options."""
    chain, name, played = [], run or SHIPPED_RUN, ""
    if exported := exported_from(POGEMA_RESULTS / "runs" / name):
        played = (f" `{name}` is the last run's weights exported to play with {exported[1]} "
                  "(`export_model.py --set`), no training.")
        name = exported[0]
    while name is not None:
        run_dir = POGEMA_RESULTS / "runs" / name
        if not run_dir.is_dir():
            raise SystemExit(f"error: {run_dir.relative_to(ROOT)}: no committed run (the init= of the one after it)")
        config, result = read_run(run_dir)
        chain.append((name, config, result))
        init = config.get("init")
        name = None if init in (None, "pretrained") else Path(init).name
    lines = ["| step | run (`benchmarks/results/pogema/runs/…`) | demonstration sets | transitions | BC steps | rate "
             "| cloning |", "|---:|---|---|---:|---:|---|---:|"]
    for k, (name, config, result) in enumerate(reversed(chain), 1):
        sets = config["demos"]["path"]
        sets = ", ".join(f"`{Path(d).name}`" for d in (sets if isinstance(sets, list) else [sets]))
        schedule = config.get("pretrain", {}).get("schedule", "constant")
        lines.append(f"| {k} | `{name}` | {sets} | {result['demo_transitions']:,} | {result['pretrain_steps']:,} | "
                     f"{config['lr']:g}, {schedule} | {result['pretrain_s'] / 60:.0f} min |")
    minutes = sum(result["pretrain_s"] for _, _, result in chain) / 60
    first = chain[-1][1].get("init")
    start = "from random weights" if first is None else f"from `init={first}`"
    return ("\n".join(lines) + f"\n\n{len(chain)} runs, the first {start}; {minutes:.0f} minutes of cloning in all "
            "(each run's `eval.json`). 5 % of each run's transitions are held out, so the counts are 95 % of the "
            f"sets' sizes.{played}\n")


def throughput_table() -> str:
    """README: MAPFEnv against POGEMA, agent-steps/s (``env_throughput.py --json``)."""
    data = read_result("env_throughput.json")
    devices = sorted({r["device"] for r in data["results"]})
    lines = [f"{measured(data)}, best of {data['repeats']} runs of {data['steps']} calls after {data['warmup']} "
             f"warm-up calls, {data['torch_threads']} torch thread(s):", ""]
    dev_head, dev_rule = ("device | ", "---|") if len(devices) > 1 else ("", "")
    lines += [f"| {dev_head}B | n | mapf_torchrl agent-steps/s | with TorchRL's reset merge | speed-up "
              "| POGEMA agent-steps/s | ratio |",
              f"|{dev_rule}---:|---:|---:|---:|---:|---:|---:|"]
    for r in data["results"]:
        ratio = "n/a" if r["ratio"] is None else f"{r['ratio']:.1f}×"
        dev = f"{r['device']} | " if dev_head else ""
        ours, merged = r["mapf_torchrl_agent_steps_per_s"], r["torchrl_merge_agent_steps_per_s"]
        lines.append(f"| {dev}{r['batch_size']} | {r['num_agents']} | {rate(ours)} | {rate(merged)} "
                     f"| {ours / merged:.2f}× | {rate(r['pogema_agent_steps_per_s'])} | {ratio} |")
    return "\n".join(lines) + "\n"


#: The shortest-path table's columns: (heading, the ``policy`` labels of shortest_path_baseline.py joined by "; ").
SHORTEST_PATH_COLUMNS = (("`independent`", ("independent",)),
                         ("`independent`, `loop_break` (value; handover)",
                          ("independent, loop_break", "independent, loop_break, escape handover")),
                         ("`joint`", ("joint",)), ("`joint`, `loop_break`", ("joint, loop_break",)))
SHORTEST_PATH_ENVS = (("random_10x10", "random 10×10"), ("movingai", "MovingAI empty-8-8"))


def shortest_path_table() -> str:
    """README: the shortest-path policies' success / SOC over the optimum (``shortest_path_baseline.py``)."""
    results = [(label, read_result(f"shortest_path_baseline_{env}.json")) for env, label in SHORTEST_PATH_ENVS]
    lines = [", ".join(measured(data) for _, data in results) + ", success / SOC / optimal:", "",
             "| env | agents | " + " | ".join(h for h, _ in SHORTEST_PATH_COLUMNS) + " |",
             "|---|---|" + "---|" * len(SHORTEST_PATH_COLUMNS)]

    def pair(row: dict | None) -> str:
        if row is None:
            return "–"
        soc = "–" if row["soc_ratio"] is None else f"{row['soc_ratio']:.3f}"
        return f"{row['success_rate']:.3f} / {soc}"

    for label, data in results:
        rows = {(r["agents"], r["policy"]): r for r in data["rows"]}
        for n in sorted({r["agents"] for r in data["rows"]}):
            cells = ["; ".join(pair(rows.get((n, p))) for p in policies) for _, policies in SHORTEST_PATH_COLUMNS]
            lines.append(f"| {label} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def held_out_caption(data: dict) -> str:
    """How a ``per_agent_eval.py`` results file was measured, and on how many held-out instances."""
    return (f"{measured(data)}: {data['args']['episodes']} held-out instances per agent count (seed "
            f"{data['args']['seed']})")


def per_agent_table(*names: str, only: dict[str, tuple[str, ...]] | None = None) -> str:
    """Per-agent runs on held-out random 10×10 at several agent counts, pure and shielded (``per_agent_eval.py``).

    Several results files (each measured on the same held-out set) make one table, their columns side by side;
    ``only`` keeps, for a file, just the named policies.
    """
    names = names or ("per_agent_random_10x10.json",)
    rows, trained, captions, policies = {}, {}, [], []
    for name in names:
        data = read_result(name)
        keep = (only or {}).get(name)
        mine = [r for r in data["rows"] if keep is None or r["policy"] in keep]
        policies += [p for p in dict.fromkeys(r["policy"] for r in mine) if p not in policies]
        rows.update({(r["agents"], r["policy"], r["shield"]): r for r in mine})
        trained.update({r["policy"]: (r, data) for r in mine if r.get("run")})
        captions.append(held_out_caption(data))
    lines = [";\n".join(captions) + ". Success / SOC over the CBS optimum, pure greedy policy; in brackets through "
             "`shield=pibt`, a hybrid reported apart:", "",
             "| agents | " + " | ".join(policies) + " |", "|---|" + "---|" * len(policies)]

    def pair(row: dict | None) -> str:
        if row is None:
            return "–"
        soc = "–" if row["soc_ratio"] is None else f"{row['soc_ratio']:.3f}"
        return f"{row['success_rate']:.3f} / {soc}"

    for n in sorted({n for n, _, _ in rows}):
        cells = [f"{pair(rows.get((n, p, None)))} ({pair(rows.get((n, p, 'pibt')))})" for p in policies]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")

    def how(policy: str, r: dict, data: dict) -> str:
        run_dir = ROOT / next(d for d in data["args"]["runs"] if Path(d).name == r["run"])
        if (run_dir / AVERAGED_FROM).is_file():
            averaged = json.loads(read_path(run_dir / AVERAGED_FROM))
            of = "Q-values" if averaged.get("of") == "q_values" else "weights"
            return (f"{policy}: the mean of the {of} of {', '.join(f'`{Path(d).name}`' for d in averaged['runs'])}, "
                    f"{r['train_seconds'] / 60:.0f} min of training in all")
        if exported := exported_from(run_dir):
            return f"{policy}: the weights of `{exported[0]}`, played with {exported[1]}"
        config, run = read_run(run_dir)
        schedule = config.get("pretrain", {}).get("schedule", "constant")
        start = f"from init={config['init']}, " if config.get("init") else ""
        bc = (f"{start}BC {run['pretrain_steps']:,} steps{'' if schedule == 'constant' else f' ({schedule} rate)'} on "
              f"{run['demo_transitions']:,} demonstrations, then " if run.get("pretrain_steps") else "")
        rounds = f", {r['comm_rounds']} rounds" if r["comm_rounds"] is not None else ""
        return f"{policy}: {r['model']}{rounds}, {bc}{r['train_frames']:,} frames, {r['train_seconds'] / 60:.0f} min"

    if trained:
        lines += ["", "Trained: " + "; ".join(how(p, *rd) for p, rd in trained.items()) + "."]
    return "\n".join(lines) + "\n"


def failure_anatomy_table(name: str = "failure_anatomy.json") -> str:
    """RESULTS.md: how the failed episodes end and what their unfinished agents run into (``failure_anatomy.py``)."""
    data = read_result(name)
    kinds = list(data["rows"][0]["last_moves"])
    lines = [(f"{measured(data)}: {data['args']['episodes']} held-out instances per row (seed {data['args']['seed']}), "
              "pure greedy policy. Failed episodes by how they end (a deadlock or a livelock the deterministic "
              "policy repeats forever, or still moving); then the last move of each agent not on its goal, as a "
              "share of those agents:"), "",
             "| agents | collisions | run | failed | deadlock / livelock / moving | unfinished agents | "
             + " | ".join(kinds) + " |", "|---:|---|---|---:|---|---:|" + "---:|" * len(kinds)]
    for r in data["rows"]:
        left = max(r["unfinished_agents"], 1)
        lines.append(f"| {r['agents']} | {r['collisions']} | `{r['run']}` | {r['failed']} | "
                     f"{r['end_deadlock']} / {r['end_livelock']} / {r['end_moving']} | {r['unfinished_agents']} | "
                     + " | ".join(f"{r['last_moves'][k] / left:.0%}" for k in kinds) + " |")
    return "\n".join(lines) + "\n"


def demo_conventions_table(name: str = "demo_conventions.json") -> str:
    """RESULTS.md: who waits beside whom in the planners' demonstrations (``demo_conventions.py``)."""
    data = read_result(name)
    lines = [(f"{measured(data)}: every demonstration step where an agent not on its goal waits within "
              f"{data['args']['radius']} cells (Manhattan) of another agent, against that nearest agent:"), "",
             "| demonstrations | planner | transitions | waits | the neighbour's index lower / higher | "
             "the waiter has further / less far / as far to go |", "|---|---|---:|---:|---|---|"]
    for r in data["rows"]:
        waits = max(r["waits"], 1)
        lines.append(f"| `{r['dir']}`{' (a DAgger round)' if r['dagger'] else ''} | {r['planner']} | "
                     f"{r['transitions']:,} | {r['waits']:,} | {r['neighbour_lower_index'] / waits:.0%} / "
                     f"{r['neighbour_higher_index'] / waits:.0%} | {r['waiter_further'] / waits:.0%} / "
                     f"{r['waiter_nearer'] / waits:.0%} / {r['equal_distance'] / waits:.0%} |")
    return "\n".join(lines) + "\n"


def lacam_restarts_table(name: str = "lacam_restarts.json") -> str:
    """RESULTS.md: the cheapest of k seeded LaCAM plans against the first, in random mazes (``lacam_restarts.py``)."""
    data = read_result(name)
    a = data["args"]
    lines = [(f"{measured(data)}: {a['instances']} training mazes per agent count (`env=maze`, seed {a['seed']}), each "
              f"LaCAM search within {a['time_limit']:g} s; means over the instances the first search solved:"), "",
             f"| agents | plans kept from | SOC / the first plan's | makespan / the first's | within {a['max_steps']} "
             "steps | planner s per instance |", "|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {r['agents']} | {r['restarts']} | {r['soc_vs_first']:.3f} | {r['makespan_vs_first']:.3f} | "
              f"{r['within_max_steps']:.0%} | {r['seconds']:.2f} |" for r in data["rows"]]
    return "\n".join(lines) + "\n"


def planner_table(ours: str = "lacam_star", base: str = "lacam") -> str:
    """RESULTS.md: two planners' CSR on the POGEMA sets beside the published LaCAM's, and ``ours``'s SoC over the
    published LaCAM's (mean of per-instance ratios on the instances both solve)."""
    from mapf_torchrl.envs.pogema import published_results

    runs = load_runs()
    lines = [f"| set | agents | `{base}` CSR | `{ours}` CSR | LaCAM (published) CSR | `{ours}` SoC / published "
             "LaCAM's | instances both solve |", "|---|---:|---:|---:|---:|---:|---:|"]
    for suite in ("puzzles", "random", "mazes"):
        mine, theirs = pure_benchmark(runs, ours, suite), pure_benchmark(runs, base, suite)
        published = {(r["map_name"], r["seed"], r["num_agents"]): r for r in published_results(suite)["LaCAM"]}
        csr = {name: {x["num_agents"]: x["CSR"] for x in r["summary"]} for name, r in ((ours, mine), (base, theirs))}
        pub_csr = {x["num_agents"]: x["CSR"] for x in mine["published"]["LaCAM"]}
        for n in sorted(csr[ours]):
            both = [(r["SoC"], published[k]["SoC"]) for r in mine["rows"] if r["num_agents"] == n
                    and r["CSR"] == 1 and published[k := (r["map_name"], r["seed"], n)]["CSR"] == 1]
            ratio = statistics.fmean(a / b for a, b in both)
            lines.append(f"| `{suite}` | {n} | {csr[base][n]:.3f} | {csr[ours][n]:.3f} | {pub_csr[n]:.3f} | "
                         f"{ratio:.3f} | {len(both)} |")
    return "\n".join(lines) + "\n"


def teacher_agreement_table(name: str = "teacher_agreement.json") -> str:
    """RESULTS.md: a round's expert actions against runs' greedy actions (``teacher_agreement.py``)."""
    data = read_result(name)
    lines = [(f"{measured(data)}: the {data['planner']} round `{Path(data['args']['demos']).name}`'s own "
              "transitions, the agent-steps whose demonstrated action is not the run's greedy action:"), "",
             "| run | agent-steps | differing | transitions with one |", "|---|---:|---:|---:|"]
    for r in data["rows"]:
        share = r["differ"] / r["agent_steps"]
        lines.append(f"| `{r['run']}` | {r['agent_steps']:,} | {r['differ']:,} ({share:.2%}) | "
                     f"{r['transitions_differ']:,} of {r['transitions']:,} |")
    return "\n".join(lines) + "\n"


def teacher_agreement_rounds_table(*names: str) -> str:
    """RESULTS.md: several rounds' expert actions against the same runs' greedy actions (``teacher_agreement.py``)."""
    runs = [read_result(name) for name in names]
    lines = [f"{'; '.join(measured(data) for data in runs)}: each round's own transitions, the agent-steps whose "
             "demonstrated action is not the run's greedy action:", "",
             "| round | teacher | run | agent-steps | differing | transitions with one |",
             "|---|---|---|---:|---:|---:|"]
    for data in runs:
        for r in data["rows"]:
            lines.append(f"| `{Path(data['args']['demos']).name}` | `{data['planner']}` | `{r['run']}` "
                         f"| {r['agent_steps']:,} | {r['differ'] / r['agent_steps']:.2%} "
                         f"| {r['transitions_differ'] / r['transitions']:.0%} of {r['transitions']:,} |")
    return "\n".join(lines) + "\n"


def demo_storage_table() -> str:
    """RESULTS.md: demonstrations copied into memory against read in place (``demo_storage.py``)."""
    data = read_result("demo_storage.json")
    first = data["rows"][0]
    lines = [f"{measured(data)}: {first['transitions']:,} transitions from {len(data['dirs'])} dirs, batches of "
             f"{first['batch_size']}. Anonymous memory is what the process holds itself; file pages are the shards' "
             "pages it has read, the page cache's, which the kernel takes back under memory pressure:", "",
             "| `demos.storage` | load s | anonymous GiB | file pages GiB | peak RSS GiB | ms / sample |",
             "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| `{r['storage']}` | {r['load_s']:.1f} | {r['anon_gib']:.1f} | {r['file_gib']:.1f} "
              f"| {r['peak_rss_gib']:.1f} | {r['ms_per_sample']:.0f} |" for r in data["rows"]]
    return "\n".join(lines) + "\n"


def paired_table(*names: str) -> str:
    """RESULTS.md: each row's SOC beside the joint rule's on the instances both solved (``per_agent_eval.py``).

    Pure greedy rows only (the shielded ones are in :func:`per_agent_table`). Several results files (each
    measured on the same held-out set) make one table, by agent count; the rule's row, the same in each, once.
    """
    results = [read_result(name) for name in names]
    captions = [held_out_caption(data) for data in results]
    lines = [";\n".join(captions) + ". Pure greedy policies: SOC / optimal over each row's own solved instances, "
             "then over the ones that row and the no-learning `joint` rule both solved, beside the rule's on those:",
             "",
             "| agents | policy | success | SOC / optimal | both solved | SOC / optimal there | rule's there "
             "| difference ± standard error |",
             "|---:|---|---:|---:|---:|---:|---:|---:|"]
    rows = {}
    for data in results:
        for r in data["rows"]:
            if "vs_rule" in r and r["shield"] is None and r["policy"] != "rule (independent)":
                rows.setdefault((r["agents"], r["policy"]), r)
    for r in sorted(rows.values(), key=lambda r: r["agents"]):  # stable: each agent count in file order
        p = r["vs_rule"]
        lines.append(f"| {r['agents']} | {r['policy']} | {r['success_rate']:.3f} | {r['soc_ratio']:.3f} | "
                     f"{p['episodes']} | {p['soc_ratio']:.3f} | {p['other_soc_ratio']:.3f} | "
                     f"{p['soc_ratio'] - p['other_soc_ratio']:+.3f} ± {p['difference_se']:.3f} |")
    return "\n".join(lines) + "\n"


def load_note(data: dict) -> str:
    """"load average a, b, c at the start", saying so where other jobs shared the 2 cores (a timing JSON's field)."""
    load = data["load_average_at_start"]
    busy = load[0] > 1.5  # more than the benchmark's own job on the 2 cores
    return (f"load average {', '.join(f'{x:.2f}' for x in load)} at the start"
            + (" (other jobs shared the 2 cores, so the times are pessimistic)" if busy else ""))


def comm_cost_table(name: str = "comm_cost.json") -> str:
    """RESULTS.md: CPU ms per env step of the fov views, CommQNet and the PIBT shield against n (``comm_cost.py``)."""
    data = read_result(name)
    nets, classes = list(data["parameters"]), data.get("classes", {})  # files before ensembles: all CommQNet
    load = f"; {load_note(data)}" if "load_average_at_start" in data else ""  # the first files did not record it
    lines = [f"{measured(data)}: CPU milliseconds per call (one thread, batch 1, mean of {data['reps']}), "
             f"radius {data['radius']}{load}:", "",
             "| agents | map | fov views | " + " | ".join(
                 f"`{classes.get(k, 'CommQNet')}` {k} ({data['parameters'][k]:,} parameters)" for k in nets)
             + " | PIBT shield |",
             "|---:|---|---:|" + "---:|" * len(nets) + "---:|"]
    lines += [f"| {r['agents']} | {r['map']} | {r['views_ms']:.2f} | " + " | ".join(
        f"{r['nets_ms'][k]:.2f}" for k in nets) + f" | {r['pibt_ms']:.2f} |" for r in data["rows"]]
    return "\n".join(lines) + "\n"


def update_cost_table() -> str:
    """README: parameters and ms per update of the joint ``dqn`` against the per-agent ``vdn`` (``update_cost.py``)."""
    data = read_result("update_cost.json")
    rows = {(r["algo"], r["agents"]): r for r in data["rows"]}
    batch = data["rows"][0]["batch_size"]
    lines = [f"{measured(data)}: batch {batch}, {data['threads']} thread(s), mean of {data['updates']} updates; "
             f"{load_note(data)}:", "",
             "| agents | `dqn` parameters | `dqn` Q-values / transition | `dqn` ms / update | `dqn` peak RSS MiB "
             "| `vdn` parameters | `vdn` ms / update | `vdn` peak RSS MiB |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for n in sorted({n for _, n in rows}):
        dqn, vdn = rows.get(("dqn", n)), rows.get(("vdn", n))
        left = (f"{dqn['parameters']:,} | {dqn['q_values_per_transition']:,} | {dqn['ms_per_update']:.1f} "
                f"| {dqn['peak_rss_mib']:.0f}" if dqn else f"— ({5 ** n:,} joint actions) | | |")
        right = f"{vdn['parameters']:,} | {vdn['ms_per_update']:.1f} | {vdn['peak_rss_mib']:.0f}" if vdn else "— | |"
        lines.append(f"| {n} | {left} | {right} |")
    return "\n".join(lines) + "\n"


def update_cost_comm_table() -> str:
    """RESULTS.md: ms per update of the per-agent algos with ``observation=fov model=comm`` against n."""
    data = read_result("update_cost_comm.json")
    algos = list(dict.fromkeys(r["algo"] for r in data["rows"]))
    rows = {(r["algo"], r["agents"]): r for r in data["rows"]}
    lines = [f"{measured(data)}: random 10×10, batch {data['rows'][0]['batch_size']}, {data['threads']} thread(s), "
             f"mean of {data['updates']} updates; {load_note(data)}:",
             "", "| agents | " + " | ".join(f"`{a}` ms / update | `{a}` peak RSS MiB" for a in algos) + " |",
             "|---:|" + "---:|---:|" * len(algos)]
    for n in sorted({n for _, n in rows}):
        cells = [f"{rows[(a, n)]['ms_per_update']:.1f} | {rows[(a, n)]['peak_rss_mib']:.0f}" if (a, n) in rows
                 else "– | –" for a in algos]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def projected_attention_table() -> str:
    """RESULTS.md: ``CommRound`` before and after projecting before the gather (``update_cost.py``,
    ``comm_cost.py``)."""
    before, after = read_result("update_cost_comm_mha.json"), read_result("update_cost_comm_projected.json")
    bc = [read_result(name) for name in ("bc_step_cost.json", "bc_step_cost_2t.json")]
    rows = {(when, r["algo"], r["agents"]): r["ms_per_update"]
            for when, data in (("before", before), ("after", after)) for r in data["rows"]}
    algos = list(dict.fromkeys(r["algo"] for r in after["rows"]))
    lines = [f"{measured(before)}, then {measured(after)}; {after['threads']} thread(s), mean of {after['updates']} "
             f"updates of batch {after['rows'][0]['batch_size']}; load average "
             f"{before['load_average_at_start'][0]:.2f} and {after['load_average_at_start'][0]:.2f} at the starts:", "",
             "| agents | " + " | ".join(f"`{a}` ms / update, before | after | speed-up" for a in algos) + " |",
             "|---:|" + "---:|---:|---:|" * len(algos)]

    def cell(algo: str, n: int) -> str:
        old, new = rows.get(("before", algo, n)), rows.get(("after", algo, n))
        return "– | – | –" if old is None or new is None else f"{old:.1f} | {new:.1f} | {old / new:.2f}×"

    for n in sorted({n for _, _, n in rows}):
        lines.append(f"| {n} | " + " | ".join(cell(a, n) for a in algos) + " |")
    for data in bc:
        lines += ["", f"{measured(data)}: " + "; ".join(
            f"`{r['algo']}` with {r['agents']} agents, {data['threads']} thread(s), {r['ms_per_update']:.1f} ms per "
            f"behaviour-cloning step of batch {r['batch_size']} ({60e3 / r['ms_per_update']:,.0f} steps a minute)"
            for r in data["rows"]) + "."]
    return "\n".join(lines) + "\n"


#: ``update_cost.py --step bc`` at the shipped model's width: (threads, fp32 file, bf16 file).
BF16_STEP_FILES = ((1, "bc_step_cost_w192_1t.json", "bc_step_cost_w192_1t_bf16.json"),
                   (2, "bc_step_cost_w192_2t.json", "bc_step_cost_w192_2t_bf16.json"))


def bf16_step_table() -> str:
    """RESULTS.md: one behaviour-cloning step at ``pretrain.precision`` fp32 and bf16 (``update_cost.py``)."""
    runs = [(threads, read_result(fp32), read_result(bf16)) for threads, fp32, bf16 in BF16_STEP_FILES]
    files = [data for _, *pair in runs for data in pair]  # in the order they were measured
    first, row = files[0], files[0]["rows"][0]
    lines = ["; ".join(measured(data) for data in files)
             + f": `{row['algo']}` with {row['agents']} agents, {' '.join(first['overrides'])}, mean of "
             f"{first['updates']} steps of batch {row['batch_size']}; load average at the starts "
             + ", ".join(f"{data['load_average_at_start'][0]:.2f}" for data in files) + ":", "",
             "| threads | fp32 ms / step | bf16 ms / step | speed-up | bf16 steps a minute |",
             "|---:|---:|---:|---:|---:|"]
    for threads, fp32, bf16 in runs:
        old, new = fp32["rows"][0]["ms_per_update"], bf16["rows"][0]["ms_per_update"]
        lines.append(f"| {threads} | {old:.1f} | {new:.1f} | {old / new:.2f}× | {60e3 / new:,.0f} |")
    return "\n".join(lines) + "\n"


def replay_memory_table() -> str:
    """RESULTS.md: replay bytes per transition, float32 against the uint8 codec (``replay_memory.py``)."""
    data = read_result("replay_memory.json")
    lines = [f"{measured(data)}:", "",
             "| algo | agents | map | bytes / transition, float32 | uint8 planes | ratio | GiB at 100k, float32 "
             "| uint8 |",
             "|---|---:|---|---:|---:|---:|---:|---:|"]
    lines += [f"| `{r['algo']}` | {r['agents']} | {r['map']} | {r['float32_bytes']:,} | {r['compact_bytes']:,} | "
              f"{r['ratio']:.2f} | {r['gib_at_default_capacity_float32']:.2f} | "
              f"{r['gib_at_default_capacity_compact']:.2f} |" for r in data["rows"]]
    return "\n".join(lines) + "\n"


def compile_cost_table() -> str:
    """README: the training loop with ``compile=false`` against ``compile=true`` (``compile_cost.py``)."""
    data = read_result("compile_cost.json")
    load = ", ".join(f"{x:.2f}" for x in data["load_average_at_start"])
    lines = [f"{measured(data)}: {data['threads']} torch threads, {data['batches']} batches of the training loop, "
             f"steady = median of the batches after the first {data['skip']}; load average {load} at the start:", "",
             "| run | `compile` | first batch s (compiling) | ms / update | update speed-up | ms / collected batch "
             "| steady frames/s | steady speed-up | frames/s over the batches |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    off = {r["run"]: r for r in data["rows"] if not r["compile"]}
    for r in data["rows"]:
        base = off[r["run"]]
        up, fps = base["ms_per_update"] / r["ms_per_update"], r["steady_frames_per_s"] / base["steady_frames_per_s"]
        lines.append(f"| `{' '.join(r['overrides']) or 'defaults (seed_2)'}` | {r['mode'] or 'off'} "
                     f"| {r['first_batch_s']:.1f} | {r['ms_per_update']:.1f} | {up:.2f}× "
                     f"| {r['ms_per_collected_batch']:.0f} "
                     f"| {r['steady_frames_per_s']:,.0f} | {fps:.2f}× | {r['frames_per_s_all_batches']:,.0f} |")
    return "\n".join(lines) + "\n"


def round_tables(name: str, files: tuple[str, str], base: tuple[str, str], new: tuple[str, str],
                 *more: tuple[str, str]) -> dict:
    """RESULTS: the four tables of a round's section, ``new`` run against ``base`` ((label, run) each).

    ``files``: the base's and the new runs' ``per_agent_eval.py`` results (the base's rule and policy rows only);
    ``per-agent-<name>`` side by side, ``per-agent-<name>-paired`` against the rule, ``pogema-<name>`` the CSR
    (``more`` runs of the round below ``new``), ``pogema-<name>-paired`` ``new`` instance by instance.
    """
    keep = {files[0]: ("rule (joint)", "rule (independent)", f"iql {base[1]}")}
    return {f"per-agent-{name}:table": (RESULTS_MD, lambda: per_agent_table(*files, only=keep)),
            f"per-agent-{name}-paired:table": (RESULTS_MD, lambda: paired_table(files[1])),
            f"pogema-{name}:table": (RESULTS_MD, lambda: pogema_csr_table((base, new, *more))),
            f"pogema-{name}-paired:table": (RESULTS_MD, lambda: pogema_paired_table(base[1], new[1]))}


#: The runs of RESULTS' "A validation split for choosing runs", (label, run name).
VALIDATION_ROWS = (("step 8", "iql-ft1800-small5i-w192-mixed"),
                   ("step 8, `seed=1`", "iql-ft1800-small5i-w192-mixed-s1"),
                   ("step 9 without the small-map sets", "iql-ft1800-small6i-w192-mixed"),
                   ("step 9, shipped", "iql-ft1800-small6ip-w192-mixed"),
                   ("step 9, `seed=1`", "iql-ft1800-small6ip-w192-mixed-s1"),
                   ("step 10", "iql-ft1800-small7-w192-mixed"),
                   ("the mean of step 9's two seeds' weights", "iql-ft1800-small6ip-w192-mixed-avg2"),
                   ("that and step 10's", "iql-ft1800-small7-w192-mixed-avg3"),
                   ("step 9's sets from random weights", "iql-bc6600cos-agg-w192-mixed"))

#: Step 9's three seeds and the means of their weights (RESULTS, "A third seed of step 9").
#: Step 9's three seeds (its cloning with seed=0, the shipped weights, 1 and 2).
STEP9_SEEDS = ("iql-ft1800-small6ip-w192-mixed", "iql-ft1800-small6ip-w192-mixed-s1",
               "iql-ft1800-small6ip-w192-mixed-s2")
SEEDS3_ROWS = (("`seed=0`, shipped", "iql-ft1800-small6ip-w192-mixed"),
               ("`seed=1`", "iql-ft1800-small6ip-w192-mixed-s1"),
               ("`seed=2`", "iql-ft1800-small6ip-w192-mixed-s2"),
               ("the mean of the first two's weights", "iql-ft1800-small6ip-w192-mixed-avg2"),
               ("the mean of all three's", "iql-ft1800-small6ip-w192-mixed-avg3"))

#: How many neighbours to hear (RESULTS): step 9 as trained, and its weights played hearing the 4 nearest.
NEIGHBOURS_ROWS = (("step 9 as trained, 8 neighbours", "iql-ft1800-small6ip-w192-mixed"),
                   ("its weights hearing 4 (`export_model.py --set model.max_neighbours=4`), shipped",
                    "iql-ft1800-small6ip-w192-mixed-k4"))
#: small7's step trained hearing 8 (the default), 4 and 16 neighbours.
TRAINED_NEIGHBOURS_ROWS = (("8 neighbours", "iql-ft1800-small7-w192-mixed"),
                           ("4", "iql-ft1800-small7-k4-w192-mixed"), ("16", "iql-ft1800-small7-k16-w192-mixed"))
#: step 9's recipe with its six crowd sets listed four times, beside step 9; each as trained, then hearing 4.
CROWD_WEIGHT_ROWS = ((("step 9 (`demos.path` lists each set once)", "iql-ft1800-small6ip-w192-mixed"),
                      ("the crowd sets listed 4 times", "iql-ft1800-small6ipx4-w192-mixed")),
                     (("step 9 hearing 4, shipped", "iql-ft1800-small6ip-w192-mixed-k4"),
                      ("the crowd sets listed 4 times, hearing 4", "iql-ft1800-small6ipx4-w192-mixed-k4")))
#: Step 9 against its recipe with three more crowd sets, hearing 4 and as trained.
CROWD_DATA_ROWS = ((("step 9 hearing 4, shipped", "iql-ft1800-small6ip-w192-mixed-k4"),
                    ("with the three new crowd sets, hearing 4", "iql-ft1800-small6ipc5-w192-mixed-k4")),
                   (("step 9, as trained", "iql-ft1800-small6ip-w192-mixed"),
                    ("with the three new crowd sets, as trained", "iql-ft1800-small6ipc5-w192-mixed")))
#: Step 9's seeds' weights played hearing 4 neighbours (the ``-k4`` exports).
STEP9_SEEDS_K4 = tuple((f"step 9, seed {k}, hearing 4", f"{run}-k4") for k, run in enumerate(STEP9_SEEDS))
#: Those, then the mean of their Q-values (``average_model.py --ensemble``).
ENSEMBLE_ROWS = ((STEP9_SEEDS_K4[0][0] + ", shipped", STEP9_SEEDS_K4[0][1]), *STEP9_SEEDS_K4[1:],
                 ("the mean of their Q-values", "iql-ft1800-small6ip-w192-mixed-ens3-k4"))
#: One 57-minute run from random weights on step 9's sets and the three new crowd sets (bf16), beside the chain.
ONE_RUN, ONE_RUN_ON = "iql-bc55min-bf16-agg23-w192-mixed", "iql-ft23min-bf16-agg23-w192-mixed"  #: and 23 min more
ONE_RUN_ROWS = ((("step 9 hearing 4, shipped", "iql-ft1800-small6ip-w192-mixed-k4"),
                 ("one run from random weights, hearing 4", f"{ONE_RUN}-k4"),
                 ("the same, 23 minutes more, hearing 4", f"{ONE_RUN_ON}-k4")),
                (("step 9, as trained", "iql-ft1800-small6ip-w192-mixed"),
                 ("step 9's sets from random weights (6,600 fp32 steps, 51 minutes)", "iql-bc6600cos-agg-w192-mixed"),
                 ("one run from random weights, as trained", ONE_RUN),
                 ("the same, 23 minutes more, as trained", ONE_RUN_ON)))
#: crowd_screen.py's variants in the order RESULTS shows them.
CROWD_SCREEN_ROWS = ["base", "max_neighbours=2", "max_neighbours=3", "max_neighbours=4", "max_neighbours=5",
                     "max_neighbours=6", "max_neighbours=16", "comm_radius=3", "comm_radius=7", "ensemble3"]

#: Marker name: (the file it is in, its renderer).
TABLES = {
    "lineage:table": (MODEL_MD, lineage_table),
    "model-standing:table": (MODEL_MD, lambda: standing_table(standing_rows(
        (f"this model (`{SHIPPED_RUN}`)", SHIPPED_HELD_OUT, f"iql {SHIPPED_RUN}", SHIPPED_RUN)))),
    "model-cost:table": (MODEL_MD, lambda: comm_cost_table("comm_cost_pretrained.json")),
    "pogema:table": (README, lambda: pogema_readme(load_runs())),
    "pogema:results": (RESULTS_MD, lambda: pogema_results(load_runs())),
    "throughput:table": (README, throughput_table),
    "shortest-path:table": (README, shortest_path_table),
    "update-cost:table": (RESULTS_MD, update_cost_table),
    "compile-cost:table": (README, compile_cost_table),
    "per-agent:table": (README, lambda: per_agent_table(
        "per_agent_random_10x10.json", SHIPPED_HELD_OUT, only={SHIPPED_HELD_OUT: (f"iql {SHIPPED_RUN}",)})),
    "per-agent-headline:table": (README, lambda: standing_table((
        ("the no-learning rule (`joint` up to 5 agents)", "per_agent_random_10x10_wider.json", "rule (joint)", "rule"),
        ("shipped 2026-12-20 – 24, a two-command recipe (`iql-ft-dagger2-mixed`)",
         "per_agent_random_10x10_fine_tune.json", "iql iql-ft-dagger2-mixed", "iql-ft-dagger2-mixed"),
        ("nine cloning runs later, as trained (`iql-ft1800-small6ip-w192-mixed`)", "per_agent_random_10x10_small6.json",
         "iql iql-ft1800-small6ip-w192-mixed", "iql-ft1800-small6ip-w192-mixed"),
        (f"**shipped**: those weights hearing 4 neighbours instead of 8 (`{SHIPPED_RUN}`)", SHIPPED_HELD_OUT,
         f"iql {SHIPPED_RUN}", SHIPPED_RUN)))),
    "per-agent-standing:table": (RESULTS_MD, lambda: standing_table(standing_rows(
        ("192 wide, furthest-first then shielded teachers (`iql-ft1800-sh7-w192-mixed`)",
         "per_agent_random_10x10_wider.json", "iql iql-ft1800-sh7-w192-mixed", "iql-ft1800-sh7-w192-mixed"),
        ("the same + an eighth round, three in crowds and four in mazes (`iql-ft1800-maze3-w192-mixed`)",
         "per_agent_random_10x10_maze.json", "iql iql-ft1800-maze3-w192-mixed", "iql-ft1800-maze3-w192-mixed"),
        ("+ two LaCAM-restarts rounds in mazes, from its states (`iql-ft1800-maze4-w192-mixed`)",
         "per_agent_random_10x10_mazer.json", "iql iql-ft1800-maze4-w192-mixed", "iql-ft1800-maze4-w192-mixed"),
        ("+ two more from its own states, past the episode's end (`iql-ft1800-maze5-w192-mixed`)",
         "per_agent_random_10x10_mazero.json", "iql iql-ft1800-maze5-w192-mixed", "iql-ft1800-maze5-w192-mixed"),
        ("+ four `lacam_star` rounds from its states (`iql-ft1800-maze6-w192-mixed`)",
         "per_agent_random_10x10_mazel.json", "iql iql-ft1800-maze6-w192-mixed", "iql-ft1800-maze6-w192-mixed"),
        ("maze5 + the two `lacam_star` rounds in mazes at 32 and 48 agents (`iql-ft1800-maze7-w192-mixed`)",
         "per_agent_random_10x10_maze7.json", "iql iql-ft1800-maze7-w192-mixed", "iql-ft1800-maze7-w192-mixed"),
        ("maze5 + CBS from its states at 3 and 4 agents, its shielded moves at 8 (`iql-ft1800-small4r-w192-mixed`)",
         "per_agent_random_10x10_small.json", "iql iql-ft1800-small4r-w192-mixed", "iql-ft1800-small4r-w192-mixed"),
        ("the same + its shielded moves in crowds and mazes (`iql-ft1800-small4rc-w192-mixed`)",
         "per_agent_random_10x10_small.json", "iql iql-ft1800-small4rc-w192-mixed", "iql-ft1800-small4rc-w192-mixed"),
        ("maze5 + those sets + a second round of each from small4rc's states (`iql-ft1800-small5-w192-mixed`)",
         "per_agent_random_10x10_small5.json", "iql iql-ft1800-small5-w192-mixed", "iql-ft1800-small5-w192-mixed"),
        ("the same sets from small4rc's weights (`iql-ft1800-small5i-w192-mixed`, shipped 2026-12-24)",
         "per_agent_random_10x10_small5.json", "iql iql-ft1800-small5i-w192-mixed", "iql-ft1800-small5i-w192-mixed"),
        ("+ a third round and CBS on 5–8-sided maps, from small5i's states (`iql-ft1800-small6ip-w192-mixed`, shipped "
         "2026-12-24 – 25)", "per_agent_random_10x10_small6.json", "iql iql-ft1800-small6ip-w192-mixed",
         "iql-ft1800-small6ip-w192-mixed"),
        (f"**the shipped model**: its weights, hearing the 4 nearest neighbours instead of 8 (`{SHIPPED_RUN}`)",
         SHIPPED_HELD_OUT, f"iql {SHIPPED_RUN}", SHIPPED_RUN),
        ("+ a fourth round from its states and weights, not shipped (`iql-ft1800-small7-w192-mixed`)",
         "per_agent_random_10x10_small7.json", "iql iql-ft1800-small7-w192-mixed", "iql-ft1800-small7-w192-mixed"),
        ("192 wide, CBS/LaCAM teachers (`iql-ft1800-auto4-w192-mixed`)", "per_agent_random_10x10_cbs_rounds.json",
         "iql iql-ft1800-auto4-w192-mixed", "iql-ft1800-auto4-w192-mixed")))),
    "per-agent-mixers:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_mixers.json")),
    "per-agent-dagger:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_dagger.json")),
    "per-agent-dagger2:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_dagger2.json")),
    "per-agent-bc-steps:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_dagger2.json", "per_agent_random_10x10_bc_steps.json",
        "per_agent_random_10x10_bc_long.json",
        only={"per_agent_random_10x10_dagger2.json": ("iql iql-bc-dagger2-mixed",)})),
    "per-agent-bc-schedule:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_bc_steps.json", "per_agent_random_10x10_bc_long.json",
        "per_agent_random_10x10_bc_cosine.json",
        only={"per_agent_random_10x10_bc_steps.json": ("iql iql-bc7200-dagger2-mixed",),
              "per_agent_random_10x10_bc_long.json": ("iql iql-bc14400-dagger2-mixed",)})),
    "per-agent-fine-tune:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_bc_long.json", "per_agent_random_10x10_fine_tune.json",
        "per_agent_random_10x10_fine_tune_s1.json", "per_agent_random_10x10_iql-ft32-dagger2-mixed.json",
        only={"per_agent_random_10x10_bc_long.json": ("iql iql-bc14400-dagger2-mixed",)})),
    "pogema-fine-tune:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("start", "iql-bc14400-dagger2-mixed"), ("same demonstrations", "iql-ft-dagger2-mixed"),
        ("same demonstrations, `seed=1`", "iql-ft-dagger2-mixed-s1"),
        ("+ a third DAgger round", "iql-ft-dagger3-mixed"),
        ("+ 32-agent LaCAM plans", "iql-ft32-dagger2-mixed")))),
    "per-agent-dagger-states:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_fine_tune.json", "per_agent_random_10x10_fine_tune_s1.json",
        "per_agent_random_10x10_small_dagger.json", "per_agent_random_10x10_small_dagger_s1.json",
        "per_agent_random_10x10_delta.json", "per_agent_random_10x10_delta_s1.json",
        "per_agent_random_10x10_delta2.json", "per_agent_random_10x10_delta2_s1.json",
        only={"per_agent_random_10x10_fine_tune.json": ("iql iql-ft-dagger2-mixed",)})),
    "pogema-dagger-states:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("no new round", "iql-ft-dagger2-mixed"), ("no new round, `seed=1`", "iql-ft-dagger2-mixed-s1"),
        ("uniform", "iql-ft-small-dagger-mixed"), ("uniform, `seed=1`", "iql-ft-small-dagger-mixed-s1"),
        ("delta", "iql-ft-delta-mixed"), ("delta, `seed=1`", "iql-ft-delta-mixed-s1"),
        ("second delta round", "iql-ft-delta2-mixed"), ("second delta round, `seed=1`", "iql-ft-delta2-mixed-s1")))),
    "per-agent-one-hour:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_fine_tune.json", "per_agent_random_10x10_fine_tune_s1.json",
        "per_agent_random_10x10_2t.json", "per_agent_random_10x10_30min.json",
        only={"per_agent_random_10x10_fine_tune.json": ("iql iql-ft-dagger2-mixed",)})),
    "pogema-one-hour:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("shipped, one thread beside other jobs", "iql-ft-dagger2-mixed"),
        ("`seed=1`, the same way", "iql-ft-dagger2-mixed-s1"),
        ("two threads, alone", "iql-ft-dagger2-mixed-2t"),
        ("30 minutes: 9,600 cosine steps from scratch, two threads", "iql-bc9600cos-dagger2-mixed-2t")))),
    "per-agent-12000-steps:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_bc_cosine.json", "per_agent_random_10x10_30min.json",
        "per_agent_random_10x10_12000cos.json", "per_agent_random_10x10_30min_budget.json",
        only={"per_agent_random_10x10_bc_cosine.json": ("iql iql-bc14400cos-dagger2-mixed",)})),
    "pogema-12000-steps:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("9,600 cosine steps, 2026-12-20", "iql-bc9600cos-dagger2-mixed-2t"),
        ("12,000 cosine steps, 2026-12-21", "iql-bc12000cos-dagger2-mixed-2t"),
        ("14,400 cosine steps, one thread, 2026-12-20", "iql-bc14400cos-dagger2-mixed")))),
    "per-agent-projected:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_bc_cosine.json", "per_agent_random_10x10_12000cos.json",
        "per_agent_random_10x10_30min_proj.json", "per_agent_random_10x10_30min_proj_s1.json",
        "per_agent_random_10x10_ft_proj.json",
        only={"per_agent_random_10x10_bc_cosine.json": ("iql iql-bc14400cos-dagger2-mixed",)})),
    "pogema-projected:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("14,400 cosine steps, one thread, 2026-12-20", "iql-bc14400cos-dagger2-mixed"),
        ("12,000 cosine steps, 2026-12-21", "iql-bc12000cos-dagger2-mixed-2t"),
        ("30 minutes, projected attention", "iql-bc30min-proj-dagger2-mixed-2t"),
        ("the same, `seed=1`", "iql-bc30min-proj-dagger2-mixed-2t-s1"),
        ("the shipped recipe, projected attention", "iql-ft-proj-dagger2-mixed-2t")))),
    "comm-cost:table": (RESULTS_MD, comm_cost_table),
    "update-cost-comm:table": (RESULTS_MD, update_cost_comm_table),
    "projected-attention:table": (RESULTS_MD, projected_attention_table),
    "bf16-step:table": (RESULTS_MD, bf16_step_table),
    "comm-cost-mha:table": (RESULTS_MD, lambda: comm_cost_table("comm_cost_mha.json")),
    "comm-cost-projected:table": (RESULTS_MD, lambda: comm_cost_table("comm_cost_projected.json")),
    "comm-cost-runs:table": (RESULTS_MD, lambda: comm_cost_table("comm_cost_runs.json")),
    "replay-memory:table": (RESULTS_MD, replay_memory_table),
    "failure-anatomy:table": (RESULTS_MD, failure_anatomy_table),
    "demo-conventions:table": (RESULTS_MD, demo_conventions_table),
    "failure-anatomy-prioritized:table": (RESULTS_MD,
                                          lambda: failure_anatomy_table("failure_anatomy_prioritized.json")),
    "per-agent-lacam:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_bc_cosine.json", "per_agent_random_10x10_lacam.json",
        "per_agent_random_10x10_lacam_dagger.json",
        only={"per_agent_random_10x10_bc_cosine.json": ("iql iql-bc7200cos-dagger2-mixed",)})),
    "per-agent-priority:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_cbs_priority.json",
                                                                      "per_agent_random_10x10_lacam_priority_s1.json")),
    "per-agent-prioritized:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_prioritized.json")),
    "per-agent-prioritized-rounds:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_prioritized_rounds.json")),
    "per-agent-prioritized-ft:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_bc_cosine.json", "per_agent_random_10x10_fine_tune.json",
        "per_agent_random_10x10_prioritized_ft.json",
        only={"per_agent_random_10x10_bc_cosine.json": ("iql iql-bc7200cos-dagger2-mixed",),
              "per_agent_random_10x10_fine_tune.json": ("iql iql-ft-dagger2-mixed",)})),
    "pogema-prioritized:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("CBS, two DAgger rounds", "iql-bc7200cos-dagger2-mixed"),
        ("LaCAM, `observation=fov_priority`", "iql-bc7200cos-lacam-prio-mixed"),
        ("prioritized, three DAgger rounds", "iql-bc7200cos-pp-dagger3-mixed"),
        ("prioritized, `observation=fov_priority`, three DAgger rounds", "iql-bc7200cos-pp-prio-dagger3-mixed")))),
    "per-agent-prioritized-fallback:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_prioritized.json", "per_agent_random_10x10_prioritized_fallback.json",
        only={"per_agent_random_10x10_prioritized.json": ("iql iql-bc3600cos-pp-mixed",
                                                          "iql iql-bc3600cos-pp-prio-mixed")})),
    "pogema-prioritized-fallback:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("prioritized", "iql-bc3600cos-pp-mixed"),
        ("prioritized, `observation=fov_priority`", "iql-bc3600cos-pp-prio-mixed"),
        ("prioritized then CBS / LaCAM, `observation=fov_priority`", "iql-bc3600cos-ppfb-prio-mixed")),
        sets=("puzzles",))),
    "per-agent-farthest:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_prioritized.json", "per_agent_random_10x10_farthest.json",
        "per_agent_random_10x10_farthest_s1.json",
        only={"per_agent_random_10x10_prioritized.json": ("iql iql-bc3600cos-pp-mixed",
                                                          "iql iql-bc3600cos-pp-prio-mixed")})),
    "per-agent-farthest-rounds:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_farthest_rounds.json")),
    "per-agent-farthest-ft:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_fine_tune.json", "per_agent_random_10x10_prioritized_ft.json",
        "per_agent_random_10x10_farthest_ft.json", "per_agent_random_10x10_farthest_round4.json",
        only={"per_agent_random_10x10_fine_tune.json": ("iql iql-ft-dagger2-mixed",),
              "per_agent_random_10x10_prioritized_ft.json": ("iql iql-ft3600-pp-dagger3-mixed",)})),
    "pogema-farthest:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("the shipped model: CBS, two DAgger rounds, 18,000 steps", "iql-ft-dagger2-mixed"),
        ("prioritized, three DAgger rounds, 7,200 steps", "iql-bc7200cos-pp-dagger3-mixed"),
        ("furthest first, three DAgger rounds, 7,200 + 3,600 steps", "iql-ft3600-ppf-dagger3-mixed"),
        ("the same, `observation=fov_priority`", "iql-ft3600-ppf-prio-dagger3-mixed"),
        ("furthest first, `fov`, a fourth round + 1,800 steps", "iql-ft1800-ppf-dagger4-mixed")))),
    "failure-anatomy-farthest:table": (RESULTS_MD,
                                       lambda: failure_anatomy_table("failure_anatomy_farthest.json")),
    "per-agent-shielded-rounds:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_shielded_rounds.json")),
    "teacher-agreement:table": (RESULTS_MD, teacher_agreement_table),
    "per-agent-shielded:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_farthest_round4.json", "per_agent_random_10x10_shielded.json",
        "per_agent_random_10x10_shielded_wide.json")),
    "pogema-shielded:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("the shipped model", "iql-ft-dagger2-mixed"),
        ("furthest first, four rounds + 1,800 steps (above)", "iql-ft1800-ppf-dagger4-mixed"),
        ("three shielded rounds on top", "iql-ft1800-ppf-dagger7-shield-mixed"),
        ("a 7,200-step clone of all seven rounds, twice as wide", "iql-bc7200cos-sh7-wide-mixed"),
        ("the same + 1,800 steps", "iql-ft1800-sh7-wide-mixed")))),
    "per-agent-wider:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_wider.json", "per_agent_random_10x10_cbs_wide.json",
        only={"per_agent_random_10x10_cbs_wide.json": ("iql iql-bc7200cos-cbs2-wide-mixed",)})),
    "per-agent-paired:table": (RESULTS_MD, lambda: paired_table(
        "per_agent_random_10x10_paired.json", "per_agent_random_10x10_wider.json",
        "per_agent_random_10x10_cbs_wide.json")),
    "pogema-wider:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("the shipped model", "iql-ft-dagger2-mixed"),
        ("seven rounds, 128 wide, + 1,800 steps (above)", "iql-ft1800-sh7-wide-mixed"),
        ("the same, 192 wide", "iql-ft1800-sh7-w192-mixed"),
        ("the shipped model's CBS demonstrations, 128 wide", "iql-bc7200cos-cbs2-wide-mixed")))),
    "per-agent-cbs-rounds:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_cbs_rounds.json")),
    "per-agent-cbs-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_cbs_rounds.json")),
    "pogema-cbs-rounds:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("the shipped model", "iql-ft-dagger2-mixed"),
        ("192 wide, furthest-first and shielded teachers (above)", "iql-ft1800-sh7-w192-mixed"),
        ("CBS/LaCAM demonstrations, 128 wide (above)", "iql-bc7200cos-cbs2-wide-mixed"),
        ("the same, 192 wide, + two CBS/LaCAM rounds", "iql-ft1800-auto4-w192-mixed")))),
    "per-agent-crowd:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_crowd.json", "per_agent_random_10x10_crowd2.json")),
    "per-agent-crowd-paired:table": (RESULTS_MD, lambda: paired_table(
        "per_agent_random_10x10_crowd.json", "per_agent_random_10x10_crowd2.json")),
    "pogema-crowd:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("the shipped model", "iql-ft-dagger2-mixed"),
        ("192 wide, seven rounds + 1,800 steps (above)", "iql-ft1800-sh7-w192-mixed"),
        ("+ a shielded round at 32 agents", "iql-ft1800-crowd32-w192-mixed"),
        ("+ a second, at 32 and 64 agents", "iql-ft1800-crowd2-w192-mixed")))),
    "per-agent-maze:table": (RESULTS_MD, lambda: per_agent_table("per_agent_random_10x10_maze.json")),
    "per-agent-maze-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_maze.json")),
    "pogema-maze:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("two rounds in crowds (above)", "iql-ft1800-crowd2-w192-mixed"),
        ("+ a third, at 48 agents", "iql-ft1800-crowd3-w192-mixed"),
        ("+ the third and rounds in mazes at 16, 32 and 48 agents", "iql-ft1800-maze3-w192-mixed")))),
    "lacam-restarts:table": (RESULTS_MD, lacam_restarts_table),
    "lacam-star:table": (RESULTS_MD, planner_table),
    **round_tables("mazer", ("per_agent_random_10x10_maze.json", "per_agent_random_10x10_mazer.json"),
                   ("shielded rounds in mazes (above)", "iql-ft1800-maze3-w192-mixed"),
                   ("+ LaCAM-restarts rounds from its states in mazes, 32 and 48 agents",
                    "iql-ft1800-maze4-w192-mixed")),
    **round_tables("mazero", ("per_agent_random_10x10_mazer.json", "per_agent_random_10x10_mazero.json"),
                   ("LaCAM-restarts rounds within 128 steps (above)", "iql-ft1800-maze4-w192-mixed"),
                   ("+ rounds from its states with `dagger.overrun=true`, 32 and 48 agents",
                    "iql-ft1800-maze5-w192-mixed")),
    **round_tables("mazel", ("per_agent_random_10x10_mazero.json", "per_agent_random_10x10_mazel.json"),
                   ("rounds past the episode's end (above)", "iql-ft1800-maze5-w192-mixed"),
                   ("+ `lacam_star` rounds from its states: mazes at 32, 48, 64 agents, random at 64",
                    "iql-ft1800-maze6-w192-mixed")),
    "demo-storage:table": (RESULTS_MD, demo_storage_table),
    "teacher-agreement-lacam-star:table": (RESULTS_MD, lambda: teacher_agreement_rounds_table(
        *(f"teacher_agreement_{name}.json" for name in ("mazero48", "mazel48", "mazel64", "randl64", "crowd48c")))),
    **round_tables("maze7", ("per_agent_random_10x10_mazero.json", "per_agent_random_10x10_maze7.json"),
                   ("rounds past the episode's end (above)", "iql-ft1800-maze5-w192-mixed"),
                   ("+ the `lacam_star` rounds in mazes at 32 and 48 agents only", "iql-ft1800-maze7-w192-mixed")),
    "pogema-maze7-vs-maze6:table": (RESULTS_MD, lambda: pogema_paired_table("iql-ft1800-maze6-w192-mixed",
                                                                           "iql-ft1800-maze7-w192-mixed")),
    "per-agent-small:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_mazero.json", "per_agent_random_10x10_small.json",
        "per_agent_random_10x10_small_s1.json",
        only={"per_agent_random_10x10_mazero.json": ("rule (joint)", "rule (independent)",
                                                     "iql iql-ft1800-maze5-w192-mixed"),
              "per_agent_random_10x10_small_s1.json": ("iql iql-ft1800-small4r-w192-mixed-s1",)})),
    "per-agent-small-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_small.json")),
    "per-agent-small-s1-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_small_s1.json")),
    "pogema-small:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("rounds past the episode's end (above)", "iql-ft1800-maze5-w192-mixed"),
        ("+ CBS at 3, 4 and 6 agents and its shielded moves at 8", "iql-ft1800-small-w192-mixed"),
        ("+ CBS at 3 and 4 agents and three times the shielded moves at 8", "iql-ft1800-small4r-w192-mixed"),
        ("the same + its shielded moves in crowds and mazes", "iql-ft1800-small4rc-w192-mixed")))),
    "pogema-small-paired:table": (RESULTS_MD, lambda: pogema_paired_table("iql-ft1800-maze5-w192-mixed",
                                                                         "iql-ft1800-small4rc-w192-mixed")),
    "per-agent-small5:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_small.json", "per_agent_random_10x10_small5.json",
        "per_agent_random_10x10_small5_s1.json",
        only={"per_agent_random_10x10_small5_s1.json": ("iql iql-ft1800-small5i-w192-mixed-s1",),
              "per_agent_random_10x10_small.json": ("rule (joint)", "rule (independent)",
                                                    "iql iql-ft1800-small4r-w192-mixed",
                                                    "iql iql-ft1800-small4rc-w192-mixed")})),
    "per-agent-small5-s1-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_small5_s1.json")),
    "per-agent-small5-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_small5.json")),
    "pogema-small5:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("maze5 + CBS at 3 and 4 agents, its shielded moves at 8, in crowds and mazes (above)",
         "iql-ft1800-small4rc-w192-mixed"),
        ("maze5 + those sets + a second round of each, from small4rc's states", "iql-ft1800-small5-w192-mixed"),
        ("the same sets, from small4rc's weights", "iql-ft1800-small5i-w192-mixed"),
        ("the same, `seed=1`", "iql-ft1800-small5i-w192-mixed-s1")))),
    "pogema-small5-paired:table": (RESULTS_MD, lambda: pogema_paired_table("iql-ft1800-small4rc-w192-mixed",
                                                                          "iql-ft1800-small5i-w192-mixed")),
    "per-agent-small6:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_small5.json", "per_agent_random_10x10_small6.json", "per_agent_random_10x10_agg.json",
        only={"per_agent_random_10x10_small5.json": ("rule (joint)", "rule (independent)",
                                                     "iql iql-ft1800-small5i-w192-mixed"),
              "per_agent_random_10x10_agg.json": ("iql iql-bc6600cos-agg-w192-mixed",)})),
    "per-agent-small6-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_small6.json",
                                                                      "per_agent_random_10x10_agg.json")),
    "pogema-small6:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("the first two rounds, from small4rc's weights (above)", "iql-ft1800-small5i-w192-mixed"),
        ("+ a third round of the five kinds, from small5i's states and weights", "iql-ft1800-small6i-w192-mixed"),
        ("+ CBS from its states on 5–8-sided maps at 3 and 4 agents", "iql-ft1800-small6ip-w192-mixed"),
        ("those 20 sets, from random weights in one run", "iql-bc6600cos-agg-w192-mixed")))),
    "pogema-small6-paired:table": (RESULTS_MD, lambda: pogema_paired_table("iql-ft1800-small5i-w192-mixed",
                                                                          "iql-ft1800-small6ip-w192-mixed")),
    **round_tables("small7", ("per_agent_random_10x10_small6.json", "per_agent_random_10x10_small7.json"),
                   ("a third round and CBS on 5–8-sided maps, from small5i's states (above)",
                    "iql-ft1800-small6ip-w192-mixed"),
                   ("+ a fourth round of those seven kinds and CBS at 2 agents on 5–8-sided maps, from its states "
                    "and weights", "iql-ft1800-small7-w192-mixed"),
                   ("small6ip's own cloning again, `seed=1`", "iql-ft1800-small6ip-w192-mixed-s1")),
    "pogema-small7-seed:table": (RESULTS_MD, lambda: pogema_paired_table("iql-ft1800-small6ip-w192-mixed",
                                                                         "iql-ft1800-small6ip-w192-mixed-s1")),
    "per-agent-avg:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_small6.json", "per_agent_random_10x10_small7.json", "per_agent_random_10x10_avg.json",
        only={"per_agent_random_10x10_small6.json": ("rule (joint)", "rule (independent)",
                                                     "iql iql-ft1800-small6ip-w192-mixed"),
              "per_agent_random_10x10_small7.json": ("iql iql-ft1800-small6ip-w192-mixed-s1",
                                                     "iql iql-ft1800-small7-w192-mixed")})),
    "per-agent-avg-paired:table": (RESULTS_MD, lambda: paired_table("per_agent_random_10x10_avg.json")),
    "pogema-avg:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("small6ip, `seed=0` (shipped)", "iql-ft1800-small6ip-w192-mixed"),
        ("small6ip, `seed=1`", "iql-ft1800-small6ip-w192-mixed-s1"),
        ("small7", "iql-ft1800-small7-w192-mixed"),
        ("the mean of small6ip's two seeds' weights", "iql-ft1800-small6ip-w192-mixed-avg2"),
        ("the mean of all three's", "iql-ft1800-small7-w192-mixed-avg3")))),
    "validation:table": (RESULTS_MD, lambda: pogema_csr_table(VALIDATION_ROWS + (("no learning", "rule"),),
                                                               VALIDATION_SETS, root=VALIDATION_RESULTS)),
    "validation-ranks:table": (RESULTS_MD, lambda: validation_table("iql-ft1800-small6ip-w192-mixed",
                                                                    VALIDATION_ROWS)),
    "validation-seed:table": (RESULTS_MD, lambda: pogema_paired_table(
        "iql-ft1800-small6ip-w192-mixed", "iql-ft1800-small6ip-w192-mixed-s1", VALIDATION_SETS,
        root=VALIDATION_RESULTS, total=True)),
    "validation-seeds3:table": (RESULTS_MD, lambda: validation_table("iql-ft1800-small6ip-w192-mixed", SEEDS3_ROWS)),
    "per-agent-seeds3:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_small6.json", "per_agent_random_10x10_small7.json", "per_agent_random_10x10_avg.json",
        "per_agent_random_10x10_seeds3.json",
        only={"per_agent_random_10x10_small6.json": ("rule (joint)", "iql iql-ft1800-small6ip-w192-mixed"),
              "per_agent_random_10x10_small7.json": ("iql iql-ft1800-small6ip-w192-mixed-s1",),
              "per_agent_random_10x10_avg.json": ("iql iql-ft1800-small6ip-w192-mixed-avg2",),
              "per_agent_random_10x10_seeds3.json": ("iql iql-ft1800-small6ip-w192-mixed-s2",
                                                     "iql iql-ft1800-small6ip-w192-mixed-avg3")})),
    "pogema-seeds3:table": (RESULTS_MD, lambda: pogema_csr_table(SEEDS3_ROWS)),
    "crowd-screen:table": (RESULTS_MD, lambda: crowd_screen_table(names=CROWD_SCREEN_ROWS)),
    "crowd-screen-small7:table": (RESULTS_MD, lambda: crowd_screen_table(RESULTS_DIR / "crowd_screen_small7",
                                                                         ["base", "max_neighbours=4"])),
    "crowd-screen-networks:table": (RESULTS_MD, lambda: crowd_screen_gains((
        ("step 9, seed 0 (`iql-ft1800-small6ip-w192-mixed`)", CROWD_SCREEN),
        ("step 9, seed 1 (`iql-ft1800-small6ip-w192-mixed-s1`)", RESULTS_DIR / "crowd_screen_s1"),
        ("step 9, seed 2 (`iql-ft1800-small6ip-w192-mixed-s2`)", RESULTS_DIR / "crowd_screen_s2"),
        ("step 10 (`iql-ft1800-small7-w192-mixed`)", RESULTS_DIR / "crowd_screen_small7")),
        ("max_neighbours=4", "max_neighbours=5", "max_neighbours=6"))),
    "validation-neighbours:table": (RESULTS_MD, lambda: validation_table("iql-ft1800-small6ip-w192-mixed",
                                                                         NEIGHBOURS_ROWS)),
    "pogema-neighbours:table": (RESULTS_MD, lambda: pogema_csr_table(NEIGHBOURS_ROWS)),
    "pogema-neighbours-paired:table": (RESULTS_MD, lambda: pogema_paired_table(
        "iql-ft1800-small6ip-w192-mixed", "iql-ft1800-small6ip-w192-mixed-k4", total=True)),
    "per-agent-neighbours:table": (RESULTS_MD, lambda: per_agent_table(
        "per_agent_random_10x10_small6.json", "per_agent_random_10x10_small6_k4.json",
        only={"per_agent_random_10x10_small6.json": ("rule (joint)", "iql iql-ft1800-small6ip-w192-mixed"),
              "per_agent_random_10x10_small6_k4.json": ("iql iql-ft1800-small6ip-w192-mixed-k4",)})),
    "validation-trained-neighbours:table": (RESULTS_MD, lambda: validation_csr_tables(TRAINED_NEIGHBOURS_ROWS)),
    "pogema-neighbours-seeds:table": (RESULTS_MD, lambda: play_gain_table(tuple(
        (f"step 9, seed {k} (`{run}`)", run, f"{run}-k4") for k, run in enumerate(STEP9_SEEDS)), "hearing 4")),
    "validation-neighbours-seeds:table": (RESULTS_MD, lambda: validation_table(SHIPPED_RUN, STEP9_SEEDS_K4)),
    "validation-crowd-data:table": (RESULTS_MD, lambda: validation_csr_tables(*CROWD_DATA_ROWS)),
    "validation-one-run:table": (RESULTS_MD, lambda: validation_csr_tables(*ONE_RUN_ROWS)),
    "per-agent-one-run:table": (RESULTS_MD, lambda: per_agent_table(
        SHIPPED_HELD_OUT, "per_agent_random_10x10_one_run.json",
        only={SHIPPED_HELD_OUT: ("rule (joint)", "iql iql-ft1800-small6ip-w192-mixed-k4"),
              "per_agent_random_10x10_one_run.json": (f"iql {ONE_RUN}", f"iql {ONE_RUN}-k4")})),
    "paired-one-run:table": (RESULTS_MD, lambda: paired_table(SHIPPED_HELD_OUT, "per_agent_random_10x10_one_run.json")),
    "validation-ensemble:table": (RESULTS_MD, lambda: validation_csr_tables(ENSEMBLE_ROWS)),
    "comm-cost-ensemble:table": (RESULTS_MD, lambda: comm_cost_table("comm_cost_ensemble.json")),
    "validation-crowd-weight:table": (RESULTS_MD, lambda: validation_csr_tables(*CROWD_WEIGHT_ROWS)),
    "pogema-lacam:table": (RESULTS_MD, lambda: pogema_csr_table((
        ("CBS, two DAgger rounds", "iql-bc7200cos-dagger2-mixed"),
        ("LaCAM", "iql-bc7200cos-lacam-mixed"),
        ("LaCAM, `observation=fov_priority`", "iql-bc7200cos-lacam-prio-mixed"),
        ("LaCAM, two DAgger rounds", "iql-bc7200cos-lacam-dagger2-mixed")))),
}


def replace_block(text: str, name: str, block: str) -> str:
    pattern = re.compile(rf"(<!-- {name} -->\n)(.*?)(<!-- /{name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"error: no <!-- {name} --> … <!-- /{name} --> markers")
    return pattern.sub(lambda m: m.group(1) + block + m.group(3), text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 on a difference")
    args = parser.parse_args()
    texts = {path: path.read_text() for path, _ in TABLES.values()}
    new = dict(texts)
    for name, (path, render) in TABLES.items():
        new[path] = replace_block(new[path], name, render())
    stale = [path for path in texts if new[path] != texts[path]]
    if args.check:
        if stale:
            print(f"error: {', '.join(p.relative_to(ROOT).as_posix() for p in stale)}: not what benchmarks/results "
                  "gives; run python benchmarks/tables.py", file=sys.stderr)
            sys.exit(1)
        return
    for path in stale:
        write_text_atomic(path, new[path])
        print(f"rewrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
