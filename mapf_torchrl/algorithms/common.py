"""What every algorithm shares: the :class:`Algorithm` base class and the :class:`Learner` the training loop steps.

An algorithm (one file in this package, one ``conf/algo/<name>.yaml``) is a subclass of
:class:`Algorithm` that says how the env acts (``action_mode``), builds its loss, and, where it
differs from the default, its actor, exploration and the replay keys its loss reads. Everything
else (keys, shapes) it reads off the env's specs and the loss's ``in_keys``, as TorchRL's
``sota-implementations/multiagent/qmix_vdn.py`` does; :meth:`Algorithm.build` assembles the
:class:`Learner` (actor, ε-greedy exploration, loss, target updater, optimizer, replay buffer).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import ClassVar

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from tensordict.utils import unravel_key
from torchrl.data.postprocs import MultiStep
from torchrl.envs import EnvBase
from torchrl.modules import QValueActor
from torchrl.objectives import HardUpdate, LossModule, SoftUpdate, ValueEstimators

from ..exploration import EXPLORATIONS
from ..comm import make_comm_actor
from ..models import make_agent_qnet, make_qnet, model_kwargs
from ..envs.observations import MAX_COMPACT_AGENTS, get_observation, is_local_view
from ..samplers import CompactFov, CompactObservations, make_replay
from .dqfd import DEMO_KEY, LargeMarginLoss

#: ``target_update.name`` → ``(loss, target_update config) -> TargetNetUpdater``.
TARGET_UPDATERS = {
    "hard": lambda loss, c: HardUpdate(loss, value_network_update_interval=c.interval),
    "soft": lambda loss, c: SoftUpdate(loss, tau=c.tau),
}


def make_target_updater(cfg, loss):
    """The ``cfg.target_update`` updater of ``loss``'s target network."""
    c = cfg.target_update
    if c.name not in TARGET_UPDATERS:
        raise ValueError(f"unknown target_update {c.name!r}; choose one of {sorted(TARGET_UPDATERS)}")
    return TARGET_UPDATERS[c.name](loss, c)


def key_order(keys) -> tuple:
    """``keys`` without repeats, sorted: the loss's in_keys come in set order, which changes from process to
    process (string hashing), and the replay layout and the demonstrations' manifest must not."""
    return tuple(sorted(dict.fromkeys(keys), key=lambda k: (k,) if isinstance(k, str) else k))


class Algorithm:
    """One ``algo`` option, built on a composed training config ``cfg``.

    Class attributes a subclass sets:
        name: the ``algo.name`` it answers to.
        action_mode: the env's action layout, ``"joint"`` (one of 5ⁿ) or ``"factored"`` (one per agent).
        mixes_embeddings: a mixer conditions on the actor's pooled embeddings (QMIX with ``model=comm``).
    """

    name: ClassVar[str]
    action_mode: ClassVar[str]
    #: with model=comm, the actor also writes the pooled agent embeddings (``comm.COMM_STATE``) for a mixer
    mixes_embeddings: ClassVar[bool] = False

    def __init__(self, cfg):
        self.cfg = cfg

    @classmethod
    def check(cls, cfg) -> None:
        """A ``ValueError`` where the rest of ``cfg`` does not suit this algorithm (run before anything is built)."""
        if cls.action_mode == "factored":
            if cfg.model.branching:
                raise ValueError(f"model.branching=true splits joint actions, for algo=dqn; algo={cls.name} "
                                 "already acts per agent")
            if cfg.observation.name == "seed":
                raise ValueError(f"algo={cls.name} reads agent-centric planes: use observation=distance or "
                                 "observation=channels, not observation=seed")
        elif cfg.model.agent_id:
            raise ValueError(f"model.agent_id=true is for the per-agent algos (iql, vdn, qmix), not algo={cls.name}")
        model_kwargs(cfg.model)  # a model value this model does not read
        if is_local_view(cfg.observation.name) != (cfg.model.name == "comm"):
            raise ValueError(f"observation=fov and model=comm go together (so do fov_priority and comm: the comm "
                             f"network reads the local views and their scalars), got "
                             f"observation={cfg.observation.name} model={cfg.model.name}")
        if cfg.model.name == "comm":
            if cls.action_mode != "factored":
                raise ValueError(f"observation=fov model=comm act per agent: use algo=iql, vdn or qmix, not "
                                 f"algo={cls.name}")
            if len(cfg.model.hidden) != 1 or cfg.model.hidden[0] % cfg.model.heads:
                raise ValueError(f"model=comm: model.hidden must be one width divisible by model.heads="
                                 f"{cfg.model.heads}, got {list(cfg.model.hidden)}")
        if cfg.model.distance_prior and cfg.observation.name != "distance":
            raise ValueError(f"model.distance_prior reads the BFS distance planes: add observation=distance "
                             f"(got observation={cfg.observation.name})")
        if cfg.n_steps > 1 and cls.action_mode != "joint":
            raise ValueError(f"n_steps={cfg.n_steps}: n-step returns are implemented for algo=dqn only, "
                             f"not algo={cls.name}; use n_steps=1")

    def serves(self, num_agents: int) -> bool:
        """Whether a trained network plays ``num_agents`` agents: a shared per-agent one without ids plays any."""
        return (self.action_mode == "factored" and not self.cfg.model.agent_id) or \
            num_agents == self.cfg.env.num_agents

    # ------------------------------------------------------------------ the parts

    def make_actor(self, env: EnvBase) -> QValueActor:
        """The ``cfg.model`` Q-network in a ``QValueActor`` on the env's action key (and mask, if any)."""
        c, lead, action_key = self.cfg.model, len(env.batch_size), env.action_key
        kwargs = {**model_kwargs(c), "distance_prior": c.distance_prior}
        if c.name == "comm":
            hp = {k: v for k, v in kwargs.items() if k not in ("hidden", "distance_prior", "branching")}
            return make_comm_actor(env, hidden=c.hidden[0], emit_embedding=self.mixes_embeddings, **hp)
        if self.action_mode == "joint":
            spec = env.action_spec_unbatched
            net = make_qnet(c.name, env.observation_spec["observation"].shape[lead:], env.num_agents, spec.space.n,
                            observation=self.cfg.observation.name, **kwargs)
            mask = "action_mask" if env.action_mask else None
            return QValueActor(net, in_keys=["observation"], spec=spec, action_mask_key=mask).to(env.device)
        group = action_key[:-1]  # ("agents",): one shared network applied to every agent of the group
        net = make_agent_qnet(c.name, env.observation_spec[(*group, "observation")].shape[lead + 1:],
                              env.num_agents, c.agent_id, **kwargs)
        return QValueActor(
            net, in_keys=[(*group, "observation")], spec=env.full_action_spec_unbatched, action_space="categorical",
            action_key=action_key, action_value_key=(*group, "action_value"),
            chosen_action_value_key=(*group, "chosen_action_value"),
            action_mask_key=(*group, "action_mask") if env.action_mask else None,
        ).to(env.device)

    def make_exploration(self, env: EnvBase):
        """ε-greedy on the env's action key: one ε draw per agent on a factored env."""
        c = self.cfg.exploration
        if c.name not in EXPLORATIONS:
            raise ValueError(f"unknown exploration {c.name!r}; choose one of {sorted(EXPLORATIONS)}")
        key = env.action_key
        spec = env.full_action_spec_unbatched if self.action_mode == "factored" else env.action_spec_unbatched
        mask = ((*key[:-1], "action_mask") if isinstance(key, tuple) else "action_mask") if env.action_mask else None
        return EXPLORATIONS[c.name](spec, c, mask, key).to(env.device)

    def loss_module(self, actor: QValueActor, env: EnvBase) -> LossModule:
        """The algorithm's own loss around ``actor`` (subclasses)."""
        raise NotImplementedError

    def make_loss(self, actor: QValueActor, env: EnvBase) -> LossModule:
        """:meth:`loss_module` with its one-step TD value estimator at ``cfg.gamma``."""
        loss = self.loss_module(actor, env)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=self.cfg.gamma)
        return loss

    def replay_keys(self, loss: LossModule, actor: QValueActor) -> tuple:
        """What a transition keeps in the replay buffer: the keys the loss reads (the seed's s, a, r, s', done).

        Not what the actor computes (its values, the embeddings a mixer reads): the loss recomputes those.
        The action is kept: the collecting policy's, exploration included.
        """
        made = {unravel_key(k) for k in actor.out_keys} - {unravel_key(loss.tensor_keys.action)}
        keys = (unravel_key(k) for k in loss.in_keys)
        return key_order(k for k in keys if k not in made and not (k[0] == "next" and k[1:] in made))

    def build(self, env: EnvBase) -> "Learner":
        """Actor, exploration, loss, target updater, Adam and the replay buffer, on ``env``'s device."""
        cfg = self.cfg
        actor = self.make_actor(env)
        loss = self.make_loss(actor, env)
        keys, multistep = self.replay_keys(loss, actor), None
        if cfg.n_steps > 1:  # n-step returns: the discount of each transition's bootstrap goes with it
            keys, multistep = keys + ("steps_to_next_obs",), MultiStep(cfg.gamma, cfg.n_steps)
        target = make_target_updater(cfg, loss)
        d = cfg.demos
        if d.ratio > 0:
            loss = LargeMarginLoss(loss, actor, d.margin, d.margin_weight, d.l2)
        return Learner(actor, self.make_exploration(env), loss, target,
                       torch.optim.Adam(loss.parameters(), lr=cfg.lr, capturable=cfg.compile.cudagraphs),
                       make_replay(cfg.replay, env.device, compact_observations(env, keys)), keys,
                       multistep=multistep, max_grad_norm=cfg.max_grad_norm,
                       prioritized=cfg.replay.name == "prioritized", cfg=cfg)


def compact_observations(env, keys) -> CompactObservations | CompactFov | None:
    """The exact replay codec of the env's observation keys among ``keys``, where its encoding allows one."""
    if is_local_view(env.observation):
        return CompactFov([k for k in keys if isinstance(k, tuple) and k[-1] == "observation" and "agents" in k],
                          env.fov_radius)
    scale = get_observation(env.observation).replay_scale
    if scale is None or env.num_agents > MAX_COMPACT_AGENTS:
        return None
    return CompactObservations([k for k in keys if (k if isinstance(k, str) else k[-1]) == "observation"], scale)


@dataclasses.dataclass
class Learner:
    """What the loop trains: the greedy actor, ε-greedy exploration, the loss, target updater, optimizer, buffer."""

    actor: torch.nn.Module
    explore: torch.nn.Module
    loss: torch.nn.Module
    target: object
    optim: torch.optim.Optimizer
    replay: object
    replay_keys: tuple  #: what :meth:`extend` keeps of a transition
    multistep: MultiStep | None = None  #: n-step returns, applied to each collected batch
    max_grad_norm: float | None = None
    prioritized: bool = False
    demos: object = None  #: DQfD: a buffer of demonstrations mixed into each sample (``demo_ratio`` of it)
    demo_ratio: float = 0.0
    terms: dict = dataclasses.field(default_factory=dict)  #: the last update's loss terms besides ``loss``
    cfg: object = None  #: the training config it was built from

    @property
    def policy(self) -> TensorDictSequential:
        """The collecting policy: the greedy actor, then ε-greedy (a no-op under ``ExplorationType.DETERMINISTIC``)."""
        return TensorDictSequential(self.actor, self.explore)

    def extend(self, batch: TensorDictBase) -> None:
        """Store the transitions of a collected ``batch`` ``(B, T)`` (n-step folded), only the keys the loss reads."""
        if self.multistep is not None:
            batch = self.multistep(batch)
        self.replay.extend(batch.select(*self.replay_keys).reshape(-1))

    def update(self) -> torch.Tensor:
        """One optimizer step on a replay sample, then one target-updater step; returns the loss."""
        sample = self.sample()
        out = self.optimize(sample)
        self.terms = {k: v for k, v in out.items() if k != "loss" and k.startswith("loss_")}
        self.target.step()
        if self.prioritized:
            self.replay.update_tensordict_priority(sample)
        return out["loss"]

    def sample(self) -> TensorDictBase:
        """A replay batch; with DQfD, its last ``demo_ratio`` of it replaced by demonstrations (flagged)."""
        sample = self.replay.sample()
        if self.demos is not None and self.demo_ratio > 0:
            k = int(round(self.demo_ratio * len(sample)))
            own, demos = sample[: len(sample) - k].select(*self.replay_keys), self.demos.sample(k)
            sample = torch.cat([own.set(DEMO_KEY, torch.zeros(len(own), dtype=torch.bool, device=own.device)),
                                demos.select(*self.replay_keys).set(DEMO_KEY, torch.ones(k, dtype=torch.bool,
                                                                                          device=own.device))])
        return sample

    def optimize(self, sample: TensorDictBase) -> TensorDictBase:
        """The loss on ``sample``, its gradient (clipped) and one Adam step; returns the loss terms, detached.

        The part ``compile=true`` compiles (:meth:`compile`): no sampling, target-network step or priority update.
        """
        out = self.loss(sample)
        self.optim.zero_grad(set_to_none=True)
        out["loss"].backward()
        if self.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(self.loss.parameters(), self.max_grad_norm)
        self.optim.step()
        return out.detach()

    def compile(self, mode: str | None, cudagraphs: bool = False) -> None:
        """``torch.compile`` :meth:`optimize` in ``mode`` (``None``: not), as TorchRL's sota dqn does its update.

        ``cudagraphs``: then capture it in tensordict's ``CudaGraphModule`` (CUDA only).
        """
        if mode is not None:
            self.optimize = torch.compile(self.optimize, mode=mode)
        if cudagraphs:
            from tensordict.nn import CudaGraphModule

            self.optimize = CudaGraphModule(self.optimize, warmup=50)

    def sync_target(self) -> None:
        """Copy the actor's weights into the target network (after weights came from elsewhere than RL)."""
        with warnings.catch_warnings():  # TorchRL warns that the target was initialised (at build): it is re-synced
            warnings.simplefilter("ignore", UserWarning)
            self.target.init_()

    def state_dict(self) -> dict:
        # HardUpdate counts updates since its last copy in a plain attribute, outside every state_dict.
        return {"actor": self.actor.state_dict(), "loss": self.loss.state_dict(),
                "optim": self.optim.state_dict(), "exploration": self.explore.state_dict(),
                "target_counter": getattr(self.target, "counter", 0)}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"]), self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"]), self.explore.load_state_dict(state["exploration"])
        if hasattr(self.target, "counter"):
            self.target.counter = int(state.get("target_counter", 0))
