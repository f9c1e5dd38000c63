"""``python -m mapf_torchrl.evaluate run_dir=<dir>|policy=pretrained [episodes=N] [env=<option>] [seed=S] …``.

Reloads a run's checkpoint (``torch.load(..., weights_only=True)``), or with ``policy=pretrained`` the
per-agent model shipped in the package, runs the greedy policy on ``episodes`` held-out episodes, each
compared with its CBS optimum, and writes ``eval.json`` (with per-density and per-optimal-makespan tables),
``breakdown.md``, ``rollout.gif`` and ``soc_ratio_hist.png`` into ``<run_dir>/evaluate/<timestamp>/``
(``outputs/evaluate/pretrained/<timestamp>/`` for the shipped model). Random instances come from the ``eval``
part of their stream, never seen in training; ``seed=`` picks another stream of it,
``env=`` another env option (same agent count), ``density=`` another obstacle density;
``loop_break=true`` plays the greedy policy that never re-enters a visited joint configuration
(:class:`~mapf_torchrl.policies.LoopBreaker`; ``loop_escape=distance`` leaves a loop towards the goals);
``shield=pibt`` executes a per-agent policy's preferences through PIBT (:mod:`mapf_torchrl.shield`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Optional

import hydra
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from . import builders as B
from .checkpoint import CHECKPOINT
from .cli import CONFIG_DIR, clean_errors, hydra_main_with_clean_errors
from .config import (COUNT, FRACTION, SEED, EnvConfig, PlayConfig, cross_check, one_of, optional, ranged, registry,
                     validate)
from .evaluation import OptimumCache, evaluate
from .plots import save_ratio_histogram
from .reporting import breakdown, breakdown_markdown, reference_note, scalar_metrics
from .render import render_rollout_gif
from .runs import PRETRAINED, load_run, policy_dir
from .utils import json_safe, write_text_atomic


@dataclasses.dataclass
class EvaluateConfig(PlayConfig):
    """What ``evaluate`` reads: the keys below and those of :class:`~mapf_torchrl.config.PlayConfig`.

    The observation, model and reward come from the run itself.
    """

    run_dir: Optional[str] = None  #: a training run directory holding checkpoint.pt and config.yaml
    #: pretrained: the model shipped in the package (mapf_torchrl/data/pretrained); a run dir reads as run_dir=
    policy: Optional[str] = None
    episodes: int = ranged(100, COUNT)
    env: Optional[EnvConfig] = None  #: another env option than the run's (``env=random_10x10``)
    #: another obstacle density for random instances
    density: Optional[float] = ranged(None, optional(FRACTION, "for the run's own"))
    #: instance stream seed
    seed: Optional[int] = ranged(None, optional(SEED, "for the run's env.eval_seed"))
    batch: int = ranged(256, COUNT)  #: episodes run side by side
    #: pibt: execute the per-agent Q-values' most preferred collision-free joint move (a hybrid; report it apart)
    shield: Optional[str] = ranged(None, optional(one_of(registry("shield", "SHIELDS")), "for the pure policy"))


ConfigStore.instance().store(name="evaluate_schema", node=EvaluateConfig)


@cross_check(EvaluateConfig)
def _one_executor(cfg) -> None:
    if cfg.loop_break and cfg.shield is not None:
        raise ValueError(f"loop_break=true and shield={cfg.shield} both choose the executed action: pick one")


@cross_check(EvaluateConfig)
def _one_policy(cfg) -> None:
    if cfg.run_dir is not None and cfg.policy is not None:
        raise ValueError(f"run_dir={cfg.run_dir} and policy={cfg.policy} both name the policy: pass one")


def policy_source(cfg) -> tuple[Path, str]:
    """The run directory to evaluate and the option that named it (for the error messages)."""
    if cfg.run_dir is None and cfg.policy is None:
        raise ValueError("run_dir=<training run dir> (or policy=pretrained, the shipped model) is required")
    return (Path(cfg.run_dir), "run_dir") if cfg.run_dir is not None else (policy_dir(cfg.policy), "policy")


def output_root(*, _root_) -> str:
    """Where the ``<timestamp>`` folders go: ``<run dir>/evaluate``, or ``outputs/evaluate/pretrained``."""
    if _root_.get("run_dir") is None and _root_.get("policy") == PRETRAINED:
        return f"outputs/evaluate/{PRETRAINED}"
    return f"{_root_.get('run_dir') or _root_.get('policy')}/evaluate"


OmegaConf.register_new_resolver("mapf_evaluate_root", output_root, replace=True)


def run_evaluation(cfg: DictConfig, out_dir: Path) -> dict:
    """Evaluate the run ``cfg.run_dir`` and write the results into ``out_dir``; returns them.

    Raises:
        ValueError: a value out of its declared range (:func:`~mapf_torchrl.config.validate`), a
            missing or corrupt checkpoint, or an env the run's network cannot serve.
    """
    validate(cfg, EvaluateConfig)
    run_dir, key = policy_source(cfg)
    run = load_run(run_dir, key=key)
    if cfg.shield is not None and run.algo.action_mode != "factored":
        raise ValueError(f"shield={cfg.shield} orders each agent's own moves by its Q-values: it needs a per-agent "
                         f"policy (iql, vdn, qmix); {key}={cfg[key]} is algo={run.cfg.algo.name}")
    env_cfg = run.cfg.env if cfg.env is None else cfg.env
    if cfg.density is not None:
        if env_cfg.kind not in ("random", "maze"):
            raise ValueError(f"density= applies to random instances and mazes, the env is {env_cfg.kind!r}")
        env_cfg = OmegaConf.merge(env_cfg, {"density": cfg.density})
    seed = run.cfg.env.eval_seed if cfg.seed is None else cfg.seed
    env = run.make_env(num_envs=min(cfg.batch, cfg.episodes), seed=seed, device=B.resolve_device(cfg.device),
                       env=env_cfg)
    actor = run.make_actor(env)
    metrics, rollout = evaluate(actor, env, cfg.episodes, OptimumCache(cfg.cbs_time_limit, cfg.reference_fallback),
                               loop_break=cfg.loop_break, loop_escape=cfg.loop_escape, shield=cfg.shield)
    tables = breakdown(metrics["rows"])
    result = {**scalar_metrics(metrics), "run_dir": str(run_dir), "policy": cfg.policy, "algo": run.cfg.algo.name,
              "env": OmegaConf.to_container(env_cfg),
              "observation": run.cfg.observation.name, "model": run.cfg.model.name, "seed": seed,
              "loop_break": cfg.loop_break, "loop_escape": cfg.loop_escape if cfg.loop_break else None,
              "shield": cfg.shield,
              "frames": run.checkpoint["counters"]["frames"], **tables}
    write_text_atomic(out_dir / "eval.json",
                      json.dumps(json_safe({**result, "soc_ratios": metrics["soc_ratios"]}), indent=2))
    write_text_atomic(out_dir / "breakdown.md", breakdown_markdown(tables))
    save_ratio_histogram(metrics["soc_ratios"], out_dir / "soc_ratio_hist.png")
    if cfg.gif:
        render_rollout_gif(rollout, env, out_dir / "rollout.gif")
    print(
        f"evaluated {metrics['episodes']} episodes: success {metrics['success_rate']:.3f} | SOC/optimal "
        f"{metrics['soc_ratio']:.3f} | makespan {metrics['makespan']:.1f} | collisions/ep "
        f"{metrics['collisions_per_episode']:.2f}{reference_note(metrics)} | {out_dir}"
    )
    return result


def check_run_dir(cfg: DictConfig) -> None:
    """Before Hydra creates ``<run_dir>/evaluate/…``: one policy given, with a checkpoint; every value in range."""
    validate(cfg, EvaluateConfig)
    run_dir, key = policy_source(cfg)
    if not run_dir.is_dir():
        raise ValueError(f"{key}={cfg[key]}: no such run directory" + (" (or pretrained)" if key == "policy" else ""))
    if not (run_dir / CHECKPOINT).is_file():
        raise ValueError(f"{key}={cfg[key]}: it has no {CHECKPOINT}")


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="evaluate")
@clean_errors
def _main(cfg: DictConfig) -> None:
    run_evaluation(cfg, Path(HydraConfig.get().runtime.output_dir))


def main() -> None:
    hydra_main_with_clean_errors(_main, "evaluate", precheck=check_run_dir)


if __name__ == "__main__":
    main()
