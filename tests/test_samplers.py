"""The prioritized replay option: TorchRL's PrioritizedSampler, with pure-torch trees where the C++ ones are missing."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from mapf_torchrl.samplers import PrioritizedSampler, TensorTree


def test_tensor_tree_matches_its_definitions():
    values = torch.tensor([0.5, 0.0, 2.0, 1.5])
    s, m = TensorTree(6, "sum"), TensorTree(6, "min")
    s[torch.arange(4)] = values
    m[torch.arange(4)] = values
    assert s.query(0, 4) == 4.0 and m.query(0, 4) == 0.0 and m.query(2, 4) == 1.5
    # prefix sums 0.5, 0.5, 2.5, 4.0: the first index whose inclusive prefix exceeds the mass
    assert s.scan_lower_bound(torch.tensor([0.0, 0.49, 0.5, 2.49, 2.5, 3.99])).tolist() == [0, 0, 2, 2, 3, 3]
    assert s[torch.tensor([2])].tolist() == [2.0]


def test_sampling_follows_priorities_and_updates():
    np.random.seed(0)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(4), sampler=PrioritizedSampler(4, alpha=1.0, beta=0.4), batch_size=4000,
        priority_key="td_error",
    )
    rb.extend(TensorDict({"x": torch.arange(4)}, batch_size=[4]))
    rb.update_priority(torch.arange(4), torch.tensor([1.0, 1.0, 1.0, 7.0]))
    counts = torch.bincount(rb.sample()["x"], minlength=4).float() / 4000
    assert abs(counts[3].item() - 0.7) < 0.03 and all(abs(c - 0.1) < 0.03 for c in counts[:3].tolist())
    rb.update_priority(torch.tensor([3]), torch.tensor([1e-6]))
    counts = torch.bincount(rb.sample()["x"], minlength=4).float() / 4000
    assert counts[3].item() < 0.01


@pytest.mark.parametrize("overrides", [("algo=dqn",), ("algo=dqn", "observation=channels"), ("algo=iql",),
                                       ("algo=iql", "observation=fov", "model=comm"),
                                       ("algo=iql", "observation=fov_priority", "model=comm")],
                         ids=["seed", "channels", "distance_per_agent", "fov", "fov_priority"])
def test_replay_stores_observations_compactly_and_samples_them_exactly(overrides):
    """Planes and seed codes go in as uint8, fov windows as int8 planes (CompactFov); all come out as collected."""
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.cli import compose_config

    cfg = compose_config(*overrides, "device=cpu")
    env = B.make_env(cfg, num_envs=4, device=torch.device("cpu"))
    learner = get_algo(cfg).build(env)
    td = env.rollout(6, learner.policy, break_when_any_done=False)
    learner.extend(td)
    stored = learner.replay.storage._storage
    obs_keys = [k for k in learner.replay_keys if "observation" in (k if isinstance(k, tuple) else (k,))]
    assert obs_keys
    want = torch.int8 if any(o.startswith("observation=fov") for o in overrides) else torch.uint8
    assert all(stored[k].dtype == want for k in obs_keys)
    sample = learner.replay.sample()
    collected = td.reshape(-1)[sample["index"]]
    for k in learner.replay_keys:
        assert sample[k].dtype == collected[k].dtype and torch.equal(sample[k], collected[k]), k
