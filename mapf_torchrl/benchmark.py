"""``python -m mapf_torchrl.benchmark suite=<set or file> policy=<run dir>|pretrained|rule|cbs|lacam|lacam_star …``.

The POGEMA protocol on a whole instance set: every instance of every asked agent count is played once
under POGEMA's collision rule, for the set's step limit (128 steps; 256 on movingai), and scored with
POGEMA's metric names (CSR, ISR, SoC, makespan; :func:`~mapf_torchrl.metrics.pogema_metrics`), plus the
SoC over a reference plan's on the instances both solve. Writes into its Hydra run dir:

* ``benchmark.json``: the config, one row per instance, and the summary;
* ``benchmark.md`` / ``benchmark.csv``: mean and 95 % interval per agent count, with the published
  results of every algorithm on the same instances (sets only; ``puzzle-06`` left out, as the
  benchmark's own summary does);
* ``csr_vs_agents.png`` / ``soc_vs_agents.png``: one line per algorithm, log-scale agent axis.

Policies: a training run dir (its greedy actor; a per-agent network plays any map size and agent count,
the joint dqn only its own agent count, each map walled in inside its training map size), ``pretrained``
(the per-agent model shipped in the package), ``rule`` (:class:`~mapf_torchrl.policies.ShortestPathPolicy`,
joint where 5ⁿ allows, else independent), or a planner (``cbs``, pymapf's ``lacam``, ``lacam_star``: our port of
LaCAM3's search) whose plan is replayed through the env.
Plans are cached on disk by instance hash (``cache_dir``), so reruns are free, and planned in parallel
(``workers``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Optional

import hydra
import numpy as np
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import MISSING, DictConfig, OmegaConf

from .cli import CONFIG_DIR, clean_errors, hydra_main_with_clean_errors
from .config import COUNT, DEVICE, at_least, each, greater_than, one_of, optional, ranged, registry, validate
from .envs import MAPFEnv
from .envs.dynamics import encode_joint_action
from .envs.grid import walled
from .envs.instances import InstancePool
from .envs.pogema import POGEMA_SETS, BenchmarkInstance, load_instances, pogema_benchmark, published_results
from .evaluation import greedy_rollout
from .metrics import pogema_metrics
from .planners import (Plan, cached_plan_path, chain_plans, default_cache_dir, exhaustive_fits, path_costs,
                       plan_to_actions, solve)
from .plots import save_figure
from .policies import LOOP_BREAK_MAX_AGENTS, ShortestPathPolicy
from .utils import json_safe, provenance, write_text_atomic

PLANNERS = ("cbs", "lacam", "lacam_star")
REFERENCES = ("auto", "exhaustive", "cbs", "lacam", "lacam_star", "none")
METRICS = ("CSR", "ISR", "SoC", "makespan")


@dataclasses.dataclass
class BenchmarkConfig:
    """What ``benchmark`` reads.

    ``reference=auto`` takes the exact joint-space search's optimum where the instance has at most
    ``exhaustive_max_configurations`` joint configurations (the puzzles), CBS's up to ``cbs_max_agents``
    agents, LaCAM's plan above, and LaCAM's where CBS runs out of ``planner_time_limit``; ``none`` skips
    references.
    ``max_steps`` and ``collisions`` apply to instance files; a POGEMA set always plays its own protocol.
    """

    suite: str = MISSING  #: a POGEMA set (puzzles, random, mazes, warehouse, movingai) or a JSON file of instances
    #: a training run dir, pretrained (the model shipped in the package), rule, cbs, lacam or lacam_star
    policy: str = MISSING
    #: agent counts to play
    agents: Optional[list[int]] = ranged(None, optional(each(COUNT), "for all of the suite's"))
    loop_break: bool = False  #: never re-enter a visited joint configuration (LoopBreaker; at most 5 agents)
    #: pibt: execute the policy's most preferred collision-free joint move (a hybrid, labelled apart)
    shield: Optional[str] = ranged(None, optional(one_of(registry("shield", "SHIELDS")), "for the pure policy"))
    #: how LoopBreaker leaves a loop
    loop_escape: str = ranged("value", one_of(registry("policies", "LOOP_ESCAPES")))
    reference: str = ranged("auto", one_of(*REFERENCES))  #: the plan SoC is compared with (see above)
    cbs_max_agents: int = ranged(8, at_least(0))  #: reference=auto: CBS up to this many agents, LaCAM above
    #: reference=auto: the exact search on instances with at most this many joint configurations (0: never)
    exhaustive_max_configurations: int = ranged(100_000, at_least(0))
    planner_time_limit: float = ranged(10.0, greater_than(0))  #: seconds per instance for each planner
    workers: int = ranged(1, COUNT)  #: planner processes (joblib)
    cache_dir: Optional[str] = None  #: plan cache; null: $XDG_CACHE_HOME/mapf_torchrl/plans (~/.cache/…)
    batch: int = ranged(256, COUNT)  #: instances played side by side
    max_steps: int = ranged(128, COUNT)  #: instance files only: the step limit
    #: instance files only: the conflict rule
    collisions: str = ranged("pogema", one_of(registry("envs.dynamics", "COLLISION_RULES")))
    device: str = ranged("cpu", DEVICE)
    progress: bool = True  #: tqdm bars on stderr


ConfigStore.instance().store(name="benchmark_schema", node=BenchmarkConfig)


# --------------------------------------------------------------------------- instances and plans


def suite_instances(cfg) -> tuple[str, list[BenchmarkInstance], int, str, bool]:
    """``(name, instances, max_steps, collisions, is_set)`` of ``cfg.suite``, excluded maps dropped."""
    if cfg.suite in POGEMA_SETS:
        pset = POGEMA_SETS[cfg.suite]
        instances = [i for i in pogema_benchmark(cfg.suite) if i.map_name not in pset.excluded_maps]
        return cfg.suite, instances, pset.max_steps, "pogema", True
    check_suite(cfg)
    return Path(cfg.suite).name, load_instances(cfg.suite), cfg.max_steps, cfg.collisions, False


def check_suite(cfg) -> None:
    """``suite`` names a POGEMA set or an existing file; a ``ValueError`` naming both kinds otherwise."""
    if cfg.suite not in POGEMA_SETS and not Path(cfg.suite).is_file():
        raise ValueError(f"suite={cfg.suite}: neither a POGEMA set ({', '.join(POGEMA_SETS)}) nor an instance file")


def _solve(inst, algorithm: str, time_limit: float, max_steps: int, max_configurations: int) -> dict:
    plan = solve(inst.grid, inst.starts, inst.goals, algorithm, time_limit, max_steps=max_steps,
                 max_configurations=max_configurations)
    return dataclasses.asdict(plan)


def plans(instances, algorithm: str, cfg, max_steps: int) -> list[Plan]:
    """``algorithm``'s plan of every instance, from the disk cache where it has them, in parallel otherwise."""
    from joblib import Parallel, delayed

    folder = Path(cfg.cache_dir) if cfg.cache_dir else default_cache_dir()
    paths = [cached_plan_path(folder, i, algorithm, cfg.planner_time_limit, max_steps) for i in instances]
    missing = [k for k, p in enumerate(paths) if not p.is_file()]
    if missing:
        jobs = (delayed(_solve)(instances[k], algorithm, cfg.planner_time_limit, max_steps,
                                cfg.exhaustive_max_configurations) for k in missing)
        results = Parallel(n_jobs=cfg.workers, return_as="generator")(jobs)
        for k, plan in zip(missing, _bar(results, cfg, len(missing), f"{algorithm} plans")):
            write_text_atomic(paths[k], json.dumps(plan))
    return [Plan(**json.loads(p.read_text())) for p in paths]


def _bar(iterable, cfg, total: int, desc: str):
    if not cfg.progress:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, dynamic_ncols=True, file=sys.stderr)


def reference_chain(inst, cfg) -> tuple[str, ...]:
    """The planners that give ``inst`` its reference plan, each where those before it found none (``reference=auto``:
    the exact search on tiny instances, else CBS up to ``cbs_max_agents`` agents, then LaCAM)."""
    if cfg.reference != "auto":
        return (cfg.reference,)
    if exhaustive_fits(inst.grid, inst.num_agents, cfg.exhaustive_max_configurations):
        return "exhaustive", "lacam"
    return ("cbs", "lacam") if inst.num_agents <= cfg.cbs_max_agents else ("lacam",)


def reference_plans(instances, cfg, max_steps: int) -> list[Plan | None]:
    """The reference plan of each instance (see :class:`BenchmarkConfig`), ``None`` for ``reference=none``.

    Each planner of the chains (:func:`reference_chain`) solves all its instances at once, through the plan cache.
    """
    if cfg.reference == "none":
        return [None] * len(instances)
    return chain_plans([reference_chain(inst, cfg) for inst in instances],
                       lambda ks, algorithm, step: plans([instances[k] for k in ks], algorithm, cfg, max_steps))


class PlanPolicy(torch.nn.Module):
    """Plays fixed per-agent action sequences ``(B, T, n)``: element ``b`` takes ``actions[b, step_count]``.

    Past ``T`` every agent stays. Writes a joint action on a joint env and per-agent actions on a factored one.
    """

    def __init__(self, actions: torch.Tensor, factored: bool):
        super().__init__()
        self.actions, self.factored = actions, factored

    def forward(self, td):
        B, T, n = self.actions.shape
        t = td["step_count"].reshape(B).clamp(max=T - 1)
        act = self.actions[torch.arange(B), t]
        act = torch.where((td["step_count"].reshape(B) < T).unsqueeze(-1), act, torch.full_like(act, 4))
        if self.factored:
            td["agents", "action"] = act
        else:
            td["action"] = encode_joint_action(act)
        return td


def plan_actions(batch_plans: list[Plan], num_agents: int) -> torch.Tensor:
    """``(B, T, n)`` actions of solved plans, stay-padded; an unsolved plan stays throughout."""
    seqs = [plan_to_actions(p.paths) if p.solved else torch.full((1, num_agents), 4) for p in batch_plans]
    T = max(len(s) for s in seqs)
    out = torch.full((len(seqs), T, num_agents), 4, dtype=torch.long)
    for b, s in enumerate(seqs):
        out[b, : len(s)] = s
    return out


def check_policy(cfg, agent_counts):
    """Before anything runs: the policy names something that can play these agent counts (and shield).

    Returns:
        ``None`` for ``rule`` and the planners, else the run (:func:`~mapf_torchrl.runs.load_run`).
    """
    if cfg.shield is not None and cfg.loop_break:
        raise ValueError(f"loop_break=true and shield={cfg.shield} both choose the executed action: pick one")
    if cfg.shield is not None and cfg.policy in PLANNERS:
        raise ValueError(f"shield={cfg.shield} executes a policy's per-agent preferences; policy={cfg.policy} "
                         "plays a planner's conflict-free plan")
    if cfg.policy in ("rule", *PLANNERS):
        return None
    from .runs import load_run, policy_dir

    run_dir = policy_dir(cfg.policy)
    if not run_dir.is_dir():
        raise ValueError(f"policy={cfg.policy}: not rule, {', '.join(PLANNERS)}, pretrained nor a training run "
                         "directory")
    run = load_run(run_dir, key="policy")
    others = sorted(n for n in set(agent_counts) if not run.algo.serves(n))
    if others:
        raise ValueError(f"policy={cfg.policy} is a {run.cfg.algo.name} network for {run.cfg.env.num_agents} "
                         f"agents; it cannot play {', '.join(map(str, others))} agents "
                         f"(pass agents=[{run.cfg.env.num_agents}])")
    if cfg.shield is not None and run.algo.action_mode != "factored":
        raise ValueError(f"shield={cfg.shield} orders each agent's own moves by its Q-values: it needs a per-agent "
                         f"policy (iql, vdn, qmix); policy={cfg.policy} is algo={run.cfg.algo.name}")
    return run


def make_protocol_env(instances, cfg, max_steps: int, collisions: str, run=None) -> MAPFEnv:
    """A batched env that plays ``instances`` in order (padded to one size), with the run's settings if any."""
    n = instances[0].num_agents
    batch = min(cfg.batch, len(instances))
    if run is not None and run.algo.action_mode == "joint":  # tied to its map size: each map walled in, as trained
        instances = [walled(i, run.cfg.env.height, run.cfg.env.width) for i in instances]
    source = InstancePool(instances, sequential=True, pad=True)
    device = torch.device(cfg.device)
    if run is None:  # rule and planners: joint where 5ⁿ is small enough for the joint rule (and unshielded)
        mode = "joint" if n <= LOOP_BREAK_MAX_AGENTS and cfg.shield is None else "factored"
        return MAPFEnv(source=source, batch_size=(batch,), max_steps=max_steps, collisions=collisions,
                       action_mode=mode, observation="seed" if mode == "joint" else "distance", device=device, seed=0)
    c = run.cfg
    return MAPFEnv(source=source, batch_size=(batch,), max_steps=max_steps, collisions=collisions,
                   action_mode=run.algo.action_mode, observation=c.observation.name, fov_radius=c.env.fov_radius,
                   action_mask=c.env.action_mask, heuristic=c.heuristic.name, gamma=c.gamma, device=device, seed=0,
                   max_joint_actions=5**8)


# --------------------------------------------------------------------------- the protocol


def play(cfg, instances, max_steps: int, collisions: str, run=None) -> list[dict]:
    """POGEMA metrics of the policy on every instance (one agent count), in order."""
    env = make_protocol_env(instances, cfg, max_steps, collisions, run)
    n, B = env.num_agents, env.batch_size[0]
    if cfg.policy in PLANNERS:
        planned = plans(instances, cfg.policy, cfg, max_steps)
    else:
        policy = run.make_actor(env) if run is not None else ShortestPathPolicy(env, joint=not env.factored)
    rows = []
    env.set_seed(0)
    for start in _bar(range(0, len(instances), B), cfg, math.ceil(len(instances) / B), f"{n} agents"):
        chunk = instances[start: start + B]
        if cfg.policy in PLANNERS:
            acts = plan_actions(planned[start: start + B], n)
            acts = torch.cat([acts, acts[-1:].expand(B - len(chunk), *acts.shape[1:])]) if len(chunk) < B else acts
            policy = PlanPolicy(acts.to(env.device), env.factored)
        rollout, final = greedy_rollout(policy, env, loop_break=cfg.loop_break and n <= LOOP_BREAK_MAX_AGENTS,
                                        keep_steps=False, loop_escape=cfg.loop_escape, shield=cfg.shield)
        first = rollout[:, 0]
        for b, inst in enumerate(env.source.instances[start: start + B]):
            # The pool hands instances out in order (walled in for a joint run): check that this element holds its own.
            if not np.array_equal(first["positions"][b].cpu().numpy(), inst.starts):
                raise RuntimeError(f"batch element {b} does not hold instance {start + b}")
        m = {k: v.cpu() for k, v in pogema_metrics(final).items()}
        rows += [{"map_name": inst.map_name, "seed": inst.seed, "num_agents": n,
                  **{k: (float(m[k][b]) if k in ("CSR", "ISR") else int(m[k][b])) for k in METRICS},
                  "ep_length": int(m["ep_length"][b])} for b, inst in enumerate(chunk)]
    return rows


def add_references(rows: list[dict], instances, cfg, max_steps: int) -> None:
    """Each row's reference SoC and algorithm, and its SoC over the reference where both solved."""
    for row, plan in zip(rows, reference_plans(instances, cfg, max_steps)):
        solved = plan is not None and plan.solved
        # POGEMA's cost of an agent is at least 1, even one that starts on its goal.
        ref = int(sum(max(c, 1) for c in path_costs(plan.paths))) if solved else None
        row["ref_SoC"], row["ref_algorithm"] = ref, plan.algorithm if solved else None
        row["ref_optimal"] = solved and plan.optimal
        row["SoC_over_ref"] = row["SoC"] / ref if solved and row["CSR"] == 1.0 else None


def mean_ci(values) -> tuple[float, float]:
    """Mean and the half-width of its 95 % normal interval (0 for one value); NaN for none."""
    xs = np.asarray([v for v in values if v is not None], dtype=float)
    if not len(xs):
        return math.nan, math.nan
    half = 1.96 * xs.std(ddof=1) / math.sqrt(len(xs)) if len(xs) > 1 else 0.0
    return float(xs.mean()), float(half)


def summarize(rows: list[dict]) -> list[dict]:
    """Per agent count: instances, and mean ± 95 % interval of CSR, ISR, SoC, makespan and SoC over the reference."""
    out = []
    for n in sorted({r["num_agents"] for r in rows}):
        part = [r for r in rows if r["num_agents"] == n]
        entry = {"num_agents": n, "instances": len(part)}
        for k in (*METRICS, "SoC_over_ref"):
            entry[k], entry[f"{k}_ci95"] = mean_ci([r.get(k) for r in part])
        out.append(entry)
    return out


def published_summary(set_name: str, rows: list[dict]) -> dict[str, list[dict]]:
    """Each published algorithm's mean metrics on exactly the instances of ``rows`` (those it reports).

    Its SoC/ref uses the same reference plans as ``rows``; records without a seed (EPH on warehouse)
    match every seed of their map and agent count, and get no SoC/ref.
    """
    refs = {(r["map_name"], r["num_agents"], r["seed"]): r.get("ref_SoC") for r in rows}
    maps = {key[:2] for key in refs}
    out = {}
    for algorithm, records in published_results(set_name).items():
        mine = []
        for r in records:
            key = (r["map_name"], r["num_agents"], r["seed"])
            if key in refs or (r["seed"] is None and key[:2] in maps):
                ref = refs.get(key)
                mine.append({**r, "SoC_over_ref": r["SoC"] / ref if ref and r["CSR"] == 1.0 else None})
        if mine:
            out[algorithm] = summarize(mine)
    return out


def _fmt(mean: float, half: float | None = None, digits: int = 3) -> str:
    if mean is None or math.isnan(mean):
        return "–"
    return f"{mean:.{digits}f}" + (f" ± {half:.{digits}f}" if half else "")


def markdown(name: str, label: str, summary: list[dict], published: dict) -> str:
    """The results table: this policy (bold) with intervals, then each published algorithm's means."""
    lines = [f"POGEMA protocol on `{name}`: {label}. Mean ± 95 % interval over instances; SoC/ref over the "
             "instances each algorithm solved, against the same reference plans.", "",
             "| algorithm | agents | instances | CSR | ISR | SoC | makespan | SoC/ref |",
             "|---|---|---|---|---|---|---|---|"]
    for s in summary:
        lines.append(f"| **{label}** | {s['num_agents']} | {s['instances']} | " + " | ".join(
            _fmt(s[k], s[f"{k}_ci95"], 1 if k in ("SoC", "makespan") else 3)
            for k in (*METRICS, "SoC_over_ref")) + " |")
    for algorithm, rows in sorted(published.items()):
        for s in rows:
            lines.append(f"| {algorithm} | {s['num_agents']} | {s['instances']} | " + " | ".join(
                _fmt(s[k], None, 1 if k in ("SoC", "makespan") else 3) for k in (*METRICS, "SoC_over_ref")) + " |")
    return "\n".join(lines) + "\n"


def csv_text(label: str, summary: list[dict], published: dict) -> str:
    """The table of :func:`markdown` as CSV, with the interval columns (empty where not known)."""
    head = ["num_agents", "instances"] + [c for k in (*METRICS, "SoC_over_ref") for c in (k, f"{k}_ci95")]

    def cell(value) -> str:
        return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:g}"

    lines = [",".join(["algorithm", *head])]
    for algorithm, rows in [(label, summary), *sorted(published.items())]:
        lines += [",".join([f'"{algorithm}"', *(cell(s.get(c)) for c in head)]) for s in rows]
    return "\n".join(lines) + "\n"


def save_plot(metric: str, label: str, summary: list[dict], published: dict, path: Path, title: str) -> None:
    """``metric`` against the agent count (log axis): one thin line per published algorithm, this policy bold."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2, 3.4))
    ax = fig.subplots()
    for algorithm, rows in sorted(published.items()):
        ax.plot([s["num_agents"] for s in rows], [s[metric] for s in rows], marker=".", lw=1, alpha=0.8,
                label=algorithm)
    ax.plot([s["num_agents"] for s in summary], [s[metric] for s in summary], marker="o", lw=2.5, color="black",
            label=label)
    ax.set_xscale("log")
    ns = sorted({s["num_agents"] for s in summary})
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.minorticks_off()
    ax.set(xlabel="agents", ylabel=metric, title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    save_figure(fig, path)


def run_benchmark(cfg: DictConfig, out_dir: Path) -> dict:
    """The protocol of the module docstring; returns what ``benchmark.json`` holds."""
    validate(cfg, BenchmarkConfig)
    name, instances, max_steps, collisions, is_set = suite_instances(cfg)
    counts = sorted({i.num_agents for i in instances})
    agents = list(cfg.agents) if cfg.agents is not None else counts
    missing = sorted(set(agents) - set(counts))
    if missing:
        raise ValueError(f"suite={cfg.suite} has no {', '.join(map(str, missing))}-agent instances; "
                         f"its agent counts are {', '.join(map(str, counts))}")
    run = check_policy(cfg, agents)
    start = time.perf_counter()
    rows = []
    for n in agents:
        part = [i for i in instances if i.num_agents == n]
        played = play(cfg, part, max_steps, collisions, run)
        add_references(played, part, cfg, max_steps)
        rows += played
    wall = time.perf_counter() - start
    summary = summarize(rows)
    published = published_summary(name, rows) if is_set else {}
    label = {"rule": "rule", "cbs": "cbs (pymapf)", "lacam": "lacam (pymapf)",
             "lacam_star": "lacam_star (LaCAM3 port)"}.get(cfg.policy) or \
        f"{run.cfg.algo.name} {Path(cfg.policy).name}"  # "iql pretrained" for the shipped model
    label += " + loop_break" if cfg.loop_break else ""
    label += f" + {cfg.shield} shield" if cfg.shield else ""
    result = {**provenance(), "suite": name, "policy": cfg.policy, "label": label, "max_steps": max_steps,
              "collisions": collisions,
              "config": OmegaConf.to_container(cfg), "wall_s": wall, "summary": summary,
              "published": published, "rows": rows}
    write_text_atomic(out_dir / "benchmark.json", json.dumps(json_safe(result), indent=1))
    write_text_atomic(out_dir / "benchmark.md", markdown(name, label, summary, published))
    write_text_atomic(out_dir / "benchmark.csv", csv_text(label, summary, published))
    save_plot("CSR", label, summary, published, out_dir / "csr_vs_agents.png", name)
    save_plot("SoC", label, summary, published, out_dir / "soc_vs_agents.png", name)
    for s in summary:
        print(f"{name} {s['num_agents']} agents ({s['instances']} instances): CSR {_fmt(s['CSR'], s['CSR_ci95'])} | "
              f"ISR {_fmt(s['ISR'])} | SoC {_fmt(s['SoC'], None, 1)} | SoC/ref {_fmt(s['SoC_over_ref'])}")
    print(f"{label}: {len(rows)} instances in {wall:.1f} s -> {out_dir}")
    return result


def precheck(cfg: DictConfig) -> None:
    """Before Hydra makes a run dir: every value in range, and the suite and the policy name something."""
    validate(cfg, BenchmarkConfig)
    for key in ("suite", "policy"):
        if OmegaConf.is_missing(cfg, key) or not str(cfg[key]).strip():
            raise ValueError(f"{key}=<…> is required: suite=<{'|'.join(POGEMA_SETS)}|file> "
                             f"policy=<run dir|pretrained|rule|{'|'.join(PLANNERS)}>")
    check_suite(cfg)
    check_policy(cfg, list(cfg.agents) if cfg.agents is not None else [])


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="benchmark")
@clean_errors
def _main(cfg: DictConfig) -> None:
    run_benchmark(cfg, Path(HydraConfig.get().runtime.output_dir))


def main() -> None:
    hydra_main_with_clean_errors(_main, "benchmark", precheck=precheck)


if __name__ == "__main__":
    main()
