"""Planner demonstrations (``mapf_torchrl.demos``) and behaviour cloning on them (``pretrain=bc``)."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import TensorStorage

from conftest import compose_train, refused_in_process, run_cli, tiny
from mapf_torchrl.cli import compose_config
from mapf_torchrl.demos import MANIFEST, build, load_demos, plan_chunk, replay_plans


def cells(paths) -> list[list[tuple]]:
    """A plan's paths as lists of (row, col) tuples, for comparing plans."""
    return [list(map(tuple, path)) for path in paths]


def demos_cfg(out, *overrides):
    return compose_config(*overrides, f"out={out}", "progress=false", "workers=1", config_name="demos")


@pytest.fixture(scope="module")
def fov_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("fov_demos")
    cfg = demos_cfg(out, "experiment=random_mixed", "env.num_agents=3", "env.height=10", "env.width=10", "instances=20",
                    "chunk=8", "planner=cbs")
    return cfg, out, build(cfg, out)


def test_manifest_counts_and_codec_dtypes(fov_demos):
    cfg, out, manifest = fov_demos
    assert [s["instances"] for s in manifest["shards"]] == [8, 8, 4]
    assert manifest["solved"] + manifest["skipped"] == 20 and manifest["solved"] >= 18
    assert manifest["too_long"] == sum(s["too_long"] for s in manifest["shards"]) <= manifest["skipped"]
    assert manifest["transitions"] == sum(s["transitions"] for s in manifest["shards"]) > 0
    assert manifest["config"]["observation"] == "fov" and manifest["config"]["action_mode"] == "factored"
    assert json.loads((out / MANIFEST).read_text()) == manifest
    from tensordict import TensorDict

    shard = TensorDict.load_memmap(out / "shard-00000")
    assert shard["agents", "observation"].dtype == torch.int8  # binary planes as int8, not float32
    assert shard["agents", "observation_distance"].dtype == torch.int16
    assert shard["next", "done"].dtype == torch.bool


def test_replay_reaches_the_planners_sum_of_costs(fov_demos):
    """Each solved plan replays through the env to its SOC (checked inside); a wrong SOC is an error."""
    cfg, out, manifest = fov_demos
    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances

    instances = draw_instances(B.make_source(cfg.env, "train"), 8, torch.Generator().manual_seed(cfg.seed))
    plans = plan_chunk(instances, cfg)
    solved = [k for k, p in enumerate(plans) if p.solved]
    keys = [tuple(k) if isinstance(k, list) else k for k in manifest["keys"]]
    data = replay_plans(cfg, [instances[k] for k in solved], [plans[k] for k in solved], keys)
    # One transition per step of each plan (its makespan), the last of each episode done.
    assert len(data) == sum(plans[k].makespan for k in solved) == manifest["shards"][0]["transitions"]
    assert int(data["next", "done"].sum()) == len(solved)
    import dataclasses

    wrong = dataclasses.replace(plans[solved[0]], sum_of_costs=plans[solved[0]].sum_of_costs + 1)
    with pytest.raises(RuntimeError, match="replays to SOC"):
        replay_plans(cfg, [instances[solved[0]]], [wrong], keys)


def test_load_decodes_what_the_env_emitted(fov_demos):
    cfg, out, manifest = fov_demos
    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances

    rb, held, _ = load_demos(out, cfg, holdout=0.25)
    assert len(rb) + len(held) == manifest["transitions"]
    sample = rb.sample(4)
    assert sample["agents", "observation"].dtype == torch.float32 and ("agents", "observation_distance") not in \
        sample.keys(True)
    # The first shard's transitions, replayed again here, equal the stored ones after decoding.
    instances = draw_instances(B.make_source(cfg.env, "train"), 8, torch.Generator().manual_seed(cfg.seed))
    plans = plan_chunk(instances, cfg)
    solved = [k for k, p in enumerate(plans) if p.solved]
    keys = [tuple(k) if isinstance(k, list) else k for k in manifest["keys"]]
    fresh = replay_plans(cfg, [instances[k] for k in solved], [plans[k] for k in solved], keys)
    stored = rb.storage._storage[: len(fresh)]
    decoded = rb._transform(stored.clone())
    for key in keys:
        scale = cfg.reward_scale if key[-1] == "reward" else 1  # the rewards as the learner sees them
        assert torch.equal(decoded[key], fresh[key] * scale), key
    # Copied into memory: the buffer never writes into (nor keeps open) the demonstrations on disk.
    assert not rb.storage._storage.is_memmap()
    shard = TensorDict.load_memmap(out / manifest["shards"][0]["name"])
    assert torch.equal(shard[: len(fresh)][("next", "agents", "reward")], fresh[("next", "agents", "reward")])


def test_memmap_storage_reads_the_shards_in_place_as_the_memory_copy(fov_demos):
    """demos.storage=memmap: the same buffer as the memory copy, row for row and sample for sample, never written."""
    from mapf_torchrl.demos import ShardStorage

    cfg, out, manifest = fov_demos
    in_memory, on_disk = cfg.copy(), cfg.copy()
    in_memory.demos.storage, on_disk.demos.storage = "memory", "memmap"
    memory, held, _ = load_demos(out, in_memory, holdout=0.1)
    mapped, mapped_held, _ = load_demos(out, on_disk, holdout=0.1)
    assert isinstance(mapped.storage, ShardStorage) and len(mapped) == len(memory) < manifest["transitions"]
    assert (mapped_held == held).all()
    copy = memory.storage._storage
    n = len(copy)
    sizes = [s["transitions"] for s in manifest["shards"] if s["transitions"]]
    assert len(sizes) == 3 and n > sizes[0] + sizes[1]  # indices in all three shards
    for index in (0, n - 1, -1, slice(2, sizes[0] + 5), torch.tensor([[n - 1, 0], [sizes[0], sizes[0] - 1]]),
                  torch.randperm(n), slice(3, 3)):
        rows = mapped.storage.get(index)
        assert rows["agents"].batch_size == copy[index]["agents"].batch_size and (rows == copy[index]).all(), index
    with pytest.raises(IndexError):
        mapped.storage.get(n)  # the held-out rows are not the buffer's
    for seed in range(3):
        torch.manual_seed(seed)
        a = memory.sample(16)
        torch.manual_seed(seed)
        assert (mapped.sample(16) == a).all()
    assert a["agents", "observation"].dtype == torch.float32  # decoded, the rewards scaled, as from memory
    with pytest.raises(RuntimeError, match="read-only"):
        mapped.extend(a)
    # the rewards are scaled as they are read, never on disk
    stored = TensorDict.load_memmap(out / manifest["shards"][0]["name"])["next", "agents", "reward"][:4]
    read = mapped._transform(mapped.storage.get(slice(0, 4)))["next", "agents", "reward"]
    assert torch.equal(read, stored * cfg.reward_scale) and not torch.equal(read, stored)


def test_auto_storage_reads_in_place_what_takes_over_half_the_memory_available(fov_demos, monkeypatch):
    from mapf_torchrl import demos
    from mapf_torchrl.demos import ShardStorage

    cfg, out, manifest = fov_demos
    assert cfg.demos.storage == "auto"
    size = sum(TensorDict.load_memmap(out / s["name"]).bytes() for s in manifest["shards"])
    for free, kind in ((2 * size + 2, TensorStorage), (2 * size - 2, ShardStorage), (None, TensorStorage)):
        monkeypatch.setattr(demos, "available_memory", lambda free=free: free)
        rb, _, _ = load_demos(out, cfg)
        assert type(rb.storage) is kind, free
    assert demos.available_memory() is None or demos.available_memory() > 0  # this machine's


def test_dirs_of_several_agent_counts_load_as_one_ensemble(fov_demos, tmp_path):
    """demos.path=[3 agents, 5 agents]: each sample is one count's, drawn by its share; accuracy spans both."""
    _, out, manifest = fov_demos
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.demos import DemoEnsemble
    from mapf_torchrl.pretrain import bc_accuracy

    five = tmp_path / "five"
    more = build(demos_cfg(five, *cfg_overrides(), "env.num_agents=5", "instances=8", "seed=3"), five)
    train_cfg = compose_train(*train_cfg_overrides(out, five))
    rb, held, first = load_demos(train_cfg.demos.path, train_cfg, holdout=0.25)
    assert isinstance(rb, DemoEnsemble) and rb.agents == [3, 5] and first == manifest
    assert [len(h) for h in held] == [round(0.25 * manifest["transitions"]), round(0.25 * more["transitions"])]
    assert len(rb) == sum(rb.sizes) == manifest["transitions"] + more["transitions"] - sum(len(h) for h in held)
    torch.manual_seed(0)
    counts = [rb.sample(4)["agents", "observation"].shape[1] for _ in range(200)]
    share = rb.sizes[1] / len(rb)
    assert set(counts) == {3, 5} and abs(counts.count(5) / 200 - share) < 0.12
    assert rb.sample(4)["agents", "observation"].dtype == torch.float32  # decoded, as from one buffer
    _, kept, _ = load_demos(five, train_cfg, holdout=0.25)
    actor = get_algo(train_cfg).make_actor(B.make_env(train_cfg, num_envs=1))
    n3, n5 = (len(h) * k for h, k in zip(held, (3, 5)))  # agent rows: the accuracy is per agent
    both = (bc_accuracy(actor, held[0]) * n3 + bc_accuracy(actor, kept) * n5) / (n3 + n5)
    assert bc_accuracy(actor, held) == pytest.approx(both)
    with pytest.raises(ValueError, match=r"^demos.ratio=0.5 mixes demonstrations .* env.num_agents=3 agents, "
                                         r"demos.path=.* has 3, 5$"):
        load_demos(train_cfg.demos.path, compose_train(*train_cfg_overrides(out, five), "demos.ratio=0.5"))


def test_a_dir_listed_twice_is_sampled_twice_as_often(fov_demos):
    """demos.path=[a, a]: a's transitions are in the buffer twice, so a weighs double beside other dirs."""
    _, out, manifest = fov_demos
    train_cfg = compose_train(*train_cfg_overrides(out, out), "demos.storage=memory")
    rb, _, _ = load_demos(train_cfg.demos.path, train_cfg)
    rows, n = rb.storage._storage, manifest["transitions"]
    assert len(rb) == 2 * n and (rows[:n] == rows[n:]).all()


def train_cfg_overrides(*paths):
    return ("experiment=random_mixed", "env.num_agents=3", "pretrain=bc", f"demos.path=[{','.join(map(str, paths))}]")


def test_resume_appends_where_it_stopped_and_is_deterministic(fov_demos, tmp_path):
    cfg, out, manifest = fov_demos
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    # as if stopped after the first shard, by a process that listed the keys in another order
    cut = {**manifest, "shards": manifest["shards"][:1], "keys": manifest["keys"][::-1]}
    cut.update({k: cut["shards"][0][k] for k in ("transitions", "solved")},
               skipped=8 - cut["shards"][0]["solved"], planner_seconds=cut["shards"][0]["planner_seconds"])
    (copy / MANIFEST).write_text(json.dumps(cut))
    (copy / "shard-00001" / "next").rename(copy / "garbage")  # a half-written shard the stop left behind
    again = build(demos_cfg(copy, *cfg_overrides()), copy)
    assert [s["hashes"] for s in again["shards"]] == [s["hashes"] for s in manifest["shards"]]
    assert again["transitions"] == manifest["transitions"]
    a, _, _ = load_demos(out, cfg)
    b, _, _ = load_demos(copy, cfg)
    assert (a.storage._storage == b.storage._storage).all()
    with pytest.raises(ValueError, match="another seed"):
        build(demos_cfg(copy, *cfg_overrides(), "seed=1"), copy)


@pytest.fixture(scope="module")
def dagger_round(fov_demos, tmp_path_factory):
    """One DAgger round of the shipped model (it reads fov views of any map) on top of ``fov_demos``."""
    _, base, _ = fov_demos
    out = tmp_path_factory.mktemp("dagger")
    cfg = demos_cfg(out, *cfg_overrides()[:-3], "instances=8", "chunk=8", "planner=cbs", "seed=1",
                    "dagger.policy=pretrained", f"dagger.base={base}")
    return cfg, out, build(cfg, out)


def test_dagger_plans_from_configurations_the_policy_reached(fov_demos, dagger_round):
    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances, policy_of
    from mapf_torchrl.envs.instances import InstancePool, instance_hash
    from mapf_torchrl.evaluation import greedy_rollout

    cfg, out, manifest = dagger_round
    assert manifest["dagger"] == {"policy": "pretrained", "base": str(fov_demos[1].resolve())}
    assert manifest["policy_seconds"] == manifest["shards"][0]["policy_seconds"] > 0  # apart from the planner's
    drawn = draw_instances(B.make_source(cfg.env, "train"), 8, torch.Generator().manual_seed(1))
    env = B.make_env(cfg, num_envs=8, seed=0, source=InstancePool(drawn, sequential=True, pad=True))
    rollout, _ = greedy_rollout(policy_of(cfg, env), env)
    done = rollout["next", "done"].squeeze(-1)
    planned = manifest["shards"][0]["hashes"]
    later, seen = 0, []
    for b, inst in enumerate(drawn):  # each planned start is a configuration of b's episode, before its last step
        steps = int(done[b].long().argmax()) + 1 if bool(done[b].any()) else done.shape[1]
        reached = rollout["positions"][b, :steps]
        hashes = instance_hash(torch.as_tensor(inst.grid).expand(steps, *inst.grid.shape), reached,
                               torch.as_tensor(inst.goals).expand(steps, *inst.goals.shape)).tolist()
        assert planned[b] in hashes
        later += hashes.index(planned[b]) > 0
        if hashes.count(planned[b]) == 1 and hashes.index(planned[b]) > 0:
            # reached once, after a step that moved someone: the previous-cells plane tells it from a reset
            seen.append(rollout[b, hashes.index(planned[b])])
    assert later >= 6, "t = 0 only where an episode lasts one step"
    # Each instance's first stored step is the state the policy saw there, history planes included, not a
    # fresh reset's. (An agent that waits in place repeats a configuration: those are left out above.)
    assert manifest["solved"] == 8 and len(seen) >= 4
    rb, _, _ = load_demos(out, cfg)
    stored = rb._transform(rb.storage._storage[: manifest["transitions"]].clone())
    for state in seen:
        same = torch.ones(len(stored), dtype=torch.bool)
        for key in [("agents", "observation"), ("agents", "scalars")]:
            same &= (stored[key] == state[key]).flatten(1).all(1)
        assert same.any(), "no stored step shows the policy's own observation there"


def test_dagger_round_loads_with_the_rounds_it_aggregates(fov_demos, dagger_round, tmp_path):
    cfg, out, manifest = dagger_round
    base_cfg, base, base_manifest = fov_demos
    rb, held, top = load_demos(out, base_cfg, holdout=0.25)
    assert top == manifest and 0 < manifest["transitions"]
    assert len(rb) + len(held) == manifest["transitions"] + base_manifest["transitions"]
    alone, _, _ = load_demos(base, base_cfg)
    # its own transitions first, the base's last: what is held out comes from the base
    assert torch.equal(held["agents", "action"], alone.storage._storage[len(alone) - len(held):]["agents", "action"])
    other = tmp_path / "other"
    shutil.copytree(base, other)
    edited = {**base_manifest, "config": {**base_manifest["config"], "heuristic": "none"}}
    (other / MANIFEST).write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="^dagger.base=.*another config"):
        build(demos_cfg(tmp_path / "d", *cfg_overrides(), "seed=1", "dagger.policy=pretrained",
                        f"dagger.base={other}"), tmp_path / "d")


def test_overrun_keeps_the_plans_a_policys_moves_push_past_max_steps(tmp_path):
    """``dagger.overrun=true``: a plan that fits in ``env.max_steps`` on its own is kept even where the policy's
    moves before it end the episode first; the replay runs on past the limit to the plan's SOC (checked inside)."""
    short = ("experiment=random_mixed", "env.num_agents=6", "env.height=8", "env.width=8", "env.max_steps=8",
             "instances=12", "chunk=12", "planner=cbs", "planner_time_limit=2", "seed=3", "dagger.policy=pretrained")
    plain = build(demos_cfg(tmp_path / "plain", *short), tmp_path / "plain")
    overrun = build(demos_cfg(tmp_path / "overrun", *short, "dagger.overrun=true"), tmp_path / "overrun")
    assert overrun["dagger"]["overrun"] is True and "overrun" not in plain["dagger"]
    assert overrun["shards"][0]["hashes"] == plain["shards"][0]["hashes"]  # the same states were drawn
    assert overrun["solved"] > plain["solved"] and overrun["transitions"] > plain["transitions"]
    # the same plans (cached): what overrun keeps is what the plain round skipped as too long
    assert plain["too_long"] - overrun["too_long"] == overrun["solved"] - plain["solved"]
    rb, _, _ = load_demos(tmp_path / "overrun", compose_train(*short[:5]))
    assert len(rb) == overrun["transitions"]
    with pytest.raises(ValueError, match="another dagger"):
        build(demos_cfg(tmp_path / "overrun", *short), tmp_path / "overrun")


def test_dagger_round_of_a_joint_dqn_run(trained_run, tmp_path):
    """The seed's centralized design: its joint actions are decoded into the per-agent moves the replay plays."""
    out = tmp_path / "joint"
    cfg = demos_cfg(out, "experiment=random_10x10", "instances=6", "chunk=6", "planner=cbs",
                    f"dagger.policy={trained_run.run_dir}")
    manifest = build(cfg, out)  # each replay is checked against its plan's SOC inside
    assert manifest["config"]["action_mode"] == "joint" and manifest["solved"] >= 5 and manifest["transitions"] > 0
    rb, _, _ = load_demos(out, compose_train("experiment=random_10x10"))
    assert len(rb) == manifest["transitions"]


def test_delta_keeps_the_step_before_the_largest_rise_of_the_takeover_soc():
    from mapf_torchrl.demos import first_loop, takeover_soc, worst_step
    from mapf_torchrl.planners.plan import Plan

    assert worst_step([0, 3, 6, 9], [20, 20, 24, 25]) == 3
    assert worst_step([0, 4, 8], [10, 12, 14]) == 0  # ties: the first
    assert worst_step([0, 3, 6, 9], [20, None, 23, 26]) == 6  # a missing plan leaves its pairs out
    assert worst_step([0, 3, 6], [20, 20, 20]) is None and worst_step([0], [20]) is None  # nothing lost
    assert worst_step([0, 3, None], [20, 20, 22]) == 3  # the rise to the episode's own SOC counts
    # agent 0 stays on the goal it reached at step 2; agent 1 needs 3 more moves after step 5
    plan = Plan("optimal", "cbs", "", 0.0, 3, 3, [[(1, 1)], [(0, 0), (0, 1), (0, 2), (0, 3)]])
    assert takeover_soc(plan, 5, [2, 0]) == 2 + (5 + 3)
    assert takeover_soc(Plan("timeout", "cbs", "", 1.0), 5, [2, 0]) is None
    a, b, c, d, e = [0, 0], [0, 1], [1, 1], [2, 1], [2, 2]
    episodes = torch.tensor([[a, b, a, b, a],  # step 3 repeats step 1 and its previous step
                             [a, b, c, d, e],  # no loop
                             [a, b, a, c, d],  # a revisited from another cell: not a loop
                             [a, a, b, c, c]]).unsqueeze(2)  # waiting where it started: as its start
    assert first_loop(episodes).tolist() == [3, 5, 5, 1]


def test_delta_states_skip_only_episodes_the_policy_solved_at_the_optimum():
    """``dagger.states=delta``: an episode is left out only where the policy lost nothing (by the theorem that the
    SOC of a takeover at the start is the optimum), never where it failed; the others restart where it played."""
    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import dagger_instances, draw_instances, policy_episodes, policy_of
    from mapf_torchrl.envs.instances import InstancePool
    from mapf_torchrl.evaluation import greedy_rollout

    cfg = demos_cfg("unused", "experiment=random_mixed", "env.num_agents=6", "env.height=10", "env.width=10",
                    "planner=cbs", "planner_time_limit=2", "dagger.policy=pretrained", "dagger.states=delta",
                    "dagger.candidates=3")
    drawn = draw_instances(B.make_source(cfg.env, "train"), 12, torch.Generator().manual_seed(0))
    env = B.make_env(cfg, num_envs=len(drawn), seed=0, source=InstancePool(drawn, sequential=True, pad=True))
    actor = policy_of(cfg, env)
    reached, prefixes, plans = dagger_instances(cfg, drawn, policy_episodes(cfg, drawn, actor), torch.Generator())
    rollout, final = greedy_rollout(actor, env)
    optimum = [p.sum_of_costs for p in plan_chunk(drawn, cfg)]
    kept = [k for k, prefix in enumerate(prefixes) if prefix is not None]
    # the plans it made are those of the kept configurations (CBS: each at that configuration's optimum)
    replanned = plan_chunk([reached[k] for k in kept], cfg)
    assert [plans[k].sum_of_costs for k in kept] == [p.sum_of_costs for p in replanned]
    assert all(plans[k] is None for k in range(len(drawn)) if k not in kept)
    solved = final["terminated"].squeeze(-1).tolist()
    soc = final["arrival_step"].sum(-1).tolist()
    for k, prefix in enumerate(prefixes):
        if prefix is None:
            assert solved[k] and soc[k] == optimum[k], k
        else:
            assert (reached[k].starts == rollout["positions"][k, len(prefix)].numpy()).all()
            assert torch.equal(prefix, rollout["agents", "action"][k, : len(prefix)])
    kinds = {prefix is None for prefix in prefixes}
    assert kinds == {True, False} and not all(solved), (solved, [p is None for p in prefixes])


@pytest.mark.parametrize("algo", ["dqn", "iql", "vdn", "qmix"])
def test_replay_keys_come_in_one_order(algo):
    """Sorted, not the loss's set order, which string hashing changes from one process to the next."""
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.algorithms.common import key_order

    cfg = compose_train(f"algo={algo}")
    keys = get_algo(cfg).build(B.make_env(cfg, num_envs=2)).replay_keys
    assert keys == key_order(keys) and len(set(keys)) == len(keys)


class ScalarLog:
    """A logger stand-in: ``scalars[(name, step)]`` is what was logged."""

    def __init__(self):
        self.scalars = {}

    def log_scalar(self, name, value, step):
        self.scalars[(name, step)] = value


def cfg_overrides():
    return ("experiment=random_mixed", "env.num_agents=3", "env.height=10", "env.width=10", "instances=20", "chunk=8",
            "planner=cbs")


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_bc_clones_the_expert_on_a_fixed_instance(tmp_path, precision):
    """The seed's 2-agent instance, joint dqn: behaviour cloning reaches every expert action (CBS's, optimal).

    bf16 autocasts the forward pass only: the weights it trains stay float32.
    """
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.pretrain import bc_accuracy, bc_pretrain

    out = tmp_path / "seed2"
    build(demos_cfg(out, "env=seed_2", "instances=1", "planner=cbs"), out)
    cfg = compose_train("env=seed_2", "pretrain=bc", f"demos.path={out}", "pretrain.steps=300",
                        "pretrain.batch_size=16", "pretrain.log_interval=300", f"pretrain.precision={precision}")
    torch.manual_seed(0)
    learner = get_algo(cfg).build(B.make_env(cfg, num_envs=1))
    demos, held, manifest = load_demos(out, cfg)
    assert held is None and len(demos) == manifest["transitions"] > 0
    logger = ScalarLog()
    every = demos._transform(demos.storage._storage[:].clone())  # all of them, decoded
    before = bc_accuracy(learner.actor, every)
    stats = bc_pretrain(cfg, learner, demos, None, logger)
    assert bc_accuracy(learner.actor, every) == 1.0 > before
    assert stats["accuracy"] == logger.scalars[("pretrain/accuracy", 300)] == 1.0
    assert {p.dtype for p in learner.actor.parameters()} == {torch.float32}


def test_bf16_step_autocasts_the_forward_pass_only(tmp_path):
    """pretrain.precision=bf16 on a per-agent comm net: the same weights and batch give a loss within bfloat16's
    rounding of float32's but not equal to it (the forward ran in bfloat16), and float32 gradients."""
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.pretrain import bc_step

    out = tmp_path / "fov"
    build(demos_cfg(out, "env=tiny_4x4", "env.num_agents=2", "observation=fov", "algo=iql", "model=comm",
                    "instances=4", "planner=cbs"), out)
    cfg = compose_train("env=tiny_4x4", "env.num_agents=2", "observation=fov", "algo=iql", "model=comm",
                        "pretrain=bc", f"demos.path={out}", "lr=0")
    torch.manual_seed(0)
    learner = get_algo(cfg).build(B.make_env(cfg, num_envs=1))
    demos, _, _ = load_demos(out, cfg)
    batch = demos.sample(32)
    losses = {}
    for precision in ("fp32", "bf16"):  # lr=0: the second step sees the first's weights
        loss, logits, _ = bc_step(learner, batch.clone(), precision)
        losses[precision] = float(loss.detach())
        assert logits.dtype == torch.float32
        assert all(p.grad is None or p.grad.dtype == torch.float32 for p in learner.actor.parameters())
    assert losses["bf16"] != losses["fp32"]
    assert losses["bf16"] == pytest.approx(losses["fp32"], rel=2e-2)


def test_cosine_schedule_decays_the_rate_and_restores_it_for_rl(tmp_path):
    """pretrain.schedule=cosine: the logged rate falls from lr towards 0; the optimizer leaves BC at lr again."""
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.pretrain import bc_pretrain

    out = tmp_path / "seed2"
    build(demos_cfg(out, "env=seed_2", "instances=1", "planner=cbs"), out)
    for schedule in ("constant", "cosine"):
        cfg = compose_train("env=seed_2", "pretrain=bc", f"demos.path={out}", "pretrain.steps=8",
                            "pretrain.batch_size=4", "pretrain.log_interval=4", f"pretrain.schedule={schedule}",
                            "lr=0.002")
        learner = get_algo(cfg).build(B.make_env(cfg, num_envs=1))
        demos, _, _ = load_demos(out, cfg)
        logger = ScalarLog()
        bc_pretrain(cfg, learner, demos, None, logger)
        rates = [logger.scalars[("pretrain/lr", step)] for step in (4, 8)]
        if schedule == "constant":
            assert rates == [0.002, 0.002]
        else:  # the rate of step s is lr * (1 + cos(pi (s - 1) / steps)) / 2
            assert rates == pytest.approx([0.001 * (1 + math.cos(math.pi * s / 8)) for s in (3, 7)])
        assert [g["lr"] for g in learner.optim.param_groups] == [0.002] * len(learner.optim.param_groups)


def test_bc_time_limit_stops_cloning_and_runs_the_cosine_over_the_seconds(tmp_path, monkeypatch):
    """pretrain.time_limit_s: a fake clock ticking 1 s per reading; the schedule follows the seconds, not the steps."""
    from mapf_torchrl import builders as B
    from mapf_torchrl import pretrain
    from mapf_torchrl.algorithms import get_algo

    out = tmp_path / "seed2"
    build(demos_cfg(out, "env=seed_2", "instances=1", "planner=cbs"), out)
    cfg = compose_train("env=seed_2", "pretrain=bc", f"demos.path={out}", "pretrain.steps=1000",
                        "pretrain.batch_size=4", "pretrain.log_interval=4", "pretrain.schedule=cosine",
                        "pretrain.time_limit_s=10", "lr=0.002")
    learner = get_algo(cfg).build(B.make_env(cfg, num_envs=1))
    demos, _, _ = load_demos(out, cfg)
    ticks = iter(range(10**6))
    monkeypatch.setattr(pretrain, "_clock", lambda: float(next(ticks)))
    logger = ScalarLog()
    stats = pretrain.bc_pretrain(cfg, learner, demos, None, logger)
    # Readings: 0 at the start, then one before each step (1 .. 9 pass, 10 stops), and one at the end.
    assert stats["steps"] == 9 and stats["seconds"] == 11.0
    logged = sorted(step for key, step in logger.scalars if key == "pretrain/lr")
    assert logged == [4, 8, 9]  # every log_interval, and the last step taken
    # Step s starts at second s of 10: the rate is lr (1 + cos(pi s / 10)) / 2, far below the steps' schedule.
    assert [logger.scalars[("pretrain/lr", s)] for s in logged] == pytest.approx(
        [0.001 * (1 + math.cos(math.pi * s / 10)) for s in logged])
    assert [g["lr"] for g in learner.optim.param_groups] == [0.002] * len(learner.optim.param_groups)


def test_margin_term_by_hand():
    from mapf_torchrl.algorithms.dqfd import margin_term

    q = torch.tensor([[2.0, 1.0, 0.0], [2.0, 1.5, 0.0], [1.0, 2.0, 0.0]])
    expert = torch.tensor([0, 0, 0])
    # Expert ahead by 1.0 >= 0.8: zero; ahead by 0.5: 1.5 + 0.8 - 2.0 = 0.3; behind by 1.0: 2.0 + 0.8 - 1.0 = 1.8.
    assert torch.allclose(margin_term(q, expert, 0.8), torch.tensor([0.0, 0.3, 1.8]))
    assert torch.equal(margin_term(q, expert, 0.0), torch.tensor([0.0, 0.0, 1.0]))


def test_train_with_bc_then_dqfd_smoke(fov_demos, tmp_path):
    """demos, then pretrain=bc, then RL with demonstrations in every batch and the large-margin term."""
    cfg, out, _ = fov_demos
    from mapf_torchrl.train import train

    result = train(compose_train("experiment=random_mixed", "env.num_agents=3", "env.height=10", "env.width=10",
                                 "pretrain=bc", f"demos.path={out}", "pretrain.steps=4", "pretrain.log_interval=2",
                                 "demos.ratio=0.5", "demos.ratio_final=0.25", "demos.decay_frames=512",
                                 *tiny("total_frames=1024", "env.num_envs=16", "gif=false", "model.comm_rounds=1")),
                   tmp_path)
    assert result["pretrain_steps"] == 4 and result["demo_transitions"] > 0 and result["pretrain_s"] > 0
    assert [p["frames"] for p in result["curve"]][0] == 0, "the cloned policy is evaluated before RL"
    scalars = tmp_path / "logs" / "metrics" / "scalars"
    margin = [float(line.split(",")[1]) for line in (scalars / "train" / "loss_margin.csv").read_text().split()]
    assert margin and all(m >= 0 for m in margin) and any(m > 0 for m in margin)
    assert (scalars / "eval" / "demo_accuracy.csv").is_file() and (scalars / "pretrain" / "accuracy.csv").is_file()


def test_demo_ratio_decays_linearly():
    from mapf_torchrl.train import demo_ratio

    cfg = compose_train("demos.ratio=0.5", "demos.ratio_final=0.1", "demos.decay_frames=1000")
    assert [round(demo_ratio(cfg, f), 6) for f in (0, 500, 1000, 5000)] == [0.5, 0.3, 0.1, 0.1]
    assert demo_ratio(compose_train("demos.ratio=0.5"), 10**6) == 0.5


@pytest.mark.parametrize("args,needle", [
    (["env=seed_2", "instances=2"], "out=<demonstrations dir> is required"),
    (["env=seed_2", "planner=astar", "out={tmp}/d"], "planner=astar"),
    (["env=seed_2", "fallback=astar", "out={tmp}/d"], "fallback=astar"),
    (["env=pogema", "env.set=puzzles", "out={tmp}/d"], "never from the benchmark's"),
    (["env=seed_2", "dagger.policy=pretrained", "out={tmp}/d"], "dagger.policy=pretrained plays observation=fov"),
    (["env=seed_2", "dagger.policy={tmp}/nowhere", "out={tmp}/d"], "dagger.policy="),
    (["env=seed_2", "dagger.base={tmp}", "out={tmp}/d"], "give dagger.policy=<run dir> too"),
    (["env=seed_2", "dagger.policy=pretrained", "dagger.base={tmp}", "out={tmp}/d"], "dagger.base="),
    (["env=seed_2", "dagger.states=delta", "out={tmp}/d"], "dagger.states=delta picks states a policy reaches"),
    (["env=seed_2", "dagger.states=worst", "out={tmp}/d"], "dagger.states"),
    (["env=seed_2", "dagger.candidates=1", "out={tmp}/d"], "dagger.candidates"),
    (["env=seed_2", "dagger.overrun=true", "out={tmp}/d"], "dagger.overrun=true keeps plans from states a policy"),
    (["env=seed_2", "planner=shielded", "out={tmp}/d"], "planner=shielded plays a policy through the PIBT shield"),
    (["env=seed_2", "teacher=pretrained", "out={tmp}/d"], "teacher=pretrained is the policy of planner=shielded"),
    (["env=seed_2", "planner=shielded", "teacher=pretrained", "out={tmp}/d"], "use a factored algo"),
    (["env=seed_2", "algo=iql", "planner=shielded", "teacher=pretrained", "out={tmp}/d"],
     "teacher=pretrained plays observation=fov"),
])
def test_demos_bad_input_is_one_error_line(args, needle, tmp_path):
    args = [a.format(tmp=tmp_path) for a in args]
    proc = run_cli("demos", *args, cwd=tmp_path, check=False) if "instances=2" in args else \
        refused_in_process("demos", *args, cwd=tmp_path)  # refused before Hydra: the first case runs the real CLI
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert proc.returncode != 0 and len(errors) == 1 and needle in errors[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "d" / MANIFEST).exists()


def test_training_on_demos_that_do_not_fit_is_an_error(fov_demos, tmp_path):
    from mapf_torchrl.config import validate

    cfg, out, _ = fov_demos
    with pytest.raises(ValueError, match=r"^demos.path=.*nowhere: no such directory"):
        validate(compose_train("pretrain=bc", f"demos.path={tmp_path / 'nowhere'}"))
    with pytest.raises(ValueError, match=r"^pretrain=bc learns from demonstrations: give demos.path"):
        validate(compose_train("pretrain=bc"))
    with pytest.raises(ValueError, match=r"^demos.ratio=1.5: must be in \[0, 1\]"):
        validate(compose_train(f"demos.path={out}", "demos.ratio=1.5"))
    with pytest.raises(ValueError, match=r"^demos.ratio=0.25 samples demonstrations: give demos.path"):
        validate(compose_train("demos.ratio=0.25"))
    with pytest.raises(ValueError, match=r"needs replay=uniform and n_steps=1, got replay=prioritized"):
        validate(compose_train(f"demos.path={out}", "demos.ratio=0.25", "replay=prioritized"))
    from mapf_torchrl.train import train

    with pytest.raises(ValueError, match=r"lacks \[\('next', 'reward'\)\], which algo=vdn's loss reads"):
        train(compose_train("experiment=random_mixed", "algo=vdn", "env.num_agents=3", "env.height=10",
                            "env.width=10", f"demos.path={out}", "demos.ratio=0.25", *tiny("gif=false")), tmp_path)
    with pytest.raises(ValueError, match=r"was made with observation=fov \(this run: distance\)"):
        load_demos(out, compose_train("experiment=random_10x10", "algo=iql"))


def test_a_delta_round_plans_each_candidate_once_and_times_it_as_planning(tmp_path, monkeypatch):
    """The kept configurations' plans are the candidates' own, replayed to their SOC, not planned again."""
    from mapf_torchrl import demos

    calls = []
    plan_chunk = demos.plan_chunk
    monkeypatch.setattr(demos, "plan_chunk", lambda instances, cfg: calls.append(len(instances)) or plan_chunk(
        instances, cfg))
    cfg = demos_cfg(tmp_path, *cfg_overrides()[:-3], "instances=8", "chunk=8", "planner=cbs", "seed=1",
                    "dagger.policy=pretrained", "dagger.states=delta", "dagger.candidates=3")
    manifest = build(cfg, tmp_path)
    assert len(calls) == 1 and 8 < calls[0] <= 24  # one call, for up to 3 candidates of each of the 8 episodes
    assert manifest["solved"] + manifest["undegraded"] <= 8 and manifest["transitions"] > 0
    assert manifest["planner_seconds"] > 0 and manifest["policy_seconds"] > 0


def test_plan_chunk_runs_as_a_ray_task(tmp_path):
    """The README's Ray command on a local Ray: each chunk's plans as the direct call makes them (own caches)."""
    ray = pytest.importorskip("ray")
    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances

    cfg = demos_cfg("unused", *cfg_overrides(), f"cache_dir={tmp_path / 'ray'}")
    instances = draw_instances(B.make_source(cfg.env, "train"), 6, torch.Generator().manual_seed(0))
    chunks = [instances[:3], instances[3:]]
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        remote = [p for part in ray.get([ray.remote(plan_chunk).remote(chunk, cfg) for chunk in chunks]) for p in part]
    finally:
        ray.shutdown()
    direct = plan_chunk(instances, demos_cfg("unused", *cfg_overrides(), f"cache_dir={tmp_path / 'here'}"))
    assert all(p.solved for p in direct) and any((tmp_path / "ray").iterdir())
    assert [(p.algorithm, p.sum_of_costs, cells(p.paths)) for p in remote] == [
        (p.algorithm, p.sum_of_costs, cells(p.paths)) for p in direct]


@pytest.mark.parametrize("planner", ["prioritized", "prioritized_farthest"])
def test_prioritized_teachers_plan_their_first_agents_as_if_alone(tmp_path, planner):
    """planner=prioritized plans in index order, planner=prioritized_farthest the furthest from its goal first (ties
    by index): the first k agents of that order move as if the others were absent, and every plan replays through
    the env (build checks its SOC)."""
    import numpy as np

    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances
    from mapf_torchrl.envs.grid import Instance, bfs_distance_map
    from mapf_torchrl.planners import farthest_first

    overrides = ("experiment=random_mixed", "env.num_agents=5", "env.height=10", "env.width=10", "env.density=0.2",
                 f"planner={planner}", f"cache_dir={tmp_path / 'cache'}")
    cfg = demos_cfg(tmp_path / "d", *overrides, "instances=8", "chunk=8")
    instances = draw_instances(B.make_source(cfg.env, "train"), 8, torch.Generator().manual_seed(cfg.seed))
    plans = plan_chunk(instances, cfg)
    solved = [(inst, plan) for inst, plan in zip(instances, plans) if plan.solved]
    assert len(solved) >= 6 and {plan.algorithm for _, plan in solved} == {planner}
    if planner == "prioritized":
        orders = [np.arange(inst.num_agents) for inst, _ in solved]
    else:
        orders = [farthest_first(inst) for inst, _ in solved]
        assert any(list(order) != sorted(order) for order in orders)  # not the index order on these instances
        for (inst, _), order in zip(solved, orders):
            to_go = [bfs_distance_map(inst.grid, inst.goals[a])[tuple(inst.starts[a])] for a in order]
            assert to_go == sorted(to_go, reverse=True)
    for k in (1, 2, 4):
        firsts = [Instance(inst.grid, inst.starts[o[:k]], inst.goals[o[:k]]) for (inst, _), o in zip(solved, orders)]
        alone = plan_chunk(firsts, cfg)
        assert [cells(p.paths) for p in alone] == [cells([plan.paths[a] for a in o[:k]])
                                                   for (_, plan), o in zip(solved, orders)]
    manifest = build(cfg, tmp_path / "d")
    assert manifest["planner"] == planner and manifest["solved"] == len(solved)


def test_lacam_restarts_keeps_the_cheapest_seeded_plan(tmp_path):
    """planner=lacam_restarts: each plan is the cheapest of LaCAM's seeded plans (never dearer than seed 0's, cheaper
    on some crowded maze), the same on a second call, and replays through the env at its SOC (build checks)."""
    import warnings

    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances
    from mapf_torchrl.planners import LACAM_RESTARTS, solve_suboptimal

    overrides = ("experiment=random_mixed", "env=maze", "env.num_agents=16", "planner=lacam_restarts",
                 "planner_time_limit=5", "instances=4", "chunk=4")
    cfg = demos_cfg(tmp_path / "d", *overrides, f"cache_dir={tmp_path / 'cache'}")
    instances = draw_instances(B.make_source(cfg.env, "train"), 4, torch.Generator().manual_seed(cfg.seed))
    plans = plan_chunk(instances, cfg)
    assert all(p.solved and p.algorithm == "lacam_restarts" for p in plans)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        costs = [[solve_suboptimal(i.grid, i.starts, i.goals, "lacam", 5, seed=s).sum_of_costs
                  for s in range(LACAM_RESTARTS)] for i in instances]
    assert [p.sum_of_costs for p in plans] == [min(c) for c in costs]
    assert any(min(c) < c[0] for c in costs)
    again = plan_chunk(instances, demos_cfg(tmp_path / "e", *overrides, f"cache_dir={tmp_path / 'other'}"))
    assert [cells(p.paths) for p in again] == [cells(p.paths) for p in plans]
    manifest = build(cfg, tmp_path / "d")
    assert manifest["planner"] == "lacam_restarts" and manifest["solved"] == 4


def test_lacam_star_plans_crowded_mazes_and_replays_them(tmp_path):
    """planner=lacam_star: every 24-agent maze is planned and replays through the env at its SOC (build checks)."""
    cfg = demos_cfg(tmp_path / "d", "experiment=random_mixed", "env=maze", "env.num_agents=24", "planner=lacam_star",
                    "instances=3", "chunk=3", f"cache_dir={tmp_path / 'cache'}")
    manifest = build(cfg, tmp_path / "d")
    assert manifest["planner"] == "lacam_star" and manifest["solved"] == 3 and manifest["skipped"] == 0
    rb, _, _ = load_demos(tmp_path / "d", cfg)
    assert len(rb) == manifest["transitions"]


def test_fallback_plans_what_prioritized_planning_cannot(tmp_path):
    """Two agents swap ends of a corridor with a pocket: agent 0 must wait while agent 1 steps into the pocket, and in
    prioritized planning agent 0 never waits for a later one; fallback=auto (CBS here) plans it, without it is
    left unsolved."""
    import numpy as np

    from mapf_torchrl.envs.grid import Instance

    corridor = Instance(np.array([[0, 0, 0], [1, 0, 1]], dtype=bool), np.array([[0, 0], [0, 2]]),
                        np.array([[0, 2], [0, 0]]))
    overrides = ("env=seed_2", "planner=prioritized", f"cache_dir={tmp_path / 'cache'}")
    alone, = plan_chunk([corridor], demos_cfg(tmp_path / "d", *overrides))
    backed, = plan_chunk([corridor], demos_cfg(tmp_path / "d", *overrides, "fallback=auto"))
    assert not alone.solved and alone.algorithm == "prioritized"
    assert backed.solved and backed.algorithm == "cbs" and backed.sum_of_costs == 7


def test_shielded_teacher_is_the_policy_where_it_collides_with_nothing_and_pibt_where_it_would(tmp_path):
    """planner=shielded: the teacher's greedy moves through the PIBT shield. Its plans are valid MAPF plans; where the
    pure policy's episode reaches every goal without a cancelled move, the plan is that episode; it solves
    instances the pure policy does not; and with fallback= the planner chain plans what the teacher leaves."""
    from mapf_torchrl import builders as B
    from mapf_torchrl.demos import draw_instances, policy_episodes, policy_of, teach
    from mapf_torchrl.planners import validate_plan

    overrides = ("experiment=random_mixed", "env.num_agents=8", "env.height=10", "env.width=10", "planner=shielded",
                 "teacher=pretrained", "planner_time_limit=2", f"cache_dir={tmp_path / 'cache'}")
    cfg = demos_cfg(tmp_path / "d", *overrides, "instances=16", "chunk=16")
    drawn = draw_instances(B.make_source(cfg.env, "train"), 16, torch.Generator().manual_seed(cfg.seed))
    actor = policy_of(cfg, B.make_env(cfg, num_envs=1), "teacher")
    plans = teach(cfg, drawn, actor)
    pure, _, length = policy_episodes(cfg, drawn, actor)
    last = (length - 1).unsqueeze(1)
    home = pure["next", "terminated"].squeeze(-1).gather(1, last).squeeze(1)
    # a move the env cancelled leaves the agent where it was although it asked to move
    moved = (pure["next", "positions"] != pure["positions"]).any(-1)
    asked = pure["agents", "action"] != 4
    clean = ~((asked & ~moved).any(-1) & (torch.arange(pure.shape[1]) < length.unsqueeze(1))).any(1)
    for b, (inst, plan) in enumerate(zip(drawn, plans)):
        if plan.solved:
            assert plan.algorithm == "shielded"
            validate_plan(inst.grid, inst.starts, inst.goals, plan.paths)
        if bool(home[b] & clean[b]):
            steps = int(length[b])
            assert plan.solved and plan.sum_of_costs == int(pure["next", "arrival_step"][b, steps - 1].sum())
    assert sum(p.solved for p in plans) > int(home.sum()), "the shield solves what the pure policy does not"
    assert bool((home & clean).any()) and not bool(home.all())
    manifest = build(cfg, tmp_path / "d")  # every plan replayed through the env at its SOC
    assert manifest["teacher"] == "pretrained" and manifest["solved"] == sum(p.solved for p in plans)
    alone = teach(demos_cfg(tmp_path / "d", *overrides, "env.max_steps=6"), drawn[:6], actor)
    backed = teach(demos_cfg(tmp_path / "d", *overrides, "env.max_steps=6", "fallback=auto"), drawn[:6], actor)
    assert {p.algorithm for p in alone} == {"shielded"} and not all(p.solved for p in alone)
    assert all(p.solved for p in backed)
    assert [p.algorithm == "shielded" for p in backed] == [p.solved for p in alone]
    assert {p.algorithm for p in backed} - {"shielded"} <= {"cbs", "lacam"}
