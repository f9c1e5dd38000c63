"""The replay buffer (the ``replay`` Hydra group: :data:`SAMPLERS`, :func:`make_replay`) and its prioritized sampler.

TorchRL's ``PrioritizedSampler`` gets a pure-torch fallback for its segment trees: TorchRL keeps the priorities of ``PrioritizedSampler`` in C++ segment trees
(``torchrl._torchrl``). Where that compiled extension does not load — it is built
against one torch release, and torchrl 0.14.1 beside torch 2.13 is such a case —
:class:`PrioritizedSampler` below swaps in :class:`TensorTree`, a flat tensor with
the same four operations. Sampling, importance weights and priority updates stay
TorchRL's own code; only the data structure changes (O(N) queries instead of
O(log N), fine for the buffer sizes used here).
"""

from __future__ import annotations

import torch
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.data import PrioritizedSampler as _TorchRLPrioritizedSampler
from torchrl.envs import Transform
from torchrl.data.replay_buffers.samplers import prioritized as _prioritized


class TensorTree:
    """Flat-tensor stand-in for TorchRL's Sum/MinSegmentTree: item get/set, ``query``, ``scan_lower_bound``."""

    def __init__(self, capacity: int, reduce: str, dtype=torch.float32):
        self.reduce = reduce
        self.neutral = 0.0 if reduce == "sum" else float("inf")
        self.values = torch.full((capacity,), self.neutral, dtype=dtype)

    def __getitem__(self, index):
        return self.values[torch.as_tensor(index, dtype=torch.long)]

    def __setitem__(self, index, value) -> None:
        self.values[torch.as_tensor(index, dtype=torch.long)] = torch.as_tensor(value, dtype=self.values.dtype)

    def query(self, left: int, right: int) -> float:
        part = self.values[int(left) : int(right)]
        return float(part.sum() if self.reduce == "sum" else part.min())

    def scan_lower_bound(self, mass) -> torch.Tensor:
        """Smallest indices whose inclusive prefix sum exceeds ``mass``."""
        cumsum = self.values.to(torch.float64).cumsum(0)
        return torch.searchsorted(cumsum, torch.as_tensor(mass, dtype=torch.float64), right=True)


class PrioritizedSampler(_TorchRLPrioritizedSampler):
    """``torchrl.data.PrioritizedSampler``; uses :class:`TensorTree` when the compiled trees are missing."""

    def _init(self) -> None:
        compiled = _prioritized.SumSegmentTreeFp32 is not None and _prioritized.MinSegmentTreeFp32 is not None
        on_cuda = self._device is not None and self._device.type == "cuda"
        if compiled or on_cuda:
            return super()._init()
        dtype = torch.float64 if self.dtype in (torch.double, torch.float64) else torch.float32
        self._sum_tree = TensorTree(self._max_capacity, "sum", dtype)
        self._min_tree = TensorTree(self._max_capacity, "min", dtype)


#: ``replay.name`` → ``(replay config) -> Sampler``.
SAMPLERS = {
    "uniform": lambda c: RandomSampler(),
    "prioritized": lambda c: PrioritizedSampler(c.memory_capacity, alpha=c.alpha, beta=c.beta),
}


class CompactObservations(Transform):
    """The replay's codec for observations whose values are whole multiples of ``1 / scale`` in [0, 255].

    Stored as uint8 ``value × scale`` (on ``extend``, the inverse pass) and read back as float32
    ``stored / scale`` (on ``sample``): exact, and a quarter of float32's bytes.
    """

    def __init__(self, keys, scale: float):
        keys = list(keys)
        super().__init__(in_keys=keys, out_keys=keys, in_keys_inv=keys, out_keys_inv=keys)
        self.scale = float(scale)

    def _apply_transform(self, stored: torch.Tensor) -> torch.Tensor:
        return stored.to(torch.float32) / self.scale

    def _inv_apply_transform(self, value: torch.Tensor) -> torch.Tensor:
        return (value * self.scale).round_().to(torch.uint8)


def make_replay(c, device, compact: CompactObservations | None = None) -> TensorDictReplayBuffer:
    """The replay buffer of the ``replay`` config ``c``: ``memory_capacity`` transitions on ``device``.

    ``compact``: stores those observations as uint8 (see :class:`CompactObservations`).
    """
    if c.name not in SAMPLERS:
        raise ValueError(f"unknown replay {c.name!r}; choose one of {sorted(SAMPLERS)}")
    if c.memory_capacity < c.batch_size:
        raise ValueError(f"replay.memory_capacity={c.memory_capacity} is below replay.batch_size={c.batch_size}")
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(c.memory_capacity, device=device),
        sampler=SAMPLERS[c.name](c),
        batch_size=c.batch_size,
        priority_key="td_error",
        transform=compact,
    )
