"""A per-agent Q-network that communicates with nearby agents: :class:`CommQNet`, for ``observation=fov``.

Each agent's local view (:class:`~mapf_torchrl.envs.observations.FovObservation`) and scalars go through a
shared encoder; then ``comm_rounds`` rounds of attention, in which each agent reads the embeddings of its
neighbours and their positions relative to its own; then a Q-head over the 5 actions. No size in it depends
on the map or on the number of agents, so one network plays any map with any number of agents.

Neighbours are the agents within Chebyshev distance ``comm_radius`` (the square window the views use); of
those, the ``max_neighbours`` nearest by Euclidean distance (ties in row-major window order). They are found
by reading each agent's window of an agent-id plane, so a forward pass costs
``O(n · ((2R + 1)² + K · hidden))``: linear in ``n`` times the neighbourhood, never ``n²``.

For QMIX the state has to be size-free too: :class:`StateSummary` pools the agents' final embeddings (mean
and max) into ``(B, 2 · hidden)``; see :func:`make_comm_actor`.
"""

from __future__ import annotations

import functools

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torch.nn import functional as F
from torchrl.modules import QValueActor

from .envs.dynamics import NUM_ACTIONS
from .envs.observations import FOV_CHANNELS, FOV_SCALARS, window_cells, window_offsets

#: Keys a :class:`CommQNet` reads from an env's tensordict (``observation=fov``, factored mode).
COMM_IN_KEYS = (("agents", "observation"), ("agents", "scalars"), "positions")
#: Where :func:`make_comm_actor` with ``emit_embedding`` puts the size-free mixer state.
COMM_STATE = "comm_state"


@functools.lru_cache(maxsize=None)
def _nearest_first(radius: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """The window cells other than the centre, nearest first: their window indices and offsets ``/ radius``."""
    offsets = window_offsets(radius, device)
    order = sorted(range(len(offsets)), key=lambda k: (int((offsets[k] ** 2).sum()), k))[1:]  # [0] is the centre
    order = torch.tensor(order, device=device)
    return order, offsets[order].to(torch.float32) / radius


def neighbours(
    positions: torch.Tensor, radius: int, max_neighbours: int, agent_mask: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Up to ``max_neighbours`` nearest other agents within Chebyshev distance ``radius`` of each agent.

    Args:
        positions: ``(N, n, 2)`` long (row, col), pairwise distinct among the agents of ``agent_mask``.
        radius: the communication radius ``R``, at least 1.
        max_neighbours: ``K``.
        agent_mask: ``(N, n)`` bool, False on padding agents (neither neighbours nor counted); None: all real.

    Returns:
        ``(index, valid, relative)``: ``(N, n, K')`` long agent indices (0 where not valid), ``(N, n, K')`` bool
        and ``(N, n, K', 2)`` float offsets over ``R``, with ``K' = min(K, (2R + 1)² − 1)``.
    """
    N, n = positions.shape[:2]
    height, width = (int(v) + 1 for v in positions.reshape(-1, 2).amax(0).tolist())
    cells = positions[..., 0] * width + positions[..., 1]
    if agent_mask is not None:  # padding agents go to a spare cell past the plane
        cells = torch.where(agent_mask, cells, height * width)
    plane = torch.full((N, height * width + 1), -1, dtype=torch.long, device=positions.device)
    plane.scatter_(1, cells, torch.arange(n, device=positions.device).expand(N, n))
    flat, inside = window_cells(positions, radius, height, width)  # (N, n, (2R + 1)²)
    order, offsets = _nearest_first(radius, positions.device)
    flat, inside = flat[..., order], inside[..., order]
    ids = torch.where(inside, plane[:, :-1].gather(1, flat.reshape(N, -1)).reshape(flat.shape), -1)
    present = ids >= 0
    k = min(max_neighbours, len(order))
    # The first k present cells in nearest-first order: rank present cells by how early they come.
    pick = (present * torch.arange(len(order), 0, -1, device=ids.device)).topk(k, dim=-1).indices
    valid = present.gather(-1, pick)
    index = ids.gather(-1, pick).clamp(min=0)
    return index, valid, offsets[pick]


class CommRound(nn.Module):
    """One round: each agent attends over itself and its neighbours (embedding + relative position), then an MLP.

    The attention is ``nn.MultiheadAttention``'s (its weights, in ``attention``), with the keys and values
    ``embedding_j + position(offset_ij)``. Both projections are linear, so they are computed on the ``n``
    embeddings before the gather and on the 2-d offsets after it, never on the ``n · (K + 1)`` key rows:
    the same values (``tests/test_comm.py`` checks them against ``nn.MultiheadAttention`` over the gathered
    rows), at a ninth of the matrix products with 8 neighbours. The offsets' part enters the scores as
    ``(q · W_k W_p) · offset``, and the output as the attention-weighted mean offset times ``W_v W_p`` plus
    ``W_v b_p``, since each query's weights sum to 1.
    """

    def __init__(self, hidden: int, heads: int):
        super().__init__()
        self.position = nn.Linear(2, hidden)
        self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.norm1, self.norm2 = nn.LayerNorm(hidden), nn.LayerNorm(hidden)
        self.mlp = nn.Sequential(nn.Linear(hidden, 2 * hidden), nn.ReLU(), nn.Linear(2 * hidden, hidden))

    def forward(self, h: torch.Tensor, index: torch.Tensor, valid: torch.Tensor, relative: torch.Tensor):
        N, n, d = h.shape
        heads, k = self.attention.num_heads, index.shape[-1]
        e = d // heads  # one head's width
        w_q, w_k, w_v = self.attention.in_proj_weight.chunk(3)
        b_q, b_k, b_v = self.attention.in_proj_bias.chunk(3)

        def through(w):  # the position's weight through a projection, per head: (heads, e, 2)
            return (w @ self.position.weight).reshape(heads, e, 2)

        q = F.linear(h, w_q, b_q).reshape(N, n, heads, e) * e ** -0.5
        # The agent itself is always a key (at offset 0, index own), so no query ever sees only padding.
        own = torch.arange(n, device=h.device).reshape(1, n, 1).expand(N, n, 1)
        rows = (torch.cat([own, index], -1) + n * torch.arange(N, device=h.device).reshape(N, 1, 1)).reshape(-1)
        key, value = (F.linear(h, w, b).reshape(N * n, d).index_select(0, rows).reshape(N, n, k + 1, heads, e)
                      for w, b in ((w_k, b_k), (w_v, b_v)))  # projected, then gathered
        offset = torch.cat([torch.zeros_like(relative[..., :1, :]), relative], 2)  # (N, n, K + 1, 2)
        # position(offset) = offset @ W_p.T + b_p, through W_k: per head a 2-vector (b_p's part is the same for
        # every key of a query, and the softmax drops it).
        pos_k = torch.einsum("bnhe,hec->bnhc", q, through(w_k))
        # (N, n, heads, K + 1)
        scores = (q.unsqueeze(2) * key).sum(-1).transpose(2, 3) + pos_k @ offset.transpose(-1, -2)
        masked = torch.cat([torch.zeros_like(valid[..., :1]), ~valid], 2)  # (N, n, K + 1)
        weights = scores.masked_fill(masked.unsqueeze(2), float("-inf")).softmax(-1)  # (N, n, heads, K + 1)
        mean_offset = weights @ offset  # (N, n, heads, 2)
        read = ((weights.transpose(2, 3).unsqueeze(-1) * value).sum(2)
                + torch.einsum("bnhc,hec->bnhe", mean_offset, through(w_v))
                ).reshape(N, n, d) + w_v @ self.position.bias
        read = self.attention.out_proj(read)
        h = self.norm1(h + read)
        return self.norm2(h + self.mlp(h))


class CommQNet(nn.Module):
    """Shared encoder, ``comm_rounds`` rounds of neighbour attention, Q-head: ``(…, n, 5)`` Q-values per agent.

    Args:
        view_shape: one agent's window ``(C, S, S)``: ``(8, 2r + 1, 2r + 1)`` for ``observation=fov``.
        num_scalars: per-agent scalars (4 for ``fov``).
        hidden: embedding width.
        comm_rounds: rounds of communication; 0 is the no-communication ablation (agents independent).
        comm_radius: Chebyshev radius within which agents hear each other, at least 1.
        max_neighbours: at most this many (nearest) neighbours heard per agent.
        heads: attention heads (divides ``hidden``).
        conv_channels: channels of the two stride-2 convolutions (11×11 → 6×6 → 3×3 at r = 5; stride 1 first
            cost 4× the update time on CPU, measured in ``benchmarks/comm_cost.py``).
        num_actions: Q-values per agent.
        emit_embedding: also return the final embeddings ``(…, n, hidden)`` (for :class:`StateSummary`).
    """

    def __init__(self, view_shape=(len(FOV_CHANNELS), 11, 11), num_scalars: int = len(FOV_SCALARS),
                 hidden: int = 64, comm_rounds: int = 2, comm_radius: int = 5, max_neighbours: int = 8,
                 heads: int = 4, conv_channels: int = 32, num_actions: int = NUM_ACTIONS,
                 emit_embedding: bool = False):
        super().__init__()
        if comm_rounds < 0 or comm_radius < 1 or max_neighbours < 1:
            raise ValueError(f"need comm_rounds >= 0, comm_radius >= 1 and max_neighbours >= 1, got "
                             f"{comm_rounds}, {comm_radius} and {max_neighbours}")
        channels, size, _ = view_shape
        self.comm_radius, self.max_neighbours, self.emit_embedding = comm_radius, max_neighbours, emit_embedding
        self.conv = nn.Sequential(
            nn.Conv2d(channels, conv_channels, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(conv_channels, conv_channels, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten(),
            nn.Linear(conv_channels * ((size + 3) // 4) ** 2, hidden),
        )
        self.scalars = nn.Linear(num_scalars, hidden)
        self.encode = nn.Sequential(nn.ReLU(), nn.Linear(2 * hidden, hidden), nn.ReLU())
        self.rounds = nn.ModuleList(CommRound(hidden, heads) for _ in range(comm_rounds))
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, num_actions))

    def embed(self, view: torch.Tensor, scalars: torch.Tensor, positions: torch.Tensor,
              agent_mask: torch.Tensor | None = None) -> torch.Tensor:
        """The agents' final embeddings ``(…, n, hidden)`` (after the rounds) from the inputs of :meth:`forward`."""
        lead, n = view.shape[:-4], view.shape[-4]
        N = lead.numel()
        # channels_last: oneDNN's strided convolutions, backward above all, run faster on it (CPU, measured)
        h = self.conv(view.reshape(N * n, *view.shape[-3:]).contiguous(memory_format=torch.channels_last))
        h = h.reshape(N, n, -1)
        h = self.encode(torch.cat([h, self.scalars(scalars.reshape(N, n, -1))], -1))
        if len(self.rounds):
            mask = None if agent_mask is None else agent_mask.reshape(N, n)
            index, valid, relative = neighbours(positions.reshape(N, n, 2), self.comm_radius, self.max_neighbours, mask)
            for round_ in self.rounds:
                h = round_(h, index, valid, relative)
        return h.reshape(*lead, n, -1)

    def forward(self, view: torch.Tensor, scalars: torch.Tensor, positions: torch.Tensor,
                agent_mask: torch.Tensor | None = None):
        """Q-values ``(…, n, 5)`` (and the embeddings, with ``emit_embedding``).

        Args:
            view: ``(…, n, C, S, S)`` windows, ``("agents", "observation")``.
            scalars: ``(…, n, F)``, ``("agents", "scalars")``.
            positions: ``(…, n, 2)`` long (row, col), the env's ``"positions"``.
            agent_mask: ``(…, n)`` bool, False on padding agents; None: all real.
        """
        h = self.embed(view, scalars, positions, agent_mask)
        q = self.head(h)
        return (q, h) if self.emit_embedding else q


class CommEnsemble(nn.Module):
    """The mean of the Q-values (and embeddings) of several :class:`CommQNet`: one Q-ensemble, played greedily.

    Its members are separately trained networks of one shape (:func:`~mapf_torchrl.runs.ensemble_runs` fills
    them); the mean of their outputs, unlike the mean of their weights, needs no common start. Each member runs
    its own forward, so a step costs ``len(members)`` times one network's.
    """

    def __init__(self, members):
        super().__init__()
        self.members = nn.ModuleList(members)
        self.emit_embedding = self.members[0].emit_embedding

    def forward(self, *inputs):
        outs = [member(*inputs) for member in self.members]
        if self.emit_embedding:
            return tuple(torch.stack(o).mean(0) for o in zip(*outs))
        return torch.stack(outs).mean(0)


class StateSummary(nn.Module):
    """A size-free mixer state: the mean and the max of the agents' embeddings ``(…, n, d)`` → ``(…, 2d)``."""

    def forward(self, embedding: torch.Tensor) -> torch.Tensor:
        return torch.cat([embedding.mean(-2), embedding.amax(-2)], -1)


def make_comm_actor(env, *, comm_radius: int | None = None, emit_embedding: bool = False, ensemble: int = 1,
                    **hparams) -> QValueActor:
    """A :class:`CommQNet` for a factored ``observation=fov`` env, in a ``QValueActor`` on the ``("agents", …)`` keys.

    Reads :data:`COMM_IN_KEYS`; writes ``("agents", "action_value")``, ``("agents", "action")`` and
    ``("agents", "chosen_action_value")``; masks with ``("agents", "action_mask")`` if the env emits one.
    With ``emit_embedding`` it also writes ``("agents", "embedding")`` ``(*B, n, hidden)`` and, through
    :class:`StateSummary`, ``"comm_state"`` ``(*B, 2·hidden)``. A QMIX mixer reads ``"comm_state"`` instead of
    the env's ``"state"``: ``TensorDictModule(QMixer(state_shape=(2 * hidden,), …), in_keys=[("agents",
    "chosen_action_value"), "comm_state"], out_keys=["chosen_action_value"])``. QMixerLoss runs the actor
    before the mixer, on the sample and (target parameters) on its ``"next"``, so each finds its own state,
    and the mixer's gradient reaches the encoder. (TorchRL's QMixer still sizes its weights by ``n_agents``.)

    Args:
        env: a :class:`~mapf_torchrl.envs.MAPFEnv` with ``action_mode="factored"`` and ``observation="fov"``.
        comm_radius: default the env's ``fov_radius``.
        emit_embedding: see above.
        ensemble: more than 1: a :class:`CommEnsemble` of this many networks.
        **hparams: the other arguments of :class:`CommQNet`.
    """
    if not getattr(env, "factored", False) or ("agents", "scalars") not in env.observation_spec.keys(True):
        raise ValueError("model=comm reads observation=fov in the factored action mode (iql, vdn, qmix): "
                         f"got observation={getattr(env, 'observation', None)!r}, "
                         f"action_mode={getattr(env, 'action_mode', None)!r}")
    lead = len(env.batch_size)
    nets = [CommQNet(
        view_shape=tuple(env.observation_spec["agents", "observation"].shape[lead + 1:]),
        num_scalars=env.observation_spec["agents", "scalars"].shape[-1],
        comm_radius=env.fov_radius if comm_radius is None else comm_radius, emit_embedding=emit_embedding,
        **hparams,
    ) for _ in range(ensemble)]
    net = nets[0] if ensemble == 1 else CommEnsemble(nets)
    out_keys = [("agents", "action_value")] + ([("agents", "embedding")] if emit_embedding else [])
    module = TensorDictModule(net, in_keys=list(COMM_IN_KEYS), out_keys=out_keys)
    if emit_embedding:
        module = TensorDictSequential(module, TensorDictModule(StateSummary(), [("agents", "embedding")],
                                                               [COMM_STATE]))
    return QValueActor(
        module, spec=env.full_action_spec_unbatched, action_space="categorical",
        action_key=("agents", "action"), action_value_key=("agents", "action_value"),
        chosen_action_value_key=("agents", "chosen_action_value"),
        action_mask_key=("agents", "action_mask") if env.action_mask else None,
    ).to(env.device)
