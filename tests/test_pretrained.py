"""The per-agent model shipped in the package (``policy=pretrained``) and the export that made it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from hydra import compose, initialize_config_dir

from conftest import compose_train, run_cli, tiny
from mapf_torchrl.cli import CONFIG_DIR, compose_config
from mapf_torchrl.evaluate import check_run_dir, run_evaluation
from mapf_torchrl.comm import CommQNet
from mapf_torchrl.runs import PLAY_KEYS, PRETRAINED_DIR, RESULT_FILES, export_run, load_run, policy_dir
from mapf_torchrl.utils import EXPORTED_FROM

ROOT = Path(__file__).resolve().parent.parent
#: The committed run the package's model was exported from (its MODEL.md says how it was trained).
POGEMA_RESULTS = ROOT / "benchmarks" / "results" / "pogema"
SHIPPED_FROM = POGEMA_RESULTS / "runs" / "iql-ft1800-small6ip-w192-mixed-k4"
#: The trained run whose weights it plays (``SHIPPED_FROM`` is its export with ``model.max_neighbours=4``).
TRAINED = POGEMA_RESULTS / "runs" / "iql-ft1800-small6ip-w192-mixed"
#: Its committed POGEMA result (the README's row), played before the export.
SHIPPED_PUZZLES = POGEMA_RESULTS / f"puzzles-{SHIPPED_FROM.name}" / "benchmark.json"


def shipped_network() -> tuple[str, ...]:
    """The overrides that build the shipped model's network on ``experiment=random_mixed`` (what ``init=`` needs)."""
    model = load_run(PRETRAINED_DIR).cfg.model
    return f"model.hidden=[{','.join(map(str, model.hidden))}]", f"model.conv_channels={model.conv_channels}"


def test_shipped_model_is_the_committed_run_with_only_what_playing_needs():
    assert policy_dir("pretrained") == PRETRAINED_DIR and policy_dir("some/run") == Path("some/run")
    shipped, source = load_run(PRETRAINED_DIR), load_run(SHIPPED_FROM)
    assert set(shipped.checkpoint) == set(PLAY_KEYS)
    assert (PRETRAINED_DIR / "checkpoint.pt").stat().st_size <= 5e6
    assert (PRETRAINED_DIR / "MODEL.md").is_file() and (PRETRAINED_DIR / "config.yaml").is_file()
    assert shipped.algo.action_mode == "factored"  # a per-agent network: any map size, any agent count
    assert (shipped.cfg.observation.name, shipped.cfg.model.name) == ("fov", "comm")
    assert shipped.cfg == source.cfg and shipped.checkpoint["actor"].keys() == source.checkpoint["actor"].keys()
    for name, weight in shipped.checkpoint["actor"].items():
        assert torch.equal(weight, source.checkpoint["actor"][name]), name


def test_the_readme_headline_table_shows_the_shipped_model():
    from test_readme import load_tables

    tables = load_tables()
    assert tables.SHIPPED_RUN == tables.README_POLICIES[0] == SHIPPED_FROM.name
    assert SHIPPED_FROM.name in (PRETRAINED_DIR / "MODEL.md").read_text()


def test_an_exported_model_is_not_resumed(tmp_path):
    from mapf_torchrl.train import train

    before = sorted(p.name for p in PRETRAINED_DIR.iterdir())
    with pytest.raises(ValueError, match="an exported model .* is not a run to continue"):
        train(compose_train(f"resume={PRETRAINED_DIR}"), PRETRAINED_DIR)
    assert sorted(p.name for p in PRETRAINED_DIR.iterdir()) == before


def test_export_round_trip_and_refusals(tmp_path):
    path = export_run(TRAINED, tmp_path / "model")
    exported = load_run(tmp_path / "model")
    assert path.is_file() and set(exported.checkpoint) == set(PLAY_KEYS)
    assert OmegaConf.load(tmp_path / "model" / "config.yaml") == OmegaConf.create(exported.checkpoint["config"])
    with pytest.raises(ValueError, match="not over the run itself"):
        export_run(tmp_path / "model", tmp_path / "model")
    with pytest.raises(ValueError, match="no such run directory"):
        export_run(tmp_path / "nothing", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_export_with_play_options_keeps_the_weights_and_says_where_they_came_from(tmp_path):
    export_run(TRAINED, tmp_path / "k4", play={"model.max_neighbours": 4})
    source, exported = load_run(TRAINED), load_run(tmp_path / "k4")
    assert (source.cfg.model.max_neighbours, exported.cfg.model.max_neighbours) == (8, 4)
    assert OmegaConf.load(tmp_path / "k4" / "config.yaml").model.max_neighbours == 4
    net = next(m for m in exported.actor.modules() if isinstance(m, CommQNet))
    assert net.max_neighbours == 4
    assert all(torch.equal(v, source.checkpoint["actor"][k]) for k, v in exported.checkpoint["actor"].items())
    assert json.loads((tmp_path / "k4" / EXPORTED_FROM).read_text()) == {
        "run": TRAINED.as_posix(), "play": {"model.max_neighbours": 4}}
    # the shipped model is this export: the same weights and config
    shipped = load_run(PRETRAINED_DIR)
    assert shipped.cfg == exported.cfg and json.loads((PRETRAINED_DIR / EXPORTED_FROM).read_text())["play"] == {
        "model.max_neighbours": 4}
    for play, match in (({"model.hidden": [64]}, "model.hidden: not a play option"),
                        ({"model.max_neighbours": 0}, r"model.max_neighbours=0: must be >= 1"),
                        ({"model.max_neighbours": "many"}, "model.max_neighbours=many: Value 'many'")):
        with pytest.raises(ValueError, match=match):
            export_run(TRAINED, tmp_path / "bad", play=play)
    with pytest.raises(ValueError, match="measured with its own options"):
        export_run(TRAINED, tmp_path / "bad", play={"model.max_neighbours": 4}, with_results=True)
    assert not (tmp_path / "bad").exists()
    export_run(TRAINED, tmp_path / "k4")  # exported again as trained: the record goes with the option
    assert load_run(tmp_path / "k4").cfg.model.max_neighbours == 8 and not (tmp_path / "k4" / EXPORTED_FROM).exists()


def test_export_with_results_carries_the_runs_own_evaluation(tmp_path):
    """What tables.py reads of a committed run comes along, byte for byte; without the flag it stays behind."""
    export_run(TRAINED, tmp_path / "plain")
    export_run(TRAINED, tmp_path / "full", with_results=True)
    assert not (tmp_path / "plain" / "eval.json").exists()
    for name in RESULT_FILES:
        assert (tmp_path / "full" / name).read_bytes() == (TRAINED / name).read_bytes()


def test_pretrained_plays_the_committed_puzzle_rows(tmp_path):
    """The shipped weights replay the README's POGEMA row instance for instance (2-agent puzzles)."""
    run_cli("benchmark", "suite=puzzles", "policy=pretrained", "agents=[2]", "reference=none", "progress=false",
            f"hydra.run.dir={tmp_path / 'bm'}", cwd=tmp_path)
    rows = json.loads((tmp_path / "bm" / "benchmark.json").read_text())["rows"]
    committed = [r for r in json.loads(SHIPPED_PUZZLES.read_text())["rows"] if r["num_agents"] == 2]
    assert len(rows) == len(committed) == 150
    key = ("map_name", "seed", "CSR", "ISR", "SoC", "makespan")
    assert [tuple(r[k] for k in key) for r in rows] == [tuple(r[k] for k in key) for r in committed]


def test_evaluate_pretrained_on_another_env_writes_outside_the_package(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cfg = compose_config("policy=pretrained", "env=random_10x10", "env.num_agents=3", "episodes=4", "batch=4",
                         "gif=false", config_name="evaluate")
    check_run_dir(cfg)
    result = run_evaluation(cfg, tmp_path / "out")
    assert result["policy"] == "pretrained" and result["run_dir"] == str(PRETRAINED_DIR)
    assert result["env"]["num_agents"] == 3 and result["episodes"] == 4
    assert (tmp_path / "out" / "eval.json").is_file()
    assert not (PRETRAINED_DIR / "evaluate").exists()


@pytest.mark.parametrize("overrides, root", [(["policy=pretrained"], "outputs/evaluate/pretrained"),
                                             (["run_dir=runs/a"], "runs/a/evaluate"),
                                             (["policy=runs/a"], "runs/a/evaluate")])
def test_evaluate_output_dir(overrides, root):
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=overrides, return_hydra_config=True)
    assert str(Path(cfg.hydra.run.dir).parent) == root


@pytest.mark.parametrize("overrides, message", [
    (["policy=pretrained", "run_dir=somewhere"], "both name the policy: pass one"),
    ([], r"run_dir=<training run dir> \(or policy=pretrained, the shipped model\) is required"),
    (["policy=no_such_model"], r"policy=no_such_model: no such run directory \(or pretrained\)"),
])
def test_evaluate_policy_errors(overrides, message):
    with pytest.raises(ValueError, match=message):
        check_run_dir(compose_config(*overrides, config_name="evaluate"))


def test_init_starts_a_new_run_from_the_shipped_weights():
    from mapf_torchrl import builders as B
    from mapf_torchrl.algorithms import get_algo
    from mapf_torchrl.runs import init_from

    cfg = compose_train("experiment=random_mixed", "init=pretrained", *shipped_network())
    learner = get_algo(cfg).build(B.make_env(cfg, num_envs=1))
    shipped = load_run(PRETRAINED_DIR).checkpoint["actor"]
    assert not all(torch.equal(w, shipped[k]) for k, w in learner.actor.state_dict().items())
    init_from(learner, cfg.init)
    for name, weight in learner.actor.state_dict().items():
        assert torch.equal(weight, shipped[name]), name
    target = learner.loss.target_value_network_params.flatten_keys()
    online = learner.loss.value_network_params.flatten_keys()
    assert target.keys() == online.keys() and all(torch.equal(target[k], online[k]) for k in online.keys(True, True))


def test_a_run_from_init_writes_its_config_and_starts_from_the_weights(tmp_path):
    """init=pretrained, no updates: the run writes its config (what resume= reads) and keeps the shipped weights."""
    from mapf_torchrl.train import train

    small = tiny("updates_per_batch=0", "env.num_envs=4", "frames_per_batch=64", "total_frames=64", "env.num_agents=2",
                 "cbs_time_limit=1")
    train(compose_train("experiment=random_mixed", "init=pretrained", *shipped_network(), *small), tmp_path / "run")
    assert OmegaConf.load(tmp_path / "run" / "config.yaml").init == "pretrained"
    shipped, ran = load_run(PRETRAINED_DIR).checkpoint["actor"], load_run(tmp_path / "run").checkpoint["actor"]
    assert all(torch.equal(w, shipped[k]) for k, w in ran.items())


@pytest.mark.parametrize("overrides, needle", [
    (("experiment=random_10x10", "init=pretrained"), (r"^init=pretrained: its network \(algo=iql, observation=fov, "
                                                      r"model=comm\) is not the one this run builds")),
    (("experiment=random_mixed", "init=pretrained", "resume=somewhere"), r"^init=pretrained starts a new run"),
    (("experiment=random_mixed", "init=nowhere"), r"^init=nowhere"),
])
def test_init_refusals(overrides, needle, tmp_path):
    from mapf_torchrl.train import train

    with pytest.raises(ValueError, match=needle):
        train(compose_train(*overrides), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_init_refusal_names_the_network_options_that_differ(tmp_path):
    """A width that does not fit: the error gives the override that would (and this run's value beside it)."""
    from mapf_torchrl.runs import network_differences
    from mapf_torchrl.train import train

    shipped = load_run(PRETRAINED_DIR).cfg
    channels = shipped.model.conv_channels
    other = compose_train("experiment=random_mixed", "init=pretrained", f"model.conv_channels={channels + 8}")
    with pytest.raises(ValueError, match=rf"; it has .*model\.conv_channels={channels} \(this run {channels + 8}\)"):
        train(other, tmp_path / "run")
    assert not (tmp_path / "run").exists()
    assert network_differences(shipped, shipped) == []


def test_comm_cost_times_the_shipped_network_and_refuses_another_radius(tmp_path, capsys):
    from conftest import load_benchmark

    comm_cost = load_benchmark("comm_cost")
    out = tmp_path / "cost.json"
    comm_cost.main(["--runs", "pretrained", "--agents", "8", "--reps", "1", "--json", str(out)])
    data = json.loads(out.read_text())
    actor = load_run(PRETRAINED_DIR).actor
    assert data["parameters"] == {"pretrained": sum(p.numel() for p in actor.parameters())}
    assert [r["agents"] for r in data["rows"]] == [8] and data["rows"][0]["nets_ms"]["pretrained"] > 0
    with pytest.raises(SystemExit, match="this script times observation=fov model=comm at --radius 3"):
        comm_cost.main(["--runs", "pretrained", "--radius", "3", "--agents", "8"])
