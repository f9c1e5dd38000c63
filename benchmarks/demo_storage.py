"""Memory and sampling time of demonstrations loaded into memory against read in place (``demos.storage``).

Loads the dirs as training does (:func:`mapf_torchrl.demos.load_demos`, 2 % held out), once per storage, each in
its own process, and reads that process's anonymous memory (what the copy costs; file pages a memory map reads
stay in the page cache only while memory is free) and its peak RSS, then the milliseconds per
``pretrain.batch_size`` sample after a warm-up::

    python benchmarks/demo_storage.py demos/maze16 demos/maze32 ... [--override model.hidden=[192]]

Prints a markdown table and writes ``benchmarks/results/demo_storage.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

STORAGES = ("memmap", "memory")


def status_kib() -> dict:
    """This process's ``/proc/self/status`` memory lines, in KiB."""
    lines = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    return {k: int(lines[k].split()[0]) for k in ("RssAnon", "RssFile", "VmHWM")}


def measure(storage: str, dirs: list[str], overrides: list[str], warmup: int, samples: int) -> dict:
    import torch

    from mapf_torchrl.cli import compose_config
    from mapf_torchrl.demos import load_demos

    torch.set_num_threads(1)
    cfg = compose_config("experiment=random_mixed", f"demos.storage={storage}", *overrides)
    start = time.perf_counter()
    rb, _, _ = load_demos(dirs, cfg, holdout=0.02)
    loaded, after_load = time.perf_counter() - start, status_kib()
    for _ in range(warmup):
        rb.sample(cfg.pretrain.batch_size)
    start = time.perf_counter()
    for _ in range(samples):
        rb.sample(cfg.pretrain.batch_size)
    ms = (time.perf_counter() - start) / samples * 1e3
    end = status_kib()
    return {"storage": storage, "transitions": len(rb), "load_s": loaded, "batch_size": cfg.pretrain.batch_size,
            "ms_per_sample": ms, "anon_gib_after_load": after_load["RssAnon"] / 2**20,
            "anon_gib": end["RssAnon"] / 2**20, "file_gib": end["RssFile"] / 2**20,
            "peak_rss_gib": end["VmHWM"] / 2**20}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dirs", nargs="+", help="demonstrations dirs (made by python -m mapf_torchrl.demos)")
    parser.add_argument("--override", action="append", default=[], help="a training override, e.g. model.hidden=[192]")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--samples", type=int, default=50)
    parser.add_argument("--storage", choices=STORAGES, help=argparse.SUPPRESS)  # one measurement, in a child
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "demo_storage.json")
    args = parser.parse_args()
    if args.storage:
        print(json.dumps(measure(args.storage, args.dirs, args.override, args.warmup, args.samples)))
        return
    from mapf_torchrl.utils import provenance, write_json_atomic

    rows = []
    for storage in STORAGES:
        command = [sys.executable, __file__, *args.dirs, "--storage", storage, "--warmup", str(args.warmup),
                   "--samples", str(args.samples), *(f"--override={o}" for o in args.override)]
        rows.append(json.loads(subprocess.run(command, check=True, capture_output=True, text=True).stdout
                               .strip().splitlines()[-1]))
    print(f"{rows[0]['transitions']:,} transitions from {len(args.dirs)} dirs; batches of {rows[0]['batch_size']}")
    print("| demos.storage | load s | anonymous GiB | file pages GiB | peak RSS GiB | ms / sample |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['storage']} | {r['load_s']:.1f} | {r['anon_gib']:.1f} | {r['file_gib']:.1f} | "
              f"{r['peak_rss_gib']:.1f} | {r['ms_per_sample']:.0f} |")
    write_json_atomic(args.out, {**provenance(), "dirs": args.dirs, "overrides": args.override, "rows": rows})


if __name__ == "__main__":
    main()
