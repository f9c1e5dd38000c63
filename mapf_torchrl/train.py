"""``python -m mapf_torchrl.train [overrides]``: DQN on MAPF, centralized or per agent (``algo=``; Hydra entry point).

The loop follows TorchRL's ``sota-implementations/dqn``: collect, extend the
buffer, step ε, a few optimizer updates (each followed by a target-updater
step), log, ``update_policy_weights_()``, evaluate greedily now and then.
"""

from __future__ import annotations

import json
import random
import signal
import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from . import builders as B
from .algorithms import get_algo
from .checkpoint import (REPLAY_DIR, episode_state, load_checkpoint, rng_state, save_checkpoint, set_episode_state,
                         set_rng_state)
from .config import TrainConfig, validate
from .demos import load_demos
from .pretrain import PRETRAINERS, bc_accuracy
from .cli import CONFIG_DIR, clean_errors, hydra_main_with_clean_errors, run_dir_of
from .evaluation import OptimumCache, evaluate
from .plots import save_learning_curve
from .reporting import reference_note, scalar_metrics
from .render import render_rollout_gif
from .runs import init_from
from .utils import json_safe, write_text_atomic


class StopFlag:
    """SIGINT/SIGTERM set a flag; the loop checkpoints at the end of the batch and exits cleanly."""

    def __init__(self):
        self.signal = None
        self._old = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum, frame):
        self.signal = signal.Signals(signum).name

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)


def train(cfg, run_dir: Path) -> dict:
    """Train, evaluate and write the run's files into ``run_dir``; returns the final metrics.

    Raises:
        ValueError: a value out of its declared range or ``model.ensemble`` above 1 (:func:`check_trainable`), a
            ``resume`` whose ``total_frames`` is below the frames it has done, or an ``init`` that is no run or
            whose network does not fit (:func:`~mapf_torchrl.runs.init_from`); nothing is written then.
    """
    check_trainable(cfg)
    device = B.resolve_device(cfg.device)
    ckpt = load_checkpoint(cfg.resume) if cfg.resume else None
    total = whole_batches(cfg)
    if ckpt is not None and "optim" not in ckpt:
        raise ValueError(f"resume={cfg.resume}: an exported model (actor weights only, runs.export_run) is not a "
                         "run to continue; evaluate or benchmark it with policy=<dir>")
    if ckpt is not None:
        check_resume_total(cfg, total, ckpt["counters"]["frames"])
    torch.set_num_threads(cfg.threads)
    random.seed(cfg.seed), np.random.seed(cfg.seed), torch.manual_seed(cfg.seed)
    env = B.make_env(cfg, device=device)
    eval_env = B.make_env(cfg, num_envs=cfg.eval_episodes, seed=cfg.env.eval_seed, device=device, split="eval")
    learner, optimum = get_algo(cfg).build(env), OptimumCache(cfg.cbs_time_limit, cfg.reference_fallback)
    learner.compile(B.compile_mode(cfg), cfg.compile.cudagraphs)
    counters = {"frames": 0, "updates": 0, "train_episodes": 0, "wall_time_s": 0.0, "eval_s": 0.0}
    curve: list[dict] = []
    if ckpt is not None:
        learner.load_state_dict(ckpt)
        counters, curve = ckpt["counters"], ckpt["curve"]
        if (run_dir / REPLAY_DIR).is_dir():
            learner.replay.loads(run_dir / REPLAY_DIR)
        if cfg.logger.name == "csv":
            truncate_csv_logs(run_dir, counters["frames"])
    else:
        if cfg.init is not None:
            init_from(learner, cfg.init)
        write_text_atomic(run_dir / "config.yaml", OmegaConf.to_yaml(cfg))  # what resume= reads back
    logger = B.make_logger(cfg, run_dir, resumed_at=counters["frames"] if ckpt is not None else None)
    B.set_curriculum(cfg, env, counters["frames"])  # before the collector's first reset draws instances
    demos = holdout = None
    if cfg.demos.path is not None:
        demos, holdout, manifest = load_demos(cfg.demos.path, cfg, cfg.demos.holdout)
        stored = {tuple(k) if isinstance(k, list) else k for k in manifest["keys"]}  # JSON lists back to keys
        missing = [k for k in learner.replay_keys if k not in stored]
        if cfg.demos.ratio > 0 and missing:
            raise ValueError(f"demos.path={cfg.demos.path} lacks {missing}, which algo={cfg.algo.name}'s loss reads: "
                             "make the demonstrations with the run's algo")
        learner.demos, learner.demo_ratio = demos, demo_ratio(cfg, counters["frames"])
    if ckpt is None and PRETRAINERS[cfg.pretrain.name] is not None:
        stats = PRETRAINERS[cfg.pretrain.name](cfg, learner, demos, holdout, logger)
        counters.update(pretrain_steps=stats["steps"], pretrain_s=stats["seconds"], demo_transitions=len(demos),
                        wall_time_s=stats["seconds"])
        cut = f" (pretrain.time_limit_s={cfg.pretrain.time_limit_s:g})" if stats["steps"] < cfg.pretrain.steps else ""
        print(f"pretrain={cfg.pretrain.name}: {stats['steps']} steps{cut} on {len(demos):,} demonstrations in "
              f"{stats['seconds']:.0f} s | accuracy {stats.get('accuracy', float('nan')):.3f}, held out "
              f"{stats.get('holdout_accuracy', float('nan')):.3f}", file=sys.stderr)

    def checkpoint(episodes):
        save_checkpoint(run_dir, {**learner.state_dict(), "counters": dict(counters), "curve": curve,
                                  "rng": rng_state(env._rng), "config": OmegaConf.to_container(cfg, resolve=True),
                                  "episodes": episodes},
                        learner.replay if cfg.replay.save else None)

    def run_eval():
        # The same held-out instances every time (reseeded), so the curve compares like with like.
        tick = time.perf_counter()
        metrics, _ = evaluate(learner.actor, eval_env, cfg.eval_episodes, optimum, seed=cfg.env.eval_seed,
                              loop_break=cfg.loop_break, keep_rollout=False,
                              loop_escape=cfg.loop_escape)
        # eval_s: the wall time the evaluations took (inside wall_time_s; logged, in eval.json)
        counters["eval_s"] = counters.get("eval_s", 0.0) + time.perf_counter() - tick
        curve.append({"frames": counters["frames"], "wall_time_s": counters["wall_time_s"],
                      **scalar_metrics(metrics)})
        logger.log_scalar("time/eval_s", counters["eval_s"], step=counters["frames"])
        for k in ("success_rate", "soc_ratio", "sum_of_costs", "makespan", "collisions_per_episode", "isr"):
            logger.log_scalar(f"eval/{k}", metrics[k], step=counters["frames"])
        if holdout is not None:  # how often the greedy actions are the planner's, on demonstrations held out
            logger.log_scalar("eval/demo_accuracy", bc_accuracy(learner.actor, holdout), step=counters["frames"])
        return metrics

    if counters.get("pretrain_steps") and not curve:
        run_eval()  # the cloned policy, before any RL: the curve's first point
    train_env = lambda: B.make_train_env(cfg, env)  # noqa: E731
    # TorchRL reads a total <= 0 as "no end": a run with nothing left to collect builds no collector.
    remaining = total - counters["frames"]
    collector = B.make_collector(cfg, train_env, learner.policy, remaining,
                                 device, done_frames=counters["frames"]) if remaining > 0 else ()
    if ckpt is not None:  # after the collector's first reset, which draws from the env's RNG
        set_rng_state(ckpt["rng"], env._rng)
        set_episode_state(ckpt.get("episodes"), collector, env)
    stop, bar = StopFlag(), progress_bar(cfg, total, counters["frames"])
    start, last_eval, last_ckpt = time.perf_counter() - counters["wall_time_s"], counters["frames"], counters["frames"]
    metrics = None
    try:
        for batch in collector:
            ended = batch["next", "done"].squeeze(-1)
            counters["frames"] += batch.numel()
            counters["train_episodes"] += int(ended.sum())
            log_batch(logger, batch, ended, counters["frames"])
            learner.extend(batch)
            learner.explore.step(batch.numel(), episodes=int(ended.sum()))
            B.set_curriculum(cfg, env, counters["frames"])
            if counters["frames"] >= cfg.init_random_frames and cfg.updates_per_batch:
                losses = torch.stack([learner.update() for _ in range(cfg.updates_per_batch)])
                counters["updates"] += cfg.updates_per_batch
                logger.log_scalar("train/loss", float(losses.mean()), step=counters["frames"])
                for k, v in learner.terms.items():  # DQfD's TD, margin and L2 terms (of the last update)
                    logger.log_scalar(f"train/{k}", float(v), step=counters["frames"])
            learner.demo_ratio = demo_ratio(cfg, counters["frames"])
            collector.update_policy_weights_()
            counters["wall_time_s"] = time.perf_counter() - start
            step, eps = counters["frames"], float(learner.explore.eps)
            logger.log_scalar("train/epsilon", eps, step=step)
            logger.log_scalar("time/frames_per_s", step / counters["wall_time_s"], step=step)
            logger.log_scalar("time/wall_s", counters["wall_time_s"], step=step)
            periodic = cfg.eval_interval is not None and step - last_eval >= cfg.eval_interval
            if periodic or step >= total:
                metrics, last_eval = run_eval(), step
            if bar is not None:
                bar.update(batch.numel())
                bar.set_postfix(eps=f"{eps:.2f}", success=f"{curve[-1]['success_rate']:.2f}" if curve else "-",
                                fps=f"{step / counters['wall_time_s']:,.0f}")
            solved = cfg.stop_on_success and last_eval == step and is_solved(curve[-1], cfg)
            out_of_time = cfg.time_limit_s is not None and counters["wall_time_s"] >= cfg.time_limit_s
            periodic = cfg.checkpoint_interval is not None and step - last_ckpt >= cfg.checkpoint_interval
            if stop.signal or solved or periodic:
                checkpoint(episode_state(collector, env))
                last_ckpt = step
            if stop.signal or solved or out_of_time:
                break
    finally:
        stop.restore()
        # shutdown() drops the collector's carry; a run with nothing to collect keeps its checkpoint's.
        in_flight = episode_state(collector, env) if remaining > 0 else (ckpt or {}).get("episodes")
        if remaining > 0:
            collector.shutdown()
        if bar is not None:
            bar.close()
    if stop.signal:
        print(f"{stop.signal}: checkpoint written at {counters['frames']} frames; "
              f"continue with resume={run_dir}", file=sys.stderr)
        return {"interrupted": stop.signal, **counters}
    if last_eval != counters["frames"] or metrics is None:
        metrics = run_eval()
    checkpoint(in_flight)
    gif_env = B.make_env(cfg, num_envs=1, seed=cfg.env.eval_seed, device=device, split="eval")
    _, rollout = evaluate(learner.actor, gif_env, 1, optimum, loop_break=cfg.loop_break,
                          loop_escape=cfg.loop_escape)
    return finish(cfg, run_dir, metrics, counters, curve, rollout, gif_env)


def check_trainable(cfg) -> None:
    """:func:`~mapf_torchrl.config.validate`, and no ``model.ensemble`` (a run's config may play one, not train it).

    Raises:
        ValueError: the first problem, in one line.
    """
    validate(cfg, TrainConfig)
    if cfg.model.ensemble > 1:
        raise ValueError(f"model.ensemble={cfg.model.ensemble}: an ensemble is made of runs trained one by one "
                         "(benchmarks/average_model.py --ensemble), not trained")


def demo_ratio(cfg, frames: int) -> float:
    """DQfD's share of demonstrations in a batch after ``frames``: ``demos.ratio``, decaying linearly to
    ``demos.ratio_final`` over ``demos.decay_frames``."""
    d = cfg.demos
    if d.ratio_final is None or d.decay_frames == 0:
        return d.ratio if d.ratio_final is None or frames < d.decay_frames else d.ratio_final
    return d.ratio + min(1.0, frames / d.decay_frames) * (d.ratio_final - d.ratio)


def whole_batches(cfg) -> int:
    """``total_frames`` rounded up to whole batches: the frames a run collects in all."""
    return -(-cfg.total_frames // cfg.frames_per_batch) * cfg.frames_per_batch


def check_resume_total(cfg, total: int, done: int) -> None:
    """A resumed run must not be asked for fewer frames than it has done (equal: it ends at once)."""
    if total < done:
        raise ValueError(f"total_frames={cfg.total_frames}: resume={cfg.resume} has already done {done} frames; "
                         f"give total_frames={done} or more (equal ends at once, more continues)")


def is_solved(point: dict, cfg) -> bool:
    """Greedy success of at least ``stop_success_rate``, at SOC within ``stop_soc_ratio`` × optimal."""
    return point["success_rate"] >= cfg.stop_success_rate and point["soc_ratio"] <= cfg.stop_soc_ratio


def log_batch(logger, batch, ended, step: int) -> None:
    """Training return and success of the episodes that ended in this batch (raw, unscaled reward)."""
    if bool(ended.any()):
        logger.log_scalar("train/return", float(batch["next", "episode_reward"][ended].mean()), step=step)
        logger.log_scalar("train/success_rate", float(batch["next", "terminated"][ended].float().mean()), step=step)


def finish(cfg, run_dir: Path, metrics: dict, counters: dict, curve: list, rollout, env) -> dict:
    """Write eval.json, learning_curve.png and rollout.gif; print the one-line summary."""
    result = {**scalar_metrics(metrics), **counters,
              "algo": cfg.algo.name, "env": cfg.env.kind, "num_agents": cfg.env.num_agents,
              "heuristic": cfg.heuristic.name,
              "model": cfg.model.name, "seed": cfg.seed, "curve": curve}
    write_text_atomic(run_dir / "eval.json", json.dumps(json_safe(result), indent=2))
    save_learning_curve(curve, run_dir / "learning_curve.png",
                        title=f"{cfg.algo.name} {cfg.env.kind} n={cfg.env.num_agents} heuristic={cfg.heuristic.name}")
    if cfg.gif:
        render_rollout_gif(rollout, env, run_dir / "rollout.gif")
    print(
        f"done: {counters['frames']} frames in {counters['wall_time_s']:.1f}s | success {metrics['success_rate']:.2f} "
        f"| SOC {metrics['sum_of_costs']:.1f} (optimal {metrics['optimal_sum_of_costs']:.1f}, "
        f"ratio {metrics['soc_ratio']:.3f}) | makespan {metrics['makespan']:.1f} "
        f"| collisions/ep {metrics['collisions_per_episode']:.2f}{reference_note(metrics)} | {run_dir}"
    )
    return result


def progress_bar(cfg, total: int, initial: int):
    if not cfg.progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="frames", unit_scale=True, dynamic_ncols=True, file=sys.stderr)


def truncate_csv_logs(run_dir: Path, frames: int) -> None:
    """Drop CSV metric rows logged after the checkpoint, so a resumed run appends without duplicates."""
    for path in (run_dir / "logs").rglob("*.csv"):
        rows = [r for r in path.read_text().splitlines() if r and int(float(r.split(",")[0])) <= frames]
        write_text_atomic(path, "".join(r + "\n" for r in rows))


def resumed_config(cfg: DictConfig) -> DictConfig:
    """The resumed run's own config (its ``config.yaml``); ``total_frames`` may be raised on the command line."""
    saved = Path(cfg.resume) / "config.yaml"
    if not saved.is_file():
        raise ValueError(f"resume={cfg.resume}: no run directory with a config.yaml there")
    merged = OmegaConf.merge(OmegaConf.structured(TrainConfig), OmegaConf.load(saved))
    merged.resume = cfg.resume
    if any(o.startswith("total_frames=") for o in HydraConfig.get().overrides.task):
        merged.total_frames = cfg.total_frames
    return merged


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="config")
@clean_errors
def _main(cfg: DictConfig) -> None:
    if cfg.resume:
        cfg = resumed_config(cfg)
    result = train(cfg, run_dir_of(cfg))
    if "interrupted" in result:
        raise SystemExit(0)  # a signal ends the whole sweep, not only this job of it


def main() -> None:
    hydra_main_with_clean_errors(_main, "config", precheck=check_trainable)


if __name__ == "__main__":
    main()
