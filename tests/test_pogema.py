"""The POGEMA benchmark inside the project: its collision rule, its instance sets, its protocol, its bad inputs."""

from __future__ import annotations

import functools
import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import check_env_specs

from mapf_torchrl.benchmark import BenchmarkConfig, PlanPolicy, run_benchmark
from mapf_torchrl.planners import plan_cache_key, solve_optimal
from mapf_torchrl.envs import MAPFEnv, resolve_moves
from mapf_torchrl.envs import pogema as pg
from mapf_torchrl.envs.dynamics import encode_joint_action
from mapf_torchrl.envs.grid import walled
from mapf_torchrl.envs.instances import InstancePool
from mapf_torchrl.metrics import pogema_metrics

from conftest import compose_train, refused_in_process, run_cli, run_in_process

FIXTURE = Path(__file__).parent / "data" / "pogema_episodes.json"
UP, DOWN, RIGHT, LEFT, STAY = range(5)


# --------------------------------------------------------------------------- the collision rule


def _episodes():
    return json.loads(FIXTURE.read_text())["episodes"]


def test_fixture_was_recorded_by_pogema_with_conflicts():
    data = json.loads(FIXTURE.read_text())
    assert data["pogema_version"] == "1.4.0" and data["collision_system"] == "soft"
    episodes = data["episodes"]
    assert {len(e["goals"]) for e in episodes} >= {2, 8} and len({len(e["grid"]) for e in episodes}) >= 4
    assert any(np.asarray(e["grid"]).any() for e in episodes)
    # The classic rule differs from POGEMA's on some recorded steps: the fixture tells the two apart.
    differ = 0
    for e in episodes:
        grid = torch.tensor(e["grid"], dtype=torch.bool)[None]
        for t, act in enumerate(e["actions"]):
            new, _ = resolve_moves(torch.tensor(e["positions"][t])[None], torch.tensor(act)[None], grid, "classic")
            differ += not torch.equal(new[0], torch.tensor(e["positions"][t + 1]))
    assert differ >= 20


@pytest.mark.parametrize("mode", ["joint", "factored"])
def test_mapfenv_replays_pogema_episodes_step_for_step(mode):
    for k, e in enumerate(_episodes()):
        n = len(e["goals"])
        env = MAPFEnv(e["grid"], e["positions"][0], e["goals"], collisions="pogema", action_mode=mode,
                      observation="seed" if mode == "joint" else "channels", max_joint_actions=5**8,
                      max_steps=len(e["actions"]) + 1)
        td = env.reset()
        for t, act in enumerate(e["actions"]):
            act = torch.tensor(act)
            if mode == "joint":
                td["action"] = encode_joint_action(act)
            else:
                td["agents", "action"] = act
            td = env.step(td)["next"]
            assert td["positions"].tolist() == e["positions"][t + 1], f"episode {k}, step {t + 1}, {n} agents"
            if td["done"].item():
                break


def test_pogema_rule_by_hand():
    free = torch.zeros(1, 3, 3, dtype=torch.bool)

    def move(positions, actions, collisions="pogema"):
        new, collided = resolve_moves(torch.tensor([positions]), torch.tensor([actions]), free, collisions)
        return new[0].tolist(), collided[0].tolist()

    # Two agents entering one cell: the lower index enters (classic: both wait).
    assert move([[0, 1], [1, 0]], [DOWN, RIGHT]) == ([[1, 1], [1, 0]], [False, True])
    assert move([[1, 0], [0, 1]], [RIGHT, DOWN]) == ([[1, 1], [0, 1]], [False, True])
    assert move([[0, 1], [1, 0]], [DOWN, RIGHT], "classic") == ([[0, 1], [1, 0]], [True, True])
    # A swap: both wait.
    assert move([[0, 0], [0, 1]], [RIGHT, LEFT]) == ([[0, 0], [0, 1]], [True, True])
    # The loser waits where it stands, and whoever followed it waits too (a cascade).
    assert move([[0, 1], [1, 0], [2, 0]], [DOWN, RIGHT, UP]) == ([[1, 1], [1, 0], [2, 0]], [False, True, True])
    # Following a mover and entering beside a waiting agent are allowed.
    assert move([[0, 0], [0, 1], [2, 2]], [RIGHT, RIGHT, STAY]) == ([[0, 1], [0, 2], [2, 2]], [False, False, False])


def test_pogema_cascade_needs_n_rounds():
    # Agents 1 -> 2 -> 3 -> 1 rotate; agent 0 takes agent 3's target first, so 3, 2, 1 and then 0 all wait:
    # four cancellations one per round (the classic rule's n - 1 rounds would miss the last).
    free = torch.zeros(1, 3, 3, dtype=torch.bool)
    positions = torch.tensor([[[0, 0], [1, 1], [1, 2], [2, 1]]])  # 0 above-left; 1, 2, 3 a corner of a square
    # 1 (1,1) -> (1,2); 2 (1,2) -> (2,2)? keep it a 3-cycle through real cells: 1 -> 2's cell, 2 -> 3's, 3 -> 1's
    positions = torch.tensor([[[0, 1], [1, 1], [1, 2], [2, 2], [2, 1]]])
    # 1 (1,1)->(1,2) right, 2 (1,2)->(2,2) down, 3 (2,2)->(2,1) left, 4 (2,1)->(1,1) up: a 4-cycle;
    # agent 0 (0,1) -> (1,1) down, the cell agent 4 enters, and 0 < 4 wins it.
    actions = torch.tensor([[DOWN, RIGHT, DOWN, LEFT, UP]])
    new, collided = resolve_moves(positions, actions, free, "pogema")
    # 4 loses (1,1) to 0; then 3 cannot enter 4's cell, 2 not 3's, 1 not 2's, and 0 not 1's: all wait.
    assert collided.tolist() == [[True] * 5] and torch.equal(new, positions)


def test_pogema_env_specs_and_option():
    cfg = compose_train("env=pogema", "env.set=puzzles", "env.num_agents=3", "env.num_envs=4")
    from mapf_torchrl import builders as B

    env = B.make_env(cfg, split="eval")
    assert env.collisions == "pogema" and env.max_steps == 128 and env.num_agents == 3
    check_env_specs(env)
    with pytest.raises(ValueError, match=r"collisions='soft': must be one of classic, pogema"):
        MAPFEnv([[0, 0]], [(0, 0)], [(0, 1)], collisions="soft")


# --------------------------------------------------------------------------- instance sets and files


def test_sets_load_with_names_seeds_and_counts():
    from mapf_torchrl.envs import pogema_benchmark

    puzzles = pogema_benchmark("puzzles")
    assert len(puzzles) == 16 * 3 * 10 and {i.shape for i in puzzles} == {(5, 5)}
    three = pg.pogema_benchmark("puzzles", num_agents=3)
    assert len(three) == 160 and all(i.num_agents == 3 for i in three)
    assert (three[0].map_name, three[0].seed) == ("puzzle-00", 0)
    assert isinstance(three[0], pg.BenchmarkInstance)
    random = pg.pogema_benchmark("random", num_agents=8)
    assert len(random) == 128 and len({i.shape for i in random}) > 1
    with pytest.raises(ValueError, match=r"unknown POGEMA set 'nope': choose one of puzzles, random"):
        pg.pogema_benchmark("nope")
    with pytest.raises(ValueError, match=r"no 5-agent instances; its agent counts are 2, 3, 4"):
        pg.pogema_benchmark("puzzles", num_agents=5)


def test_published_lacam_soc_is_never_below_a_proven_optimum():
    """The instances are the benchmark's own: on 2-agent puzzles the exact optimum never beats published LaCAM."""
    from mapf_torchrl.planners import exhaustive_optimal

    lacam = {(r["map_name"], r["seed"]): r for r in pg.published_results("puzzles")["LaCAM"] if r["num_agents"] == 2}
    equal = 0
    for inst in pg.pogema_benchmark("puzzles", num_agents=2)[::10]:
        if inst.map_name == "puzzle-06":  # dropped by the benchmark (infeasible for some agent counts)
            continue
        plan = exhaustive_optimal(inst.grid, inst.starts, inst.goals, max_steps=128, max_configurations=100_000)
        assert plan.optimal, (inst.map_name, inst.seed, plan.status)
        published = lacam[(inst.map_name, inst.seed)]["SoC"]
        assert plan.sum_of_costs <= published
        equal += plan.sum_of_costs == published
    assert equal >= 10


def test_corrupted_or_foreign_data_file_is_refused(tmp_path, monkeypatch):
    for name in ("SOURCE.md", "puzzles.json.gz"):
        shutil.copy(pg.DATA_DIR / name, tmp_path / name)
    data = bytearray((tmp_path / "puzzles.json.gz").read_bytes())
    data[-10] ^= 0xFF
    (tmp_path / "puzzles.json.gz").write_bytes(bytes(data))
    monkeypatch.setattr(pg, "DATA_DIR", tmp_path)
    pg._listed_hashes.cache_clear()
    pg._set_instances.cache_clear()
    try:
        with pytest.raises(ValueError, match=r"does not match its sha256 .* corrupted or not the shipped file"):
            pg.pogema_benchmark("puzzles")
    finally:
        pg._listed_hashes.cache_clear()
        pg._set_instances.cache_clear()


def _record(grid, starts, goals, name="m", seed=0):
    return {"map_name": name, "seed": seed, "grid": grid, "starts": starts, "goals": goals}


def test_instance_file_loads_and_pads_maps_of_different_sizes(tmp_path):
    big = [[0, 0, 0, 0], [0, 1, 1, 0], [0, 0, 0, 0]]
    small = [[0, 0], [0, 0]]
    path = tmp_path / "mine.json.gz"
    path.write_bytes(gzip.compress(json.dumps([
        _record(big, [[0, 0], [2, 3]], [[2, 3], [0, 0]], "big"),
        _record(small, [[0, 0], [1, 1]], [[1, 1], [0, 1]], "small", 7),
        _record(small, [[0, 0], [1, 0]], [[0, 1], [1, 1]], "small", 8, ),
        _record(small, [[0, 0]], [[1, 1]], "one"),
    ]).encode()))
    instances = pg.load_instances(path, num_agents=2)
    assert [(i.map_name, i.seed, i.shape) for i in instances] == [("big", 0, (3, 4)), ("small", 7, (2, 2)),
                                                                   ("small", 8, (2, 2))]
    env = MAPFEnv(source=InstancePool(instances, sequential=True, pad=True), batch_size=(3,), seed=0)
    td = env.reset()
    assert td["grid"].shape == (3, 3, 4)
    # The small maps keep their own frame: same cells, padded with blocks below and to the right.
    assert td["grid"][1].tolist() == [[False, False, True, True], [False, False, True, True], [True] * 4]
    assert td["positions"][1].tolist() == [[0, 0], [1, 1]] and td["goals"][2].tolist() == [[0, 1], [1, 1]]
    assert td["positions"][0].tolist() == [[0, 0], [2, 3]]
    # Sequential: the next reset hands out the pool again from the first instance after it, cycling.
    assert env.reset()["positions"][0].tolist() == [[0, 0], [2, 3]]


@pytest.mark.parametrize("content, message", [
    (b"not json", r"is not JSON"),
    (json.dumps({"grid": []}).encode(), r"non-empty JSON list"),
    (json.dumps([{"grid": [[0, 0]], "starts": [[0, 0]]}]).encode(), r"record 0 needs the keys grid, starts and goals"),
    (json.dumps([_record([[0, 1]], [[0, 0]], [[0, 1]], "walled")]).encode(), r"record 0 \(walled\): agent 0 goal"),
])
def test_bad_instance_files(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=message):
        pg.load_instances(path)


@pytest.mark.parametrize("name", ["mine.json", "mine.json.gz"])
def test_write_instances_round_trips_what_load_instances_reads(tmp_path, name):
    instances = pg.pogema_benchmark("puzzles", 3)[:4]
    path = pg.write_instances(tmp_path / name, instances)
    assert (path.read_bytes()[:2] == b"\x1f\x8b") == name.endswith(".gz")
    back = pg.load_instances(path)
    assert [(i.map_name, i.seed) for i in back] == [(i.map_name, i.seed) for i in instances]
    for a, b in zip(back, instances):
        assert np.array_equal(a.grid, b.grid) and np.array_equal(a.starts, b.starts)
        assert np.array_equal(a.goals, b.goals)


def test_write_instances_refuses_a_bad_instance_and_leaves_no_file(tmp_path):
    good = pg.pogema_benchmark("puzzles", 2)[0]
    bad = pg.BenchmarkInstance(good.grid, good.starts, good.starts[::-1][:1], "bad", 0)  # one goal, two agents
    with pytest.raises(ValueError, match=r"record 1 \(bad\)"):
        pg.write_instances(tmp_path / "x.json", [good, bad])
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="no instances"):
        pg.write_instances(tmp_path / "x.json", [])


# --------------------------------------------------------------------------- the protocol


def test_pogema_metrics_count_unsolved_agents_at_the_episode_length():
    from tensordict import TensorDict

    final = TensorDict({
        "at_goal": torch.tensor([[True, True], [True, False], [True, True]]),
        "arrival_step": torch.tensor([[3, 5], [4, 0], [0, 2]]),
        "step_count": torch.tensor([[5], [128], [2]]),
    }, batch_size=[3])
    m = pogema_metrics(final)
    assert m["CSR"].tolist() == [1.0, 0.0, 1.0] and m["ISR"].tolist() == [1.0, 0.5, 1.0]
    assert m["SoC"].tolist() == [8, 4 + 128, 1 + 2]  # an agent that never left its goal still costs 1
    assert m["makespan"].tolist() == [5, 128, 2]


def suite_file(tmp_path, instances, *records) -> Path:
    """An instance file (``suite=<file>``) holding ``instances`` and then the raw ``records``."""
    path = tmp_path / "suite.json"
    path.write_text(json.dumps([{"map_name": i.map_name, "seed": i.seed, "grid": i.grid.astype(int).tolist(),
                                 "starts": i.starts.tolist(), "goals": i.goals.tolist()} for i in instances]
                               + list(records)))
    return path


def _cfg(tmp_path, **kw):
    base = OmegaConf.structured(BenchmarkConfig)
    return OmegaConf.merge(base, {"cache_dir": str(tmp_path / "cache"), "progress": False, **kw})


def test_protocol_on_two_puzzles_and_a_corridor(tmp_path):
    two = pg.pogema_benchmark("puzzles", num_agents=2)[3:5]  # puzzle-00, seeds 3 and 4: CBS solves them at once
    corridor = _record([[0, 0, 0, 0]], [[0, 0], [0, 3]], [[0, 3], [0, 0]], "corridor")
    path = suite_file(tmp_path, two, corridor)
    lacam = {(r["map_name"], r["seed"]): r for r in pg.published_results("puzzles")["LaCAM"] if r["num_agents"] == 2}

    out = run_benchmark(_cfg(tmp_path, suite=str(path), policy="cbs", max_steps=16), tmp_path / "cbs")
    cbs = out["rows"]
    # CBS's plans replayed through the env reach LaCAM's published SoC and makespan on these two (7 / 5 and
    # 17 / 12), and equal the reference, the exact joint-space search's optimum on these tiny instances.
    assert [(r["SoC"], r["makespan"]) for r in cbs[:2]] == [(7, 5), (17, 12)]
    for row in cbs[:2]:
        ref = lacam[(row["map_name"], row["seed"])]
        assert (row["CSR"], row["ISR"], row["SoC"], row["makespan"]) == (1.0, 1.0, ref["SoC"], ref["makespan"])
        assert row["SoC_over_ref"] == 1.0 and row["ref_algorithm"] == "exhaustive" and row["ref_optimal"]
    # Two agents cannot pass in a 1x4 corridor: nobody solves it, and POGEMA charges both the full 16 steps.
    assert cbs[2] == {**cbs[2], "CSR": 0.0, "ISR": 0.0, "SoC": 32, "makespan": 16, "ep_length": 16,
                      "ref_SoC": None, "SoC_over_ref": None}

    rule = run_benchmark(_cfg(tmp_path, suite=str(path), policy="rule", max_steps=16), tmp_path / "rule")["rows"]
    # The rule walks both agents into each other in the corridor: still unsolved, same charges.
    assert (rule[2]["CSR"], rule[2]["SoC"], rule[2]["makespan"]) == (0.0, 32, 16)
    summary = rule and json.loads((tmp_path / "rule" / "benchmark.json").read_text())["summary"]
    assert summary[0]["instances"] == 3
    assert summary[0]["CSR"] == pytest.approx(np.mean([r["CSR"] for r in rule]))
    for name in ("benchmark.md", "benchmark.csv", "csr_vs_agents.png", "soc_vs_agents.png"):
        assert (tmp_path / "rule" / name).is_file()
    # The plans are cached by instance hash, so the second run planned nothing.
    assert (tmp_path / "cache" / "cbs-10s" / f"{plan_cache_key(two[0])}.json").is_file()
    assert (tmp_path / "cache" / "exhaustive-16steps" / f"{plan_cache_key(two[0])}.json").is_file()


def test_plan_policy_plays_actions_then_stays():
    env = MAPFEnv([[0, 0, 0]], [(0, 0)], [(0, 2)], batch_size=(2,), collisions="pogema")
    policy = PlanPolicy(torch.tensor([[[RIGHT], [RIGHT]], [[RIGHT], [STAY]]]), factored=False)
    td = env.reset()
    for _ in range(3):
        td = env.step(policy(td))["next"]
    assert td["positions"][:, 0].tolist() == [[0, 2], [0, 1]]


@pytest.mark.parametrize("args, message", [
    (["suite=nope", "policy=rule"], r"suite=nope: neither a POGEMA set \(puzzles, random"),
    (["suite=puzzles", "policy=rule", "agents=[5]"], r"no 5-agent instances; its agent counts are 2, 3, 4"),
    (["suite=puzzles", "policy=RUNDIR"], r"policy=RUNDIR: it has no checkpoint.pt"),
    (["suite=puzzles", "policy=nothing_here"],
     r"policy=nothing_here: not rule, cbs, lacam, lacam_star, pretrained nor a training run"),
    (["suite=puzzles"], r"policy=<…> is required"),
    (["suite=BADFILE", "policy=rule"], r"instance file .* is not JSON"),
])
def test_benchmark_bad_input_is_one_line(tmp_path, args, message):
    (tmp_path / "empty_run").mkdir()
    (tmp_path / "bad.json").write_text("{oops")
    args = [a.replace("RUNDIR", str(tmp_path / "empty_run")).replace("BADFILE", str(tmp_path / "bad.json"))
            for a in args]
    message = message.replace("RUNDIR", str(tmp_path / "empty_run"))
    # refused before Hydra starts: in this process, but for the first case (the real command line once)
    cli = functools.partial(run_cli, check=False) if args[0] == "suite=nope" else refused_in_process
    proc = cli("benchmark", *args, f"hydra.run.dir={tmp_path / 'out'}", cwd=tmp_path)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    import re

    assert re.search(message, lines[0]), lines[0]


def test_joint_dqn_plays_only_its_own_agent_count(trained_run, tmp_path):
    proc = run_in_process("benchmark", "suite=puzzles", f"policy={trained_run.run_dir}", "agents=[3]",
                          f"hydra.run.dir={tmp_path / 'out'}", cwd=tmp_path, check=False)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "is a dqn network for 2 agents; it cannot play 3 agents (pass agents=[2])" in proc.stderr


def test_walled_frames_a_map_without_changing_its_plans():
    inst = pg.pogema_benchmark("puzzles", num_agents=2)[3]  # CBS solves it at once
    framed = walled(inst, 8, 8)
    assert framed.shape == (8, 8) and (framed.map_name, framed.seed) == (inst.map_name, inst.seed)
    assert framed.grid[0].all() and framed.grid[:, 0].all() and framed.grid[6:].all() and framed.grid[:, 6:].all()
    assert np.array_equal(framed.grid[1:6, 1:6], inst.grid) and np.array_equal(framed.starts, inst.starts + 1)
    plans = [solve_optimal(i.grid, i.starts, i.goals, 10.0) for i in (inst, framed)]
    assert plans[0].solved and plans[0].sum_of_costs == plans[1].sum_of_costs
    with pytest.raises(ValueError, match="inside its wall ring is 7x7, larger than 6x8"):
        walled(inst, 6, 8)


def test_joint_dqn_plays_puzzles_inside_its_training_frame(trained_run, tmp_path):
    """The run's dqn reads 10x10 maps: each 5x5 puzzle is walled in and padded to them, not refused."""
    two = pg.pogema_benchmark("puzzles", num_agents=2)[3:5]
    path = suite_file(tmp_path, two)
    rows = run_benchmark(_cfg(tmp_path, suite=str(path), policy=str(trained_run.run_dir), reference="none"),
                         tmp_path / "dqn")["rows"]
    assert [r["map_name"] for r in rows] == [i.map_name for i in two] and all(r["SoC"] >= 2 for r in rows)
