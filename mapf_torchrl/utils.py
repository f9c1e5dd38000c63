"""Small shared helpers: atomic file writes and one-line user errors."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    Readers never see a half-written file: the data goes to a temp file in the
    same directory, which ``os.replace`` renames over the target. On error the
    temp file is removed and the target is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix or ".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are for others to read
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def fail(message: str, code: int = 2) -> None:
    """Print one line ``error: message`` on stderr and exit with ``code`` (user mistakes, no traceback)."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(code)


def provenance() -> dict:
    """Where a result came from: the command line, the git commit (if any), the date and the machine."""
    import datetime
    import platform
    import subprocess

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent, text=True,
                                capture_output=True, timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), "commit": commit,
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}"}


def json_safe(value):
    """NaN (e.g. no solved episode) becomes null, recursively, so JSON output is strict JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


#: The file :func:`mapf_torchrl.runs.average_runs` writes beside an averaged network, naming the runs it averaged.
#: It is here, not in ``runs.py``, so that ``benchmarks/tables.py`` reads run directories without importing torch.
AVERAGED_FROM = "averaged_from.json"
#: The file :func:`mapf_torchrl.runs.export_run` writes beside a model exported with play options: the run it came
#: from and the options it changed.
EXPORTED_FROM = "exported_from.json"


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """Write ``data`` to ``path`` atomically as indented strict JSON (NaN as null, other objects as ``str``)."""
    import json

    write_text_atomic(path, json.dumps(json_safe(data), indent=2, default=str) + "\n")
