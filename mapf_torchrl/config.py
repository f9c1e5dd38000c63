"""Structured config: dataclass schemas registered in Hydra's ConfigStore.

``conf/config.yaml`` starts its defaults list with ``schema`` (the
:class:`TrainConfig` below), so every group option is merged into a typed
node: an unknown key or a wrong type is an error, not silently ignored.
Each group's options name an entry of the matching Python registry
(``env.kind`` → :data:`mapf_torchrl.builders.ENV_KINDS`, ``algo.name`` →
:data:`~mapf_torchrl.builders.ALGOS`, ``heuristic.name``
→ :data:`~mapf_torchrl.envs.rewards.HEURISTICS`, ``model.name`` →
:data:`~mapf_torchrl.models.MODELS`, …).
"""

from __future__ import annotations

import dataclasses
from dataclasses import field
from typing import Optional

from hydra.core.config_store import ConfigStore


@dataclasses.dataclass
class EnvConfig:
    """Where instances come from (``kind``: seed, random, movingai, ascii, pogema or instances) and episode settings.

    Random sources (``random``, and ``movingai`` with ``agents=random``) split their instances in
    two: training draws from the ``train`` part, evaluation from the held-out ``eval`` part.
    """

    kind: str = "seed"
    num_agents: int = 2
    height: int = 10
    width: int = 10
    density: float = 0.15
    map: Optional[str] = None  #: MovingAI .map (a path, or a file name shipped in mapf_torchrl/data/movingai)
    scens: list[str] = field(default_factory=list)  #: MovingAI .scen files
    agents: str = "first"  #: movingai: "first" num_agents of each file (a fixed pool) or "random" per episode
    rows: list[str] = field(default_factory=list)  #: ascii: the map, '#' block and '.' free
    starts: list[list[int]] = field(default_factory=list)  #: ascii: (row, col) per agent
    goals: list[list[int]] = field(default_factory=list)  #: ascii: (row, col) per agent
    max_steps: int = 64
    num_envs: int = 256  #: batch size B of the training env
    eval_seed: int = 1_000_003  #: seeds the evaluation instance stream (held out from training)
    action_mask: bool = False  #: mask joint actions that move an agent into a block (exploration and Q argmax)
    curriculum_frames: int = 0  #: random: raise the density from curriculum_density to density over these frames
    curriculum_density: float = 0.0
    collisions: str = "classic"  #: conflict rule: classic (all of a vertex conflict wait) or pogema (lowest index enters)
    set: Optional[str] = None  #: pogema: the benchmark set (puzzles, random, mazes, warehouse, movingai)
    path: Optional[str] = None  #: instances: a JSON file of instances (format in mapf_torchrl/envs/pogema.py)


@dataclasses.dataclass
class ObservationConfig:
    name: str = "seed"  #: seed (flat seed encoding), channels or distance (stacked planes)


@dataclasses.dataclass
class HeuristicConfig:
    name: str = "bfs"
    weight: float = 1.0


@dataclasses.dataclass
class ModelConfig:
    name: str = "mlp"
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    input: str = "onehot"  #: "scale" (x / max code) or "onehot" (block, goal and one plane per agent)
    init_std: Optional[float] = None  #: N(0, std) weights (seed §3.1 uses 0.1); None = PyTorch default
    channels: list[int] = field(default_factory=list)  #: cnn: widths of its 3x3 convolutions
    radius: int = 2  #: cnn: the (2r+1)x(2r+1) window read out around each agent
    dueling: bool = True  #: V + A − mean(A) head
    agent_id: bool = False  #: per-agent algos: append the agent's one-hot index (the net then fits one n only)
    branching: bool = False  #: cnn, algo=dqn: add shared per-agent advantages Σᵢ Aᵢ(s, aᵢ) to the joint ones
    #: observation=distance: add −w × the agents' BFS steps to go after the action (models.DistancePrior)
    distance_prior: float = 0.0


@dataclasses.dataclass
class AlgoConfig:
    """What learns: ``dqn`` (one Q-network over joint actions) or a per-agent Q-network (``iql``, ``vdn``, ``qmix``)."""

    name: str = "dqn"
    mixing_embed_dim: int = 8  #: qmix: width of the QMixer hypernetworks' mixing layer


@dataclasses.dataclass
class ExplorationConfig:
    name: str = "linear"
    eps_init: float = 1.0
    eps_end: float = 0.05
    annealing_frames: int = 800_000  #: linear: frames from eps_init to eps_end
    every_episodes: int = 100  #: staircase: greedy probability +0.1 every this many episodes


@dataclasses.dataclass
class TargetUpdateConfig:
    name: str = "hard"
    interval: int = 20  #: hard: optimizer steps between copies (seed §3.4 used 100)
    tau: float = 0.005  #: soft: Polyak rate


@dataclasses.dataclass
class ReplayConfig:
    name: str = "uniform"
    memory_capacity: int = 100_000
    batch_size: int = 512
    alpha: float = 0.6  #: prioritized only
    beta: float = 0.4  #: prioritized only
    save: bool = False  #: include the buffer in checkpoints


@dataclasses.dataclass
class LoggerConfig:
    name: str = "csv"
    project: str = "mapf_torchrl"  #: wandb project
    mode: str = "offline"  #: wandb mode


@dataclasses.dataclass
class CollectorConfig:
    name: str = "single"  #: "single" (Collector) or "multisync" (MultiSyncCollector)
    num_workers: int = 2  #: multisync only


@dataclasses.dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    target_update: TargetUpdateConfig = field(default_factory=TargetUpdateConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)

    seed: int = 0
    device: str = "auto"  #: auto picks CUDA when present
    threads: int = 2  #: torch CPU threads (2 fill the 2-core reference machine; 1 per job when two run side by side)
    total_frames: int = 2_000_000
    frames_per_batch: int = 4096
    init_random_frames: int = 0
    updates_per_batch: int = 8
    lr: float = 1e-3
    gamma: float = 0.95
    n_steps: int = 1  #: n-step returns (TorchRL MultiStep) when > 1
    reward_scale: float = 0.1  #: the learner sees reward × reward_scale (RewardScaling); logs show raw returns
    double_dqn: bool = True
    loss_function: str = "smooth_l1"
    max_grad_norm: Optional[float] = 10.0
    eval_interval: int = 8192  #: frames between greedy evaluations
    eval_episodes: int = 32
    loop_break: bool = False  #: evaluations: never step back into a visited joint configuration (LoopBreaker)
    #: ... leaving a loop for the best-valued new successor (value), the nearest to the goals (distance),
    #: or that from the first loop on (handover)
    loop_escape: str = "value"
    stop_on_success: bool = True  #: stop once greedy evaluation succeeds (see below) at SOC ≤ stop_soc_ratio × optimal
    stop_soc_ratio: float = 1.05
    stop_success_rate: float = 1.0  #: ... and a greedy success rate of at least this
    time_limit_s: Optional[float] = None  #: stop training (then evaluate and save) after this much wall time
    checkpoint_interval: int = 51_200  #: frames between periodic checkpoints
    cbs_time_limit: float = 10.0  #: seconds per instance for CBS
    reference_fallback: Optional[str] = None  #: pymapf solver ("lacam", 10 s) as the reference where CBS times out
    gif: bool = True
    progress: bool = True
    resume: Optional[str] = None  #: a previous run dir to continue from its checkpoint.pt


def register_configs() -> None:
    """Register the root schema as ``schema`` in Hydra's ConfigStore."""
    ConfigStore.instance().store(name="schema", node=TrainConfig)


register_configs()
