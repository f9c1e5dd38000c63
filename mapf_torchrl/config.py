"""Structured config: dataclass schemas registered in Hydra's ConfigStore, each field with its valid values.

``conf/config.yaml`` starts its defaults list with ``schema`` (the
:class:`TrainConfig` below), so every group option is merged into a typed
node: an unknown key or a wrong type is an error, not silently ignored.
Each group's options name an entry of the matching Python registry
(``env.kind`` → :data:`mapf_torchrl.builders.ENV_KINDS`, ``algo.name`` →
:data:`~mapf_torchrl.algorithms.ALGOS`, ``heuristic.name``
→ :data:`~mapf_torchrl.envs.rewards.HEURISTICS`, ``model.name`` →
:data:`~mapf_torchrl.models.MODELS`, …).

Ranges: a field declares the values it accepts where it is declared,
``num_envs: int = ranged(256, at_least(1))``, with one of the checkers :func:`at_least`,
:func:`greater_than`, :func:`between` (finite numbers; NaN and ±inf never pass), :func:`one_of`
(fixed choices, or a callable read lazily such as :func:`registry`), :func:`optional` (``null``
allowed, and what it means), :func:`each` (every entry of a list) or a :class:`Check` of its own.
Fields without a check are booleans and free text (paths, names) checked where they are read.
:func:`validate` is the one place the checks run: it walks a schema's fields, recursively through
its sub-configs, against a composed config, then runs the schema's :func:`cross_check` functions
(constraints between fields), and raises ``ValueError("<dotted.key>=<value>: must be …")``.
Another schema reuses it as is: declare its fields with :func:`ranged` and call
``validate(cfg, MySchema)``.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import math
import typing
from pathlib import Path
from dataclasses import field
from typing import Any, Callable, Iterable, Optional, Union

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, ListConfig, OmegaConf

__all__ = [
    "Check", "Range", "OneOf", "Optional_", "Each", "at_least", "greater_than", "between", "one_of", "optional",
    "each", "registry", "ranged", "cross_check", "validate", "checked_fields", "demo_paths", "COUNT", "FRACTION",
    "PROBABILITY", "SEED", "DEVICE", "CELL", "EnvConfig", "ObservationConfig",
    "HeuristicConfig", "ModelConfig", "AlgoConfig", "ExplorationConfig", "TargetUpdateConfig", "ReplayConfig",
    "LoggerConfig", "CollectorConfig", "PlayConfig", "TrainConfig", "register_configs",
]


# --------------------------------------------------------------------------------------------- checkers


class Check:
    """A field's valid values: ``ok(value)`` says whether ``value`` is one, ``allowed()`` says which.

    ``allowed()`` completes "must be …" in the error message. ``outside`` holds a few values
    out of range, for checks whose complement the tests cannot derive (a custom predicate).
    """

    def __init__(self, ok: Callable[[Any], bool], allowed: str, outside: tuple = ()):
        self._ok, self._allowed, self.outside = ok, allowed, outside

    def ok(self, value) -> bool:
        return bool(self._ok(value))

    def allowed(self) -> str:
        return self._allowed


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


class Range(Check):
    """A finite number within optional bounds (each closed or open); booleans are not numbers here."""

    def __init__(self, lo=None, hi=None, lo_open: bool = False, hi_open: bool = False):
        self.lo, self.hi, self.lo_open, self.hi_open, self.outside = lo, hi, lo_open, hi_open, ()

    def ok(self, value) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return False
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return self.hi is None or (value < self.hi if self.hi_open else value <= self.hi)

    def allowed(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.lo_open else '['}{_num(self.lo)}, {_num(self.hi)}{')' if self.hi_open else ']'}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {_num(self.lo)}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {_num(self.hi)}"
        return "a finite number"


def at_least(lo) -> Range:
    """``>= lo`` (counts: ``at_least(1)``; ``at_least(0)`` where 0 means "none")."""
    return Range(lo)


def greater_than(lo) -> Range:
    """``> lo`` (positive reals: ``greater_than(0)``)."""
    return Range(lo, lo_open=True)


def between(lo, hi, lo_open: bool = False, hi_open: bool = False) -> Range:
    """``lo ≤ x ≤ hi``, either end open: ``between(0, 1, lo_open=True)`` is (0, 1]."""
    return Range(lo, hi, lo_open, hi_open)


class OneOf(Check):
    """One of ``choices``: a tuple, or a callable returning them (read at check time, e.g. a registry)."""

    def __init__(self, choices: Union[Iterable[str], Callable[[], Iterable[str]]], ignore_case: bool = False):
        self._choices, self.ignore_case, self.outside = choices, ignore_case, ()

    def choices(self) -> list[str]:
        return list(self._choices() if callable(self._choices) else self._choices)

    def ok(self, value) -> bool:
        if not isinstance(value, str):
            return False
        choices = self.choices()
        return (value.lower() in [c.lower() for c in choices]) if self.ignore_case else value in choices

    def allowed(self) -> str:
        return "one of " + ", ".join(self.choices())


def one_of(*choices, ignore_case: bool = False) -> OneOf:
    """``one_of("a", "b")``, or ``one_of(registry("algorithms", "ALGOS"))`` for a lazily read registry."""
    if len(choices) == 1 and callable(choices[0]):
        return OneOf(choices[0], ignore_case)
    return OneOf(tuple(choices), ignore_case)


def registry(module: str, name: str) -> Callable[[], list[str]]:
    """The sorted keys of ``mapf_torchrl.<module>.<name>`` (a dict, or a function returning names), read when checked.

    Reading at check time keeps this module free of the heavy imports and of import cycles.
    """

    def read() -> list[str]:
        names = getattr(importlib.import_module(f"mapf_torchrl.{module}"), name)
        return sorted(names() if callable(names) else names)

    return read


class Optional_(Check):
    """``null`` (with the meaning given) or a value ``inner`` accepts."""

    def __init__(self, inner: Check, meaning: str):
        self.inner, self.meaning, self.outside = inner, meaning, inner.outside

    def ok(self, value) -> bool:
        return value is None or self.inner.ok(value)

    def allowed(self) -> str:
        return f"{self.inner.allowed()}, or null {self.meaning}"


def optional(inner: Check, meaning: str) -> Optional_:
    """``optional(greater_than(0), "for no time limit")``: the message says what ``null`` means."""
    return Optional_(inner, meaning)


class Each(Check):
    """A list whose every entry ``inner`` accepts."""

    def __init__(self, inner: Check):
        self.inner, self.outside = inner, ()

    def ok(self, value) -> bool:
        return isinstance(value, (list, tuple)) and all(self.inner.ok(v) for v in value)

    def allowed(self) -> str:
        return f"a list of values each {self.inner.allowed()}"


def each(inner: Check) -> Each:
    return Each(inner)


def ranged(default=dataclasses.MISSING, check: Optional[Check] = None, *, factory=dataclasses.MISSING):
    """A dataclass field with its valid values: ``ranged(0.95, between(0, 1, lo_open=True))``."""
    return field(default=default, default_factory=factory, metadata={"check": check})


def _is_device(name) -> bool:
    import torch

    try:
        torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        return False
    return True


#: Named ranges shared by several fields.
DEVICE = Check(lambda v: isinstance(v, str) and (v == "auto" or _is_device(v)),
               "auto or a torch device (cpu, cuda, cuda:0, mps, …)", outside=("gpu", "", "cuda:-1", "cpu:x"))
CELL = Check(lambda v: isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, int) and x >= 0 for x in v),
             "a [row, col] pair of integers >= 0", outside=([1], [0, -1], [1, 2, 3]))
SEED = between(0, 2**32 - 1)  # NumPy's np.random.seed takes no more
COUNT = at_least(1)
FRACTION = between(0, 1, hi_open=True)  # obstacle densities: a grid all blocks has no room for agents
PROBABILITY = between(0, 1)


# --------------------------------------------------------------------------------------------- schemas


@dataclasses.dataclass
class EnvConfig:
    """Where instances come from (``kind``: seed, random, maze, movingai, ascii, pogema, instances) and episodes.

    Random sources (``random``, ``maze``, and ``movingai`` with ``agents=random``) split their instances in
    two: training draws from the ``train`` part, evaluation from the held-out ``eval`` part.
    """

    kind: str = ranged("seed", one_of(registry("builders", "ENV_KINDS")))
    num_agents: int = ranged(2, COUNT)
    height: int = ranged(10, at_least(3))  #: random, maze: a walled grid (the outer ring blocked) needs 3 or more
    width: int = ranged(10, at_least(3))
    #: random: the obstacle density, below 1; maze: the seed density of its walls (POGEMA's mazes: up to 1)
    density: float = ranged(0.15, PROBABILITY)
    #: random, maze: mixed sizes, each map's sides drawn from [min_size, height] and [min_size, width] (null: fixed)
    min_size: Optional[int] = ranged(None, optional(at_least(3), "for maps of height x width only"))
    #: random, maze: mixed densities, each map's drawn from [min_density, density] (null: density only)
    min_density: Optional[float] = ranged(None, optional(FRACTION, "for the density only"))
    map: Optional[str] = None  #: MovingAI .map (a path, or a file name shipped in mapf_torchrl/data/movingai)
    scens: list[str] = field(default_factory=list)  #: MovingAI .scen files
    #: movingai: "first" num_agents of each file (a fixed pool) or "random" per episode
    agents: str = ranged("first", one_of("first", "random"))
    rows: list[str] = field(default_factory=list)  #: ascii: the map, '#' block and '.' free
    starts: list[list[int]] = ranged(check=each(CELL), factory=list)  #: ascii: (row, col) per agent
    goals: list[list[int]] = ranged(check=each(CELL), factory=list)  #: ascii: (row, col) per agent
    max_steps: int = ranged(64, COUNT)
    num_envs: int = ranged(256, COUNT)  #: batch size B of the training env
    eval_seed: int = ranged(1_000_003, SEED)  #: seeds the evaluation instance stream (held out from training)
    action_mask: bool = False  #: mask joint actions that move an agent into a block (exploration and Q argmax)
    #: random: raise the density from curriculum_density to density over these frames (0: no curriculum)
    curriculum_frames: int = ranged(0, at_least(0))
    curriculum_density: float = ranged(0.0, FRACTION)
    #: conflict rule: classic (every agent of a vertex conflict waits) or pogema (the lowest index enters)
    collisions: str = ranged("classic", one_of(registry("envs.dynamics", "COLLISION_RULES")))
    #: pogema: the benchmark set (envs.pogema.POGEMA_SETS)
    set: Optional[str] = ranged(None, optional(one_of(registry("envs.pogema", "POGEMA_SETS")),
                                               "unless env.kind=pogema"))
    path: Optional[str] = None  #: instances: a JSON file of instances (format in mapf_torchrl/envs/pogema.py)
    fov_radius: int = ranged(5, COUNT)  #: observation=fov: each agent's (2r+1)x(2r+1) window


@dataclasses.dataclass
class ObservationConfig:
    #: seed (flat seed encoding), channels or distance (stacked planes), fov (a local window per agent),
    #: fov_priority (fov and the others' lower indices)
    name: str = ranged("seed", one_of(registry("envs.observations", "OBSERVATIONS")))


@dataclasses.dataclass
class HeuristicConfig:
    name: str = ranged("bfs", one_of(registry("envs.rewards", "HEURISTICS")))
    weight: float = ranged(1.0, at_least(0))  #: scale of the shaping term (0: no shaping, as heuristic=none)


@dataclasses.dataclass
class ModelConfig:
    name: str = ranged("mlp", one_of(registry("models", "MODELS")))
    hidden: list[int] = ranged(check=each(COUNT), factory=lambda: [256, 256])  #: widths of the hidden layers
    #: "scale" (x / max code) or "onehot" (block, goal and one plane per agent)
    input: str = ranged("onehot", one_of("scale", "onehot"))
    #: N(0, std) weights (seed §3.1 uses 0.1)
    init_std: Optional[float] = ranged(None, optional(greater_than(0), "for PyTorch's default initialisation"))
    channels: list[int] = ranged(check=each(COUNT), factory=list)  #: cnn: widths of its 3x3 convolutions
    radius: int = ranged(2, at_least(0))  #: cnn: the (2r+1)x(2r+1) window read out around each agent (0: its cell)
    dueling: bool = True  #: V + A − mean(A) head
    agent_id: bool = False  #: per-agent algos: append the agent's one-hot index (the net then fits one n only)
    branching: bool = False  #: cnn, algo=dqn: add shared per-agent advantages Σᵢ Aᵢ(s, aᵢ) to the joint ones
    #: observation=distance: add −w × the agents' BFS steps to go after the action (models.DistancePrior; 0: off)
    distance_prior: float = ranged(0.0, at_least(0))
    comm_rounds: int = ranged(2, at_least(0))  #: comm: rounds of attention over the neighbours (0: none)
    #: comm: the neighbours an agent hears (Chebyshev distance)
    comm_radius: Optional[int] = ranged(None, optional(COUNT, "for env.fov_radius"))
    max_neighbours: int = ranged(8, COUNT)  #: comm: the nearest this many within comm_radius
    heads: int = ranged(4, COUNT)  #: comm: attention heads (a divisor of hidden[0])
    conv_channels: int = ranged(32, COUNT)  #: comm: width of the view encoder's 3x3 convolutions
    #: comm: play the mean Q-values of this many trained networks (made with benchmarks/average_model.py
    #: --ensemble; a run trains one)
    ensemble: int = ranged(1, COUNT)


@dataclasses.dataclass
class AlgoConfig:
    """What learns: ``dqn`` (one Q-network over joint actions) or a per-agent Q-network (``iql``, ``vdn``, ``qmix``)."""

    name: str = ranged("dqn", one_of(registry("algorithms", "ALGOS")))
    mixing_embed_dim: int = ranged(8, COUNT)  #: qmix: width of the QMixer hypernetworks' mixing layer


@dataclasses.dataclass
class ExplorationConfig:
    name: str = ranged("linear", one_of(registry("exploration", "EXPLORATIONS")))
    eps_init: float = ranged(1.0, PROBABILITY)  #: probability of a random action at the start
    eps_end: float = ranged(0.05, PROBABILITY)
    annealing_frames: int = ranged(800_000, COUNT)  #: linear: frames from eps_init to eps_end
    every_episodes: int = ranged(100, COUNT)  #: staircase: greedy probability +0.1 every this many episodes


@dataclasses.dataclass
class TargetUpdateConfig:
    name: str = ranged("hard", one_of(registry("algorithms", "TARGET_UPDATERS")))
    interval: int = ranged(20, COUNT)  #: hard: optimizer steps between copies (seed §3.4 used 100)
    tau: float = ranged(0.005, between(0, 1, lo_open=True))  #: soft: Polyak rate (1: a copy every step)


@dataclasses.dataclass
class ReplayConfig:
    name: str = ranged("uniform", one_of(registry("samplers", "SAMPLERS")))
    memory_capacity: int = ranged(100_000, COUNT)  #: at least batch_size
    batch_size: int = ranged(512, COUNT)
    alpha: float = ranged(0.6, at_least(0))  #: prioritized only (0: uniform)
    beta: float = ranged(0.4, PROBABILITY)  #: prioritized only
    save: bool = False  #: include the buffer in checkpoints


@dataclasses.dataclass
class DemosConfig:
    """Planner demonstrations a run learns from (made by ``python -m mapf_torchrl.demos``)."""

    #: a demonstrations dir (its manifest.json), or a list of them (any agent counts: [demos/a,demos/b]; a dir listed
    #: k times is sampled k times as often); null: none
    path: Any = None
    #: held out of training, for the accuracy logged (the last transitions: whole instances but one)
    holdout: float = ranged(0.05, between(0, 1, hi_open=True))
    #: memory: the transitions copied into memory; memmap: read in place from the shards on disk (for demonstrations
    #: larger than memory; the same samples); auto: memmap where they take over half the memory available
    storage: str = ranged("auto", one_of("auto", "memory", "memmap"))
    #: DQfD: the fraction of each update's batch drawn from the demonstrations (0: none, no margin term)
    ratio: float = ranged(0.0, PROBABILITY)
    #: the fraction after decay_frames (linear from ratio; null: ratio throughout)
    ratio_final: Optional[float] = ranged(None, optional(PROBABILITY, "for ratio throughout"))
    decay_frames: int = ranged(0, at_least(0))  #: frames over which ratio decays to ratio_final
    margin: float = ranged(0.8, at_least(0))  #: DQfD: l(a_E, a) for a non-expert action
    margin_weight: float = ranged(1.0, at_least(0))  #: DQfD: of the large-margin term
    l2: float = ranged(1e-5, at_least(0))  #: DQfD: of the squared network weights


#: ``torch.compile`` modes (``compile.mode``)
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")


@dataclasses.dataclass
class CompileConfig:
    """``compile=true``: ``torch.compile`` the collector's policy and the update step, as TorchRL's sota dqn does.

    ``compile=…`` and ``cudagraphs=…`` on the command line are short for ``compile.enabled=…`` and
    ``compile.cudagraphs=…``. Off by default: on the 2-core CPU it compiles for longer than the
    updates it speeds up save in a short run (README, "Throughput against learning speed").
    """

    enabled: bool = False
    #: torch.compile's mode; null: reduce-overhead, or default under cudagraphs (TorchRL's choice)
    mode: Optional[str] = ranged(None, optional(one_of(*COMPILE_MODES), "for TorchRL's choice"))
    #: tensordict's CudaGraphModule around the update and the policy (device=cuda only)
    cudagraphs: bool = False


@dataclasses.dataclass
class PretrainConfig:
    """``pretrain=bc``: cross-entropy of the Q-values (as logits) against the expert's actions, before any RL."""

    name: str = ranged("none", one_of(registry("pretrain", "PRETRAINERS")))
    steps: int = ranged(2000, COUNT)  #: optimizer steps on demonstrations
    batch_size: int = ranged(256, COUNT)  #: transitions per step
    #: the learning rate over the steps: constant (lr), or cosine from lr to 0 at the last step
    schedule: str = ranged("constant", one_of(registry("pretrain", "LR_SCHEDULES")))
    #: stop cloning after this many seconds (the schedule then runs over the steps or the seconds, whichever
    #: ends first); null: take all the steps
    time_limit_s: Optional[float] = ranged(None, optional(greater_than(0), "for no time limit"))
    log_interval: int = ranged(100, COUNT)  #: steps between logged loss / accuracy
    #: the forward pass of each step: fp32, or bf16 (autocast; weights, optimizer and loss stay float32)
    precision: str = ranged("fp32", one_of(registry("pretrain", "PRECISIONS")))


@dataclasses.dataclass
class LoggerConfig:
    name: str = ranged("csv", one_of(registry("builders", "LOGGERS")))
    project: str = "mapf_torchrl"  #: wandb project
    mode: str = ranged("offline", one_of("online", "offline", "disabled"))  #: wandb mode


@dataclasses.dataclass
class CollectorConfig:
    #: "single" (Collector) or "multisync" (MultiSyncCollector)
    name: str = ranged("single", one_of(registry("builders", "COLLECTORS")))
    num_workers: int = ranged(2, COUNT)  #: multisync only


@dataclasses.dataclass
class PlayConfig:
    """How a greedy policy is played and judged: what training's evaluations and ``evaluate`` share."""

    device: str = ranged("auto", DEVICE)  #: auto picks CUDA when present
    loop_break: bool = False  #: never step back into a visited joint configuration (LoopBreaker)
    #: ... leaving a loop for the best-valued new successor (value), the nearest to the goals (distance),
    #: or that from the first loop on (handover)
    loop_escape: str = ranged("value", one_of(registry("policies", "LOOP_ESCAPES")))
    cbs_time_limit: float = ranged(10.0, greater_than(0))  #: seconds per instance for CBS
    #: pymapf solver ("lacam", 10 s) as the reference where CBS times out
    reference_fallback: Optional[str] = ranged(
        None, optional(one_of(registry("planners", "suboptimal_solvers"), ignore_case=True), "for CBS only"))
    gif: bool = True  #: write rollout.gif


@dataclasses.dataclass
class TrainConfig(PlayConfig):
    """What ``train`` reads: the groups (one node each) and the values below (their defaults are the only ones).

    The throughput defaults (README, "Throughput against learning speed"): 256 envs × 16 steps per
    batch, 8 updates of 512 per batch (one replayed transition per frame), the target copied every
    20 updates (``target_update/hard``) and ε annealed over 800k frames (``exploration/linear``).
    """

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
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    demos: DemosConfig = field(default_factory=DemosConfig)
    compile: CompileConfig = field(default_factory=CompileConfig)

    seed: int = ranged(0, SEED)
    #: torch CPU threads (2 fill the 2-core reference machine; 1 per job when two run side by side)
    threads: int = ranged(2, COUNT)
    total_frames: int = ranged(2_000_000, COUNT)  #: rounded up to whole batches
    frames_per_batch: int = ranged(4096, COUNT)  #: a multiple of env.num_envs
    init_random_frames: int = ranged(0, at_least(0))  #: frames of random actions first (0: none)
    updates_per_batch: int = ranged(8, at_least(0))  #: optimizer steps per batch (0: collect only, no learning)
    lr: float = ranged(1e-3, greater_than(0))
    gamma: float = ranged(0.95, between(0, 1, lo_open=True))  #: discount; the goal-leaving penalty is −100/γ
    n_steps: int = ranged(1, COUNT)  #: n-step returns (TorchRL MultiStep) when > 1
    #: the learner sees reward × reward_scale (RewardScaling); logs show raw returns
    reward_scale: float = ranged(0.1, greater_than(0))
    double_dqn: bool = True
    loss_function: str = ranged("smooth_l1", one_of("l1", "l2", "smooth_l1"))
    #: gradient-norm clip
    max_grad_norm: Optional[float] = ranged(10.0, optional(greater_than(0), "for no clipping"))
    #: frames between greedy evaluations (the final one is always run)
    eval_interval: Optional[int] = ranged(8192, optional(COUNT, "for no periodic evaluation"))
    eval_episodes: int = ranged(32, COUNT)
    stop_on_success: bool = True  #: stop once greedy evaluation succeeds (see below) at SOC ≤ stop_soc_ratio × optimal
    stop_soc_ratio: float = ranged(1.05, at_least(1))  #: no SOC is below the optimum: below 1 nothing could stop
    stop_success_rate: float = ranged(1.0, PROBABILITY)  #: ... and a greedy success rate of at least this
    #: stop training (then evaluate and save) after this much wall time
    time_limit_s: Optional[float] = ranged(None, optional(greater_than(0), "for no time limit"))
    #: frames between periodic checkpoints (one is always written at the end, on a signal and on success)
    checkpoint_interval: Optional[int] = ranged(51_200, optional(COUNT, "for no periodic checkpoint"))
    progress: bool = True
    resume: Optional[str] = None  #: a previous run dir to continue from its checkpoint.pt
    #: a new run from another run's network weights (a run dir, or pretrained: the shipped model), e.g. to
    #: fine-tune it on other demonstrations or maps; its optimizer, replay and counters start afresh
    init: Optional[str] = None


# --------------------------------------------------------------------------------------------- validation

#: schema → functions ``(cfg) -> None`` raising ``ValueError`` for values that do not fit together.
CROSS_CHECKS: dict[type, list[Callable]] = {}


def cross_check(schema: type) -> Callable:
    """Register the decorated ``fn(cfg)`` to run after the field checks of ``schema``.

    Only for that class, not its subclasses or bases.
    """

    def deco(fn: Callable) -> Callable:
        CROSS_CHECKS.setdefault(schema, []).append(fn)
        return fn

    return deco


def _dataclass_in(hint) -> Optional[type]:
    """The dataclass a field holds (``X`` or ``Optional[X]``), else ``None``."""
    args = [a for a in typing.get_args(hint) if a is not type(None)] if typing.get_origin(hint) is Union else [hint]
    return args[0] if len(args) == 1 and dataclasses.is_dataclass(args[0]) else None


def checked_fields(schema: type, prefix: str = "") -> list[tuple[str, dataclasses.Field, Any]]:
    """Every leaf field of ``schema`` as ``(dotted key, field, type)``, recursing into sub-configs."""
    hints, out = typing.get_type_hints(schema), []
    for f in dataclasses.fields(schema):
        sub = _dataclass_in(hints[f.name])
        out += checked_fields(sub, f"{prefix}{f.name}.") if sub else [(f"{prefix}{f.name}", f, hints[f.name])]
    return out


def _show(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    return str(value)


_ABSENT = object()


def _get(cfg, name: str):
    if isinstance(cfg, DictConfig):
        if name not in cfg or OmegaConf.is_missing(cfg, name):
            return _ABSENT
        value = cfg[name]
        return OmegaConf.to_container(value, resolve=True) if isinstance(value, ListConfig) else value
    if isinstance(cfg, dict):
        return cfg.get(name, _ABSENT)
    return getattr(cfg, name, _ABSENT)


def _check(cfg, schema: type, prefix: str) -> None:
    hints = typing.get_type_hints(schema)
    if isinstance(cfg, (DictConfig, dict)):  # a key the schema lacks came in by ``+key=value`` (or a typo)
        names = [f.name for f in dataclasses.fields(schema)]
        unknown = sorted(set(cfg) - set(names))
        if unknown:
            near = difflib.get_close_matches(unknown[0], names, n=1)
            hint = f"; did you mean {prefix}{near[0]}?" if near else ""
            raise ValueError(f"{prefix}{unknown[0]}: not a key of this config (added by +{prefix}{unknown[0]}=…){hint}")
    for f in dataclasses.fields(schema):
        value = _get(cfg, f.name)
        if value is _ABSENT:  # a required value not given (``???``) is the caller's to report
            continue
        sub = _dataclass_in(hints[f.name])
        if sub is not None:
            if value is not None:
                _check(value, sub, f"{prefix}{f.name}.")
            continue
        check = f.metadata.get("check")
        if check is not None and not check.ok(value):
            what = check.allowed()
            if isinstance(value, float) and not math.isfinite(value):
                what = f"finite and {what}"
            raise ValueError(f"{prefix}{f.name}={_show(value)}: must be {what}")


def validate(cfg, schema: type = TrainConfig) -> None:
    """Check ``cfg`` against the values ``schema``'s fields declare, then against its cross checks.

    Args:
        cfg: a composed ``DictConfig``, a plain dict or a ``schema`` instance.
        schema: the dataclass ``cfg`` follows.

    Raises:
        ValueError: ``"<dotted.key>=<value>: must be <what is allowed>"`` for the first field out of
            range (in declaration order), a key the schema does not have, or the first failing cross
            check's message.
    """
    _check(cfg, schema, "")
    for check in CROSS_CHECKS.get(schema, ()):
        check(cfg)


@cross_check(TrainConfig)
def _batches_fill_the_envs(cfg) -> None:
    if cfg.frames_per_batch % cfg.env.num_envs:
        raise ValueError(f"frames_per_batch={cfg.frames_per_batch}: must be a multiple of "
                         f"env.num_envs={cfg.env.num_envs} (each batch is whole steps of all envs)")


@cross_check(TrainConfig)
def _replay_holds_a_batch(cfg) -> None:
    if cfg.replay.memory_capacity < cfg.replay.batch_size:
        raise ValueError(f"replay.memory_capacity={cfg.replay.memory_capacity}: must be >= "
                         f"replay.batch_size={cfg.replay.batch_size}")


@cross_check(TrainConfig)
def _algo_fits(cfg) -> None:
    from .algorithms import get_algo

    get_algo(cfg)  # the algorithm checks the rest of the config against itself (Algorithm.check)


@cross_check(TrainConfig)
def _loop_break_fits(cfg) -> None:
    if cfg.loop_break:
        from .policies import check_loop_break

        check_loop_break(cfg.env.num_agents, cfg.loop_escape)


@cross_check(TrainConfig)
def _curriculum_fits(cfg) -> None:
    if cfg.env.curriculum_frames > 0 and (cfg.env.kind != "random" or cfg.collector.name != "single"):
        raise ValueError("env.curriculum_frames needs env.kind=random and collector=single (it changes the "
                         "density of the env in this process)")


@cross_check(TrainConfig)
def _mixed_random_maps_fit(cfg) -> None:
    e = cfg.env
    if (e.min_size is not None or e.min_density is not None) and e.kind not in ("random", "maze"):
        raise ValueError(f"env.min_size and env.min_density mix random maps: they need env.kind=random or maze, "
                         f"got {e.kind}")
    if e.kind != "maze" and e.density >= 1:
        raise ValueError(f"env.density={e.density}: must be in [0, 1) (a grid all blocks has no room for agents; a "
                         "maze's seed density may be 1)")
    if e.min_size is not None and e.min_size > min(e.height, e.width):
        raise ValueError(f"env.min_size={e.min_size}: must be <= env.height and env.width ({e.height}x{e.width})")
    if e.min_density is not None and (e.min_density > e.density or e.curriculum_frames > 0):
        raise ValueError(f"env.min_density={e.min_density}: must be <= env.density={e.density}, without a "
                         "density curriculum (env.curriculum_frames=0)")


@cross_check(TrainConfig)
def _cudagraphs_on_cuda(cfg) -> None:
    if cfg.compile.cudagraphs:
        import torch

        from .builders import resolve_device  # auto → CUDA where present; a CUDA device without a GPU is its error

        if resolve_device(cfg.device).type != "cuda":
            raise ValueError(f"cudagraphs=true captures CUDA graphs: it needs a CUDA device, got device={cfg.device}"
                             + ("" if torch.cuda.is_available() else " and no GPU here"))


def demo_paths(path) -> list[Path]:
    """``demos.path`` as a list: one demonstrations dir, or a list of them.

    Raises:
        ValueError: ``path`` is neither a string nor a non-empty list of strings.
    """
    paths = [path] if isinstance(path, (str, Path)) else list(path) if isinstance(path, (list, ListConfig)) else None
    if not paths or not all(isinstance(p, (str, Path)) for p in paths):
        raise ValueError(f"demos.path={path}: give a demonstrations dir or a list of them")
    return [Path(p) for p in paths]


@cross_check(TrainConfig)
def _init_or_resume(cfg) -> None:
    if cfg.init is not None and cfg.resume is not None:
        raise ValueError(f"init={cfg.init} starts a new run from weights, resume={cfg.resume} continues one: "
                         "give one of them")


@cross_check(TrainConfig)
def _demos_for_pretraining(cfg) -> None:
    if cfg.pretrain.name != "none" and cfg.demos.path is None:
        raise ValueError(f"pretrain={cfg.pretrain.name} learns from demonstrations: give demos.path=<dir> "
                         "(python -m mapf_torchrl.demos makes one)")
    for p in [] if cfg.demos.path is None else demo_paths(cfg.demos.path):
        if not p.is_dir():
            raise ValueError(f"demos.path={p}: no such directory")
    if cfg.demos.ratio > 0 and cfg.demos.path is None:
        raise ValueError(f"demos.ratio={cfg.demos.ratio} samples demonstrations: give demos.path=<dir>")
    if cfg.demos.ratio > 0 and (cfg.replay.name != "uniform" or cfg.n_steps > 1):
        raise ValueError(f"demos.ratio={cfg.demos.ratio} mixes one-step demonstrations into uniform samples: it "
                         f"needs replay=uniform and n_steps=1, got replay={cfg.replay.name}, n_steps={cfg.n_steps}")


def register_configs() -> None:
    """Register the root schema as ``schema`` in Hydra's ConfigStore."""
    ConfigStore.instance().store(name="schema", node=TrainConfig)


register_configs()
