"""README.md shows exactly the install and test commands that CI (.ci/run) runs."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def ci_commands() -> list[str]:
    """The project's install and test command lines of .ci/run (not its venv or torch set-up)."""
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    return [line for line in lines if line and not line.startswith("#") and ("pip install -e" in line or "pytest" in line)]


def test_ci_has_install_and_test_commands():
    commands = ci_commands()
    assert any("pip install -e" in c for c in commands), ".ci/run installs the package"
    assert any("python -m pytest" in c for c in commands), ".ci/run runs the tests"


def test_readme_shows_the_ci_commands_verbatim():
    readme = (ROOT / "README.md").read_text()
    missing = [c for c in ci_commands() if c not in readme]
    assert not missing, f"README.md lacks these .ci/run command lines (verbatim): {missing}"


def test_pogema_tables_match_the_committed_results():
    """README.md's and RESULTS.md's POGEMA tables are what benchmarks/pogema_tables.py makes of benchmarks/results."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "pogema_tables.py"), "--check"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
