"""The replay buffer (the ``replay`` Hydra group: :data:`SAMPLERS`, :func:`make_replay`) and its prioritized sampler.

TorchRL's ``PrioritizedSampler`` gets a pure-torch fallback for its segment trees: TorchRL keeps the priorities of
``PrioritizedSampler`` in C++ segment trees (``torchrl._torchrl``). Where that compiled extension does not load —
it is built against one torch release, and torchrl 0.14.1 beside torch 2.13 is such a case —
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


#: ``observation=fov`` channels: all but ``others_cost_to_go`` are stored as int8 by :class:`CompactFov`
#: (``cost_to_go`` in whole steps); that one (``log_distance`` of a whole number of steps) as that number.
FOV_COST_CHANNEL, FOV_DISTANCE_CHANNEL = 2, 4


def fov_int8_channels(channels: int) -> list[int]:
    """The int8-stored channels of a ``channels``-channel window (``fov``: 8, ``fov_priority``: 9)."""
    return [c for c in range(channels) if c != FOV_DISTANCE_CHANNEL]


def encode_fov(view: torch.Tensor, radius: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``(…, C, S, S)`` float32 fov windows → int8 planes ``(…, C − 1, S, S)``, int16 distances ``(…, S, S)``."""
    planes = view[..., fov_int8_channels(view.shape[-3]), :, :].clone()
    planes[..., FOV_COST_CHANNEL, :, :] *= radius  # the cost channel comes before the distance one
    distance = torch.expm1(view[..., FOV_DISTANCE_CHANNEL, :, :].double() * 4).round_()
    return planes.round_().to(torch.int8), distance.to(torch.int16)


def decode_fov(planes: torch.Tensor, distance: torch.Tensor, radius: int) -> torch.Tensor:
    """The inverse of :func:`encode_fov`, bit for bit: the env's own float32 operations on the stored integers."""
    from .envs.observations import log_distance

    channels = planes.shape[-3] + 1
    out = planes.new_zeros(planes.shape[:-3] + (channels,) + planes.shape[-2:], dtype=torch.float32)
    out[..., fov_int8_channels(channels), :, :] = planes.to(torch.float32)
    out[..., FOV_COST_CHANNEL, :, :] /= radius
    out[..., FOV_DISTANCE_CHANNEL, :, :] = log_distance(distance.to(torch.float32))
    return out


class CompactFov(Transform):
    """The replay's exact codec of ``observation=fov`` windows: int8 planes and int16 distances, 3.6× fewer bytes.

    On ``extend`` (``inv``) each window key becomes ``key`` (int8 planes) and ``…, "observation_distance"``
    (int16); on ``sample`` (``forward``) they become the float32 windows again, equal to the env's.
    """

    def __init__(self, keys, radius: int):
        keys = [k if isinstance(k, tuple) else (k,) for k in keys]
        super().__init__(in_keys=keys, out_keys=keys, in_keys_inv=keys, out_keys_inv=keys)
        self.radius = int(radius)

    @staticmethod
    def distance_key(key: tuple) -> tuple:
        return key[:-1] + ("observation_distance",)

    def _inv_call(self, tensordict):
        present = [k for k in self.in_keys_inv if k in tensordict.keys(True)]
        out = tensordict.exclude(*present)  # a new structure: the caller's nested tensordicts stay as they were
        for key in present:
            planes, distance = encode_fov(tensordict.get(key), self.radius)
            out.set(key, planes)
            out.set(self.distance_key(key), distance)
        return out

    def forward(self, tensordict):
        for key in [k for k in self.in_keys if self.distance_key(k) in tensordict.keys(True)]:
            tensordict.set(key, decode_fov(tensordict.get(key), tensordict.get(self.distance_key(key)), self.radius))
            del tensordict[self.distance_key(key)]
        return tensordict

    _call = forward


def make_replay(c, device, compact: Transform | None = None) -> TensorDictReplayBuffer:
    """The replay buffer of the ``replay`` config ``c``: ``memory_capacity`` transitions on ``device``.

    ``compact``: the observations' codec (:class:`CompactObservations`, :class:`CompactFov`).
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
