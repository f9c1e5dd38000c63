"""README.md shows exactly the install and test commands that CI (.ci/run) runs."""

from __future__ import annotations

from pathlib import Path

from conftest import load_benchmark

ROOT = Path(__file__).resolve().parent.parent


def ci_commands() -> list[str]:
    """The project's install and test command lines of .ci/run (not its venv or torch set-up)."""
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    return [line for line in lines
            if line and not line.startswith("#") and ("pip install -e" in line or "pytest" in line)]


def load_tables():
    """``benchmarks/tables.py`` as a module (it is a script, not part of the package)."""
    return load_benchmark("tables")


def test_ci_has_install_and_test_commands():
    commands = ci_commands()
    assert any("pip install -e" in c for c in commands), ".ci/run installs the package"
    assert any("python -m pytest" in c for c in commands), ".ci/run runs the tests"


def test_readme_shows_the_ci_commands_verbatim():
    readme = (ROOT / "README.md").read_text()
    missing = [c for c in ci_commands() if c not in readme]
    assert not missing, f"README.md lacks these .ci/run command lines (verbatim): {missing}"


def test_tables_match_the_committed_results():
    """README.md's, RESULTS.md's and MODEL.md's generated tables are what benchmarks/tables.py makes of
    benchmarks/results."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "tables.py"), "--check"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_every_table_marker_has_a_renderer_and_its_results_file_is_committed():
    """Each <!-- name --> … <!-- /name --> block in README.md / RESULTS.md / the shipped model's MODEL.md is one of
    benchmarks/tables.py's TABLES, and every results file it reads is tracked by git (not ignored scratch output)."""
    import re
    import subprocess

    tables = load_tables()
    for path in (ROOT / "README.md", ROOT / "benchmarks" / "RESULTS.md", tables.MODEL_MD):
        names = re.findall(r"<!-- /([\w:-]+) -->", path.read_text())
        assert names, path
        for name in names:
            assert name in tables.TABLES and tables.TABLES[name][0] == path, f"{path.name}: {name} has no renderer"
    for _, render in tables.TABLES.values():
        render()
    listed = subprocess.run(["git", "ls-files", "benchmarks/results"], cwd=ROOT, capture_output=True, text=True)
    if listed.returncode:  # not a git checkout (an sdist): nothing to check
        return
    tracked = set(listed.stdout.split())
    untracked = [p.relative_to(ROOT).as_posix() for p in tables.READ if p.relative_to(ROOT).as_posix() not in tracked]
    assert tables.READ and not untracked, f"results files the tables read are not committed: {untracked}"


def test_a_family_of_joint_runs_is_one_row_with_each_count_from_its_own_network():
    tables = load_tables()
    results = [{"label": f"dqn bc-n{n}{tail}", "summary": [{"num_agents": n, "CSR": n / 10}]}
               for tail in ("", " + loop_break") for n in (3, 2)]
    results.append({"label": "iql bc-mixed", "summary": [{"num_agents": 2, "CSR": 0.5}, {"num_agents": 3, "CSR": 0.4}]})
    rows = tables.families(results)
    assert list(rows) == ["dqn bc-n3/2", "dqn bc-n3/2 + loop_break", "iql bc-mixed"]
    assert {n: s["CSR"] for n, s in rows["dqn bc-n3/2"].items()} == {3: 0.3, 2: 0.2}


def test_published_rows_come_from_the_result_with_most_references_whichever_rows_are_shown():
    tables = load_tables()

    def result(name: str, refs: int) -> dict:
        rows = [{"num_agents": 8, "ref_SoC": 10.0 if i < refs else None} for i in range(4)]
        return {"label": name, "summary": [{"num_agents": 8, "CSR": 1.0}], "rows": rows,
                "published": {"DCC": [{"num_agents": 8, "CSR": 0.9, "SoC_over_ref": 1.0 + refs / 100}]}}

    few, most, also_most = result("a", 1), result("b", 3), result("c", 3)
    assert tables.published_rows([few, most, also_most])["DCC"][8]["SoC_over_ref"] == 1.03
    assert tables.published_rows([also_most, most, few])["DCC"][8] is also_most["published"]["DCC"][0]
    headline = tables.compact_table("random", [few], published_from=[few, most])
    assert headline[-1] == "| DCC (published) | 0.900 (1.03) |"


def test_every_link_into_results_md_names_one_of_its_headings():
    import re

    def slug(heading: str) -> str:  # GitHub's anchors: lower case, punctuation dropped, spaces to hyphens
        return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")

    results = (ROOT / "benchmarks" / "RESULTS.md").read_text()
    anchors = {slug(line.lstrip("#")) for line in results.splitlines() if line.startswith("#")}
    links = re.findall(r"RESULTS\.md#([^)\s]+)\)", (ROOT / "README.md").read_text())
    own = re.findall(r"\]\(#([^)\s]+)\)", results)  # RESULTS.md's links into itself (its contents)
    assert links and own and not sorted(set(links + own) - anchors), sorted(set(links + own) - anchors)


def _benchmark(root: Path, suite: str, policy: str, solved: list[float]) -> None:
    """A ``benchmark.json`` of ``policy`` on ``suite``: one agent count (4), one instance per entry of ``solved``."""
    import json

    rows = [{"map_name": f"m{k}", "seed": k, "num_agents": 4, "CSR": c} for k, c in enumerate(solved)]
    out = root / f"{suite}-{policy}"
    out.mkdir(parents=True)
    (out / "benchmark.json").write_text(json.dumps({
        "suite": suite, "config": {"policy": f"runs/{policy}", "loop_break": False, "shield": None}, "rows": rows,
        "summary": [{"num_agents": 4, "CSR": sum(solved) / len(solved)}]}))


def test_a_play_gain_is_paired_per_network_and_averaged(tmp_path):
    """play_gain_table: each network against its own way of playing, and the mean of the differences."""
    tables = load_tables()
    for policy, a, b in (("net", [0, 0, 1, 1], [1, 0, 0, 1]), ("net-k4", [1, 1, 1, 1], [1, 0, 1, 1]),
                         ("other", [1, 1, 0, 0], [0, 0, 0, 0]), ("other-k4", [1, 1, 0, 0], [0, 0, 0, 0])):
        _benchmark(tmp_path, "puzzles", policy, a)
        _benchmark(tmp_path, "random", policy, b)
    text = tables.play_gain_table((("a", "net", "net-k4"), ("b", "other", "other-k4")), "hearing 4",
                                  sets=("puzzles", "random"), root=tmp_path)
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines()[2:]]
    assert rows[0][:4] == ["a", "1.000", "1.750", rows[0][3]] and rows[0][3].startswith("+0.750 ± ")
    assert rows[0][4] == "0.500 → 0.750"  # random at its largest count (4)
    assert rows[1][1:4] == ["0.500", "0.500", "+0.000 ± 0.000"]
    assert rows[2][:4] == ["mean of the 2", "0.750", "1.125", rows[2][3]] and rows[2][3].startswith("+0.375 ± ")
