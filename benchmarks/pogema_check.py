"""Check that the shipped POGEMA instances are the benchmark's own: no proven optimum beats published LaCAM.

For every instance of the asked sets and agent counts, the benchmark command's reference plan (the exact
joint-space search where the instance is tiny, CBS up to ``--cbs-max-agents`` agents) is compared with
the SoC that LaCAM published for the same (map, agent count, seed). Where the plan is a proven optimum
it must be ≤ LaCAM's SoC (LaCAM is not optimal, so it may be larger); a smaller published SoC would mean
the instance differs from the benchmark's. Plans are cached like the benchmark's (``--cache-dir``).

    python benchmarks/pogema_check.py --sets puzzles random mazes --max-agents 8 \
        --json benchmarks/results/pogema/check.json

Maps the benchmark's own summary drops (``puzzle-06``, infeasible for some agent counts) are left out, as
the benchmark command leaves them out. Prints one line per (set, agent count) and exits 1 if any proven
optimum exceeds the published SoC.
"""

from __future__ import annotations

import argparse
import sys

from omegaconf import OmegaConf

from mapf_torchrl.benchmark import BenchmarkConfig, reference_plans
from mapf_torchrl.envs.pogema import POGEMA_SETS, pogema_benchmark, published_results
from mapf_torchrl.utils import provenance, write_json_atomic


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", nargs="+", default=["puzzles"], choices=list(POGEMA_SETS))
    parser.add_argument("--max-agents", type=int, default=8, help="skip agent counts above this")
    parser.add_argument("--cbs-max-agents", type=int, default=8)
    parser.add_argument("--time-limit", type=float, default=10.0, help="seconds per instance for CBS")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cache-dir", default=None)
    parser.add_argument("--json", help="write the counts here too")
    args = parser.parse_args()
    cfg = OmegaConf.merge(OmegaConf.structured(BenchmarkConfig), {
        "reference": "auto", "cbs_max_agents": args.cbs_max_agents, "planner_time_limit": args.time_limit,
        "workers": args.workers, "cache_dir": args.cache_dir, "progress": False,
    })
    report, bad = [], 0
    for name in args.sets:
        lacam = {(r["map_name"], r["num_agents"], r["seed"]): r["SoC"] for r in published_results(name)["LaCAM"]}
        instances = [i for i in pogema_benchmark(name) if i.map_name not in POGEMA_SETS[name].excluded_maps]
        for n in sorted({i.num_agents for i in instances}):
            if n > args.max_agents:
                continue
            part = [i for i in instances if i.num_agents == n]
            plans = reference_plans(part, cfg, POGEMA_SETS[name].max_steps)
            proven = [(p.sum_of_costs, lacam[(i.map_name, n, i.seed)]) for i, p in zip(part, plans) if p.optimal]
            above = sum(opt > pub for opt, pub in proven)
            equal = sum(opt == pub for opt, pub in proven)
            infeasible = sum(p.status == "infeasible" for p in plans)
            bad += above
            entry = {"set": name, "num_agents": n, "instances": len(part), "proven_optimal": len(proven),
                     "equal_to_lacam": equal, "below_lacam": len(proven) - equal - above, "above_lacam": above,
                     "proven_infeasible": infeasible,
                     "by": {a: sum(p.algorithm == a and p.optimal for p in plans) for a in ("exhaustive", "cbs")}}
            report.append(entry)
            print(f"{name} {n} agents: {len(part)} instances, {len(proven)} with a proven optimum "
                  f"({entry['by']['exhaustive']} exhaustive, {entry['by']['cbs']} CBS): {equal} equal to "
                  f"LaCAM's published SoC, {entry['below_lacam']} below, {above} above; "
                  f"{infeasible} proven infeasible", flush=True)
    if args.json:
        write_json_atomic(args.json, {**provenance(), "results": report})
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
