"""``python -m mapf_torchrl.train [overrides]``: centralized DQN on MAPF (Hydra entry point).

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
from torchrl.data.postprocs import MultiStep
from torchrl.envs import Compose, RewardScaling, RewardSum, TransformedEnv

from . import builders as B
from .checkpoint import REPLAY_DIR, load_checkpoint, rng_state, save_checkpoint, set_rng_state
from .config import TrainConfig
from .cli import CONFIG_DIR, clean_errors, hydra_main_with_clean_errors, run_dir_of
from .evaluation import OptimumCache, evaluate
from .plots import save_learning_curve
from .render import render_rollout_gif
from .utils import write_text_atomic


def validate(cfg) -> None:
    """Reject settings that cannot run, with one message each."""
    if cfg.total_frames <= 0:
        raise ValueError(f"total_frames must be > 0, got {cfg.total_frames}")
    if cfg.frames_per_batch <= 0 or cfg.frames_per_batch % cfg.env.num_envs:
        raise ValueError(
            f"frames_per_batch={cfg.frames_per_batch} must be a positive multiple of env.num_envs={cfg.env.num_envs}"
        )
    if cfg.n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {cfg.n_steps}")
    if cfg.updates_per_batch < 0:
        raise ValueError(f"updates_per_batch must be >= 0, got {cfg.updates_per_batch}")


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
    """Train, evaluate and write the run's files into ``run_dir``; returns the final metrics."""
    validate(cfg)
    device = B.resolve_device(cfg.device)
    ckpt = load_checkpoint(cfg.resume) if cfg.resume else None
    torch.set_num_threads(cfg.threads)
    random.seed(cfg.seed), np.random.seed(cfg.seed), torch.manual_seed(cfg.seed)

    env = B.make_env(cfg, device=device)
    actor = B.make_actor(cfg, env)
    explore = B.make_exploration(cfg, env)
    policy = B.make_policy(actor, explore)
    loss = B.make_loss(cfg, actor)
    target = B.make_target_updater(cfg, loss)
    optim = torch.optim.Adam(loss.parameters(), lr=cfg.lr)
    replay = B.make_replay(cfg, device)
    eval_env = B.make_env(cfg, num_envs=cfg.eval_episodes, seed=cfg.env.eval_seed, device=device)
    optimum = OptimumCache(cfg.cbs_time_limit)
    counters = {"frames": 0, "updates": 0, "episodes": 0, "wall_time_s": 0.0}
    curve: list[dict] = []
    if ckpt is not None:
        actor.load_state_dict(ckpt["actor"]), loss.load_state_dict(ckpt["loss"])
        optim.load_state_dict(ckpt["optim"]), explore.load_state_dict(ckpt["exploration"])
        counters, curve = ckpt["counters"], ckpt["curve"]
        set_rng_state(ckpt["rng"], env._rng)
        if (run_dir / REPLAY_DIR).is_dir():
            replay.loads(run_dir / REPLAY_DIR)
    total = -(-cfg.total_frames // cfg.frames_per_batch) * cfg.frames_per_batch
    logger = B.make_logger(cfg, run_dir)
    if ckpt is not None and cfg.logger.name == "csv":
        truncate_csv_logs(run_dir, counters["frames"])

    def checkpoint():
        payload = {
            "actor": actor.state_dict(), "loss": loss.state_dict(), "optim": optim.state_dict(),
            "exploration": explore.state_dict(), "counters": dict(counters), "curve": curve,
            "rng": rng_state(env._rng), "config": OmegaConf.to_container(cfg, resolve=True),
        }
        save_checkpoint(run_dir, payload, replay if cfg.replay.save else None)

    def run_eval():
        metrics, rollout = evaluate(actor, eval_env, cfg.eval_episodes, optimum)
        point = {"frames": counters["frames"], "wall_time_s": counters["wall_time_s"]}
        point.update({k: v for k, v in metrics.items() if k != "soc_ratios"})
        curve.append(point)
        for k in ("success_rate", "soc_ratio", "sum_of_costs", "makespan", "collisions_per_episode", "isr"):
            logger.log_scalar(f"eval/{k}", metrics[k], step=counters["frames"])
        return metrics, rollout

    collector = B.make_collector(
        cfg, lambda: TransformedEnv(env, Compose(RewardSum(), RewardScaling(0.0, cfg.reward_scale))), policy, total - counters["frames"], device
    )
    multistep = MultiStep(cfg.gamma, cfg.n_steps) if cfg.n_steps > 1 else None
    replay_keys = B.REPLAY_KEYS + (("steps_to_next_obs",) if multistep is not None else ())
    stop = StopFlag()
    bar = progress_bar(cfg, total, counters["frames"])
    start, last_eval, last_ckpt = time.perf_counter() - counters["wall_time_s"], counters["frames"], counters["frames"]
    metrics = None
    try:
        for batch in collector:
            t0 = time.perf_counter()
            frames, ended = batch.numel(), batch["next", "done"].squeeze(-1)
            counters["frames"] += frames
            counters["episodes"] += int(ended.sum())
            if multistep is not None:
                stats = batch.select(("next", "episode_reward"), ("next", "terminated"))
                batch = multistep(batch)
            else:
                stats = batch
            replay.extend(batch.select(*replay_keys).reshape(-1))
            explore.step(frames, episodes=int(ended.sum()))
            losses = []
            if counters["frames"] >= cfg.init_random_frames:
                for _ in range(cfg.updates_per_batch):
                    sample = replay.sample().to(device)
                    loss_td = loss(sample)
                    optim.zero_grad(set_to_none=True)
                    loss_td["loss"].backward()
                    if cfg.max_grad_norm:
                        torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.max_grad_norm)
                    optim.step()
                    target.step()
                    if cfg.replay.name == "prioritized":
                        replay.update_tensordict_priority(sample)
                    losses.append(loss_td["loss"].detach())
                    counters["updates"] += 1
            collector.update_policy_weights_()
            counters["wall_time_s"] = time.perf_counter() - start
            step = counters["frames"]
            if losses:
                logger.log_scalar("train/loss", float(torch.stack(losses).mean()), step=step)
            logger.log_scalar("train/epsilon", float(explore.eps), step=step)
            if bool(ended.any()):
                logger.log_scalar("train/return", float(stats["next", "episode_reward"][ended].mean()), step=step)
                logger.log_scalar("train/success_rate", float(stats["next", "terminated"].squeeze(-1)[ended].float().mean()), step=step)
            fps = step / max(counters["wall_time_s"], 1e-9)
            logger.log_scalar("time/frames_per_s", fps, step=step)
            logger.log_scalar("time/wall_s", counters["wall_time_s"], step=step)
            logger.log_scalar("time/update_s", time.perf_counter() - t0, step=step)
            if step - last_eval >= cfg.eval_interval or step >= total:
                metrics, _ = run_eval()
                last_eval = step
            if bar is not None:
                bar.update(frames)
                bar.set_postfix(eps=f"{float(explore.eps):.2f}", success=f"{curve[-1]['success_rate']:.2f}" if curve else "-", fps=f"{fps:,.0f}")
            solved = curve and curve[-1]["frames"] == step and curve[-1]["success_rate"] == 1.0 and curve[-1]["soc_ratio"] <= cfg.stop_soc_ratio
            if stop.signal or step - last_ckpt >= cfg.checkpoint_interval or (cfg.stop_on_success and solved):
                checkpoint()
                last_ckpt = step
            out_of_time = cfg.time_limit_s is not None and counters["wall_time_s"] >= cfg.time_limit_s
            if stop.signal or (cfg.stop_on_success and solved) or out_of_time:
                break
    finally:
        stop.restore()
        collector.shutdown()
        if bar is not None:
            bar.close()
    if stop.signal:
        print(f"{stop.signal}: checkpoint written at {counters['frames']} frames; continue with resume={run_dir}", file=sys.stderr)
        return {"interrupted": stop.signal, **counters}
    if metrics is None or curve[-1]["frames"] != counters["frames"]:
        metrics, _ = run_eval()
    checkpoint()
    _, rollout = evaluate(actor, B.make_env(cfg, num_envs=1, seed=cfg.env.eval_seed, device=device), 1, optimum)
    return finish(cfg, run_dir, metrics, counters, curve, rollout, eval_env)


def finish(cfg, run_dir: Path, metrics: dict, counters: dict, curve: list, rollout, env) -> dict:
    """Write eval.json, learning_curve.png and rollout.gif; print the one-line summary."""
    result = {**metrics, "frames": counters["frames"], "updates": counters["updates"],
              "episodes": counters["episodes"], "wall_time_s": counters["wall_time_s"],
              "env": cfg.env.kind, "num_agents": cfg.env.num_agents, "heuristic": cfg.heuristic.name,
              "model": cfg.model.name, "seed": cfg.seed, "curve": curve}
    write_text_atomic(run_dir / "eval.json", json.dumps(result, indent=2, default=float))
    save_learning_curve(curve, run_dir / "learning_curve.png", title=f"{cfg.env.kind} n={cfg.env.num_agents} heuristic={cfg.heuristic.name}")
    if cfg.gif:
        render_rollout_gif(rollout, env, run_dir / "rollout.gif")
    print(
        f"done: {counters['frames']} frames in {counters['wall_time_s']:.1f}s | success {metrics['success_rate']:.2f} "
        f"| SOC {metrics['sum_of_costs']:.1f} (optimal {metrics['optimal_sum_of_costs']:.1f}, ratio {metrics['soc_ratio']:.3f}) "
        f"| makespan {metrics['makespan']:.1f} | collisions/ep {metrics['collisions_per_episode']:.2f} | {run_dir}"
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
    run_dir = run_dir_of(cfg)
    if not cfg.resume:
        write_text_atomic(run_dir / "config.yaml", OmegaConf.to_yaml(cfg))
    train(cfg, run_dir)


def main() -> None:
    hydra_main_with_clean_errors(_main, "config")


if __name__ == "__main__":
    main()
