"""``runs.load_run``: the one way a trained run is read back (config, env factory, actor)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from torchrl.envs import ExplorationType, set_exploration_type

from conftest import compose_train, load_benchmark
from mapf_torchrl.runs import AVERAGED_FROM, average_runs, ensemble_runs, load_per_agent_runs, load_run

RUNS = Path(__file__).resolve().parent.parent / "benchmarks" / "results" / "pogema" / "runs"
#: Two seeds of one fine-tuning step: the same network and starting weights (what averaging is for).
SEEDS = (RUNS / "iql-ft1800-small6ip-w192-mixed", RUNS / "iql-ft1800-small6ip-w192-mixed-s1")


def test_load_run_unpacks_to_config_env_factory_and_the_trained_actor(trained_run):
    cfg, make_env, actor = load_run(trained_run.run_dir)
    assert cfg.env.kind == "random" and cfg.observation.name == "distance" and cfg.model.name == "cnn"
    saved = torch.load(trained_run.run_dir / "checkpoint.pt", weights_only=True)["actor"]
    assert all(torch.equal(actor.state_dict()[k], v) for k, v in saved.items()), "the checkpoint's weights"
    env = make_env(num_envs=3)
    assert env.batch_size == (3,) and env.observation == "distance" and env.num_agents == cfg.env.num_agents
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = actor(env.reset())
    assert td["action"].shape == (3,)


def test_load_run_refuses_an_env_its_network_cannot_play(trained_run, tmp_path):
    run = load_run(trained_run.run_dir)
    three = compose_train("env=seed_3").env
    with pytest.raises(ValueError, match="trained with 2 agents"):
        run.make_env(env=three)
    with pytest.raises(ValueError, match="no such run directory"):
        load_run(tmp_path / "nowhere")


def test_load_per_agent_runs_refuses_a_joint_run(trained_run):
    with pytest.raises(ValueError, match="is algo=dqn: only per-agent runs play another agent count"):
        load_per_agent_runs([trained_run.run_dir])


def test_average_runs_writes_the_mean_of_the_weights_and_it_plays(tmp_path):
    average_runs(SEEDS, tmp_path / "avg")
    avg, a, b = load_run(tmp_path / "avg"), *(load_run(r) for r in SEEDS)
    assert avg.checkpoint["actor"].keys() == a.checkpoint["actor"].keys()
    assert not all(torch.equal(w, b.checkpoint["actor"][k]) for k, w in a.checkpoint["actor"].items())
    for k, w in avg.checkpoint["actor"].items():
        assert torch.allclose(w, (a.checkpoint["actor"][k] + b.checkpoint["actor"][k]) / 2), k
    spent = a.checkpoint["counters"]["wall_time_s"] + b.checkpoint["counters"]["wall_time_s"]
    assert avg.checkpoint["counters"]["wall_time_s"] == pytest.approx(spent) and "curve" not in avg.checkpoint
    assert json.loads((tmp_path / "avg" / AVERAGED_FROM).read_text())["runs"] == [r.as_posix() for r in SEEDS]
    env = avg.make_env(num_envs=2)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = avg.make_actor(env)(env.reset())
    assert td["agents", "action"].shape == (2, env.num_agents)


@pytest.mark.parametrize("runs, out, message", [
    (SEEDS[:1], "out", r"average the weights of two runs or more, not 1"),
    ((SEEDS[0], RUNS / "iql-comm2-mixed"), "out",
     r"its network is not the one of .*: it has model\.hidden=\[64\] \(iql-ft1800-small6ip-w192-mixed \[192\]\)"),
    ((SEEDS[0], RUNS / "dqn-bc-small-n2"), "out", r"is algo=dqn: only per-agent runs"),
    (SEEDS, SEEDS[1], r"not over one of its runs"),
])
def test_average_runs_refusals_write_nothing(runs, out, message, tmp_path):
    out = tmp_path / out if isinstance(out, str) else out
    before = sorted(p.name for p in SEEDS[1].iterdir())
    with pytest.raises(ValueError, match=message):
        average_runs(runs, out)
    assert not (tmp_path / "out").exists() and sorted(p.name for p in SEEDS[1].iterdir()) == before


def test_average_model_script_says_what_is_wrong_in_one_line(tmp_path, capsys):
    script = load_benchmark("average_model")
    with pytest.raises(SystemExit, match=r"^error: average the weights of two runs or more, not 1$"):
        script.main([str(SEEDS[0]), "--out", str(tmp_path / "out")])
    script.main([*map(str, SEEDS), "--out", str(tmp_path / "out")])
    assert "mean weights of 2 runs" in capsys.readouterr().out and (tmp_path / "out" / "checkpoint.pt").is_file()


def test_ensemble_runs_plays_the_mean_of_the_q_values(tmp_path):
    ensemble_runs(SEEDS, tmp_path / "ens")
    ens, a, b = load_run(tmp_path / "ens"), *(load_run(r) for r in SEEDS)
    assert ens.cfg.model.ensemble == 2 and a.cfg.model.ensemble == 1
    assert json.loads((tmp_path / "ens" / AVERAGED_FROM).read_text())["of"] == "q_values"
    env = ens.make_env(num_envs=3, env=compose_train("experiment=random_mixed", "env.num_agents=6").env)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        q = ens.make_actor(env)(td.clone())["agents", "action_value"]
        qa, qb = (r.make_actor(env)(td.clone())["agents", "action_value"] for r in (a, b))
    assert q.shape == (3, 6, 5) and not torch.allclose(qa, qb)
    torch.testing.assert_close(q, (qa + qb) / 2)


def test_ensemble_runs_refuses_an_ensemble_of_ensembles_and_nothing_is_written(tmp_path):
    ensemble_runs(SEEDS, tmp_path / "ens")
    with pytest.raises(ValueError, match=r"ens: an ensemble is made of single model=comm networks; it is an "
                                         r"ensemble already"):
        ensemble_runs([tmp_path / "ens", tmp_path / "ens"], tmp_path / "out")
    with pytest.raises(ValueError, match=r"it has model\.ensemble=1 \(ens 2\)"):
        ensemble_runs([tmp_path / "ens", SEEDS[0]], tmp_path / "out")
    with pytest.raises(ValueError, match=r"make an ensemble of two runs or more, not 1"):
        ensemble_runs(SEEDS[:1], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_average_model_script_makes_an_ensemble(tmp_path, capsys):
    load_benchmark("average_model").main([*map(str, SEEDS), "--ensemble", "--out", str(tmp_path / "out")])
    assert "mean Q-values of 2 runs" in capsys.readouterr().out
    assert load_run(tmp_path / "out").cfg.model.ensemble == 2
