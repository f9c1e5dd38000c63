"""The ``algo`` Hydra group: one :class:`~mapf_torchrl.algorithms.common.Algorithm` subclass per file.

A new algorithm is one file here (a subclass of :class:`Algorithm` with its loss), one line in
:data:`ALGOS` and one ``conf/algo/<name>.yaml``.
"""

from __future__ import annotations

from .common import TARGET_UPDATERS, Algorithm, Learner, make_target_updater
from .dqn import DQN
from .iql import IQL, IndependentDQNLoss
from .qmix import QMIX
from .vdn import VDN

#: ``algo.name`` → its :class:`Algorithm` class.
ALGOS: dict[str, type[Algorithm]] = {a.name: a for a in (DQN, IQL, VDN, QMIX)}


def get_algo(cfg) -> Algorithm:
    """The ``cfg.algo.name`` algorithm on ``cfg``, after checking that the rest of ``cfg`` suits it.

    Raises:
        ValueError: an unknown name, or a config the algorithm cannot train with.
    """
    name = cfg.algo.name
    if name not in ALGOS:
        raise ValueError(f"unknown algo {name!r}; choose one of {sorted(ALGOS)}")
    ALGOS[name].check(cfg)
    return ALGOS[name](cfg)


__all__ = ["ALGOS", "Algorithm", "Learner", "get_algo", "TARGET_UPDATERS", "make_target_updater", "DQN", "IQL",
           "VDN", "QMIX", "IndependentDQNLoss"]
