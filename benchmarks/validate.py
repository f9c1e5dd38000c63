"""Score runs on the validation split (``make_validation.py``) to choose between them, then report the chosen one on
POGEMA: its CSR per set and agent count, the sum, and each run against the first, instance by instance::

    python benchmarks/validate.py benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed \\
        benchmarks/results/pogema/runs/iql-ft1800-small6ip-w192-mixed-s1

Each run plays ``val-small`` (with reference plans, so its SoC is over the optimum; the plans are cached), then
``val-random`` and ``val-mazes`` (``reference=none``), under POGEMA's collision rule and 128 steps, through
``python -m mapf_torchrl.benchmark``; results go to ``--out``/``<set>-<run>`` and a run already there is read, not
played again. A policy is a run directory, ``pretrained`` or ``rule``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import tables  # noqa: E402  (benchmarks/tables.py renders the tables)

SETS = ("val-small", "val-random", "val-mazes")


def play(policy: str, set_name: str, out: Path, workers: int) -> None:
    """One benchmark run of ``policy`` on ``set_name`` into ``out`` (nothing to do where it is there)."""
    if (out / "benchmark.json").is_file():
        return
    reference = "auto" if set_name == "val-small" else "none"
    cmd = [sys.executable, "-m", "mapf_torchrl.benchmark", f"suite={HERE / 'validation' / f'{set_name}.json.gz'}",
           f"policy={policy}", f"reference={reference}", "planner_time_limit=5", f"workers={workers}",
           "progress=false", f"hydra.run.dir={out}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode:
        sys.exit(f"error: {policy} on {set_name}: {(proc.stderr.strip().splitlines() or ['failed'])[-1]}")
    print(proc.stdout.strip().splitlines()[-1], file=sys.stderr)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories, pretrained or rule; the first is the base")
    parser.add_argument("--out", type=Path, default=tables.VALIDATION_RESULTS, help="where the benchmark runs go")
    parser.add_argument("--workers", type=int, default=1, help="planner processes for val-small's references")
    args = parser.parse_args(argv)
    for run in args.runs:
        if run not in ("pretrained", "rule") and not (Path(run) / "config.yaml").is_file():
            sys.exit(f"error: {run} is neither a run directory (no config.yaml there) nor pretrained or rule")
    names = [Path(run).name for run in args.runs]
    if len(set(names)) < len(names):
        sys.exit(f"error: two runs share a directory name ({', '.join(names)}); their results would share a folder")
    for run, name in zip(args.runs, names):
        for set_name in SETS:
            play(run, set_name, args.out / f"{set_name}-{name}", args.workers)
    sets = tuple(f"{s}.json.gz" for s in SETS)
    print(tables.pogema_csr_table(tuple(("", name) for name in names), sets, root=args.out))
    for name in names[1:]:
        print(tables.pogema_paired_table(names[0], name, sets, root=args.out, total=True))


if __name__ == "__main__":
    main()
