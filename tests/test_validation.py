"""Declared ranges: every schema field says what it accepts, :func:`mapf_torchrl.config.validate` enforces it.

Library level only (no subprocess): the command-line cases are in test_train.py and test_evaluate_compare.py.
"""

from __future__ import annotations

import json
import math
import string
import typing

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from conftest import compose_train, tiny
from mapf_torchrl.config import (
    EnvConfig, Each, OneOf, Optional_, Range, TrainConfig, checked_fields, validate,
)
from mapf_torchrl.benchmark import BenchmarkConfig
from mapf_torchrl.demos import DemosBuildConfig
from mapf_torchrl.evaluate import EvaluateConfig, run_evaluation

SCHEMAS = (TrainConfig, EvaluateConfig, BenchmarkConfig, DemosBuildConfig)

#: (schema, dotted key, field, type) of every field that declares a range, in both schemas.
RANGED = [(s, key, f, hint) for s in SCHEMAS for key, f, hint in checked_fields(s) if f.metadata.get("check")]

#: Fields free of a declared range: booleans (their type says it all) and free text checked where it is read.
UNRANGED = {"env.map", "env.scens", "env.rows", "env.path", "logger.project", "resume", "init", "run_dir",
            "suite", "policy", "cache_dir", "demos.path", "out", "dagger.policy", "dagger.base",
            "teacher"}


def _base_type(hint):
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    return args[0] if typing.get_origin(hint) is typing.Union else hint


_TEXT = st.text(alphabet=string.ascii_letters + string.digits + "_-. ", max_size=12)  # no ${…} interpolation


def outside(check, hint) -> st.SearchStrategy:
    """Values of ``hint``'s type that ``check``'s declaration excludes."""
    base = _base_type(hint)
    if isinstance(check, Optional_):
        return outside(check.inner, base)
    if isinstance(check, Each):
        return outside(check.inner, typing.get_args(base)[0]).map(lambda v: [v])
    if isinstance(check, Range):
        parts = []
        if base is int:
            if check.lo is not None:
                parts.append(st.integers(max_value=check.lo if check.lo_open else check.lo - 1))
            if check.hi is not None:
                parts.append(st.integers(min_value=check.hi if check.hi_open else check.hi + 1))
        else:
            if check.lo is not None:
                parts.append(st.floats(max_value=check.lo, exclude_max=not check.lo_open))
            if check.hi is not None:
                parts.append(st.floats(min_value=check.hi, exclude_min=not check.hi_open))
            parts.append(st.sampled_from([math.nan, math.inf, -math.inf]))
        # -0.0 is below 0 for hypothesis, not for Python: keep it out where 0 itself is allowed.
        return st.one_of(parts).filter(lambda v: not (v == 0 == check.lo and not check.lo_open))
    if isinstance(check, OneOf):
        choices = {c.lower() if check.ignore_case else c for c in check.choices()}
        return _TEXT.filter(lambda s: (s.lower() if check.ignore_case else s) not in choices)
    assert check.outside, f"a custom Check needs example values outside it: {check.allowed()}"
    return st.sampled_from(check.outside)


def base_config(schema, key: str):
    cfg = OmegaConf.structured(schema)
    if schema is EvaluateConfig and key.startswith("env."):
        cfg.env = OmegaConf.structured(EnvConfig)  # evaluate checks env.* only where an env is given
    return cfg


@settings(max_examples=400, deadline=None)
@given(data=st.data())
def test_a_value_outside_its_declared_range_is_one_value_error_naming_the_key(data):
    schema, key, f, hint = data.draw(st.sampled_from(RANGED), label="field")
    value = data.draw(outside(f.metadata["check"], hint), label="value")
    cfg = base_config(schema, key)
    OmegaConf.update(cfg, key, value, merge=False)
    with pytest.raises(ValueError) as info:
        validate(cfg, schema)
    message = str(info.value)
    assert message.startswith(f"{key}=") and ": must be " in message and "\n" not in message, message


def test_every_field_declares_its_range_or_is_boolean_or_free_text():
    for schema in SCHEMAS:
        for key, f, hint in checked_fields(schema):
            if not f.metadata.get("check"):
                assert _base_type(hint) is bool or key in UNRANGED, f"{schema.__name__}.{key} declares no range"


def test_messages_name_key_value_and_what_is_allowed():
    cases = {
        "gamma=1.5": "gamma=1.5: must be in (0, 1]",
        "gamma=0": "gamma=0.0: must be in (0, 1]",
        "env.num_envs=0": "env.num_envs=0: must be >= 1",
        "heuristic.weight=nan": "heuristic.weight=nan: must be finite and >= 0",
        "time_limit_s=-1": "time_limit_s=-1.0: must be > 0, or null for no time limit",
        "pretrain.time_limit_s=0": "pretrain.time_limit_s=0.0: must be > 0, or null for no time limit",
        "pretrain.precision=fp16": "pretrain.precision=fp16: must be one of bf16, fp32",
        "eval_interval=0": "eval_interval=0: must be >= 1, or null for no periodic evaluation",
        "collector.num_workers=0": "collector.num_workers=0: must be >= 1",
        "model.hidden=[256,0]": "model.hidden=[256, 0]: must be a list of values each >= 1",
    }
    for override, expected in cases.items():
        with pytest.raises(ValueError) as info:
            validate(compose_train(override))
        assert str(info.value) == expected


def test_defaults_edges_and_nulls_are_valid():
    validate(OmegaConf.structured(TrainConfig))
    validate(TrainConfig())  # a dataclass instance too
    validate(OmegaConf.structured(EvaluateConfig), EvaluateConfig)
    validate(compose_train("gamma=1", "updates_per_batch=0", "eval_interval=null", "checkpoint_interval=null",
                           "time_limit_s=null", "max_grad_norm=null", "model.init_std=null", "env.density=0",
                           "heuristic.weight=0", "exploration.eps_end=0", "target_update.tau=1",
                           "stop_soc_ratio=1", "reference_fallback=LaCAM"))
    with pytest.raises(ValueError, match=r"^gamma=1.5: "):
        validate(TrainConfig(gamma=1.5))


@pytest.mark.parametrize(
    "overrides,match",
    [
        (["frames_per_batch=1000", "env.num_envs=64"],
         r"^frames_per_batch=1000: must be a multiple of env.num_envs=64 "),
        (["replay.memory_capacity=32", "replay.batch_size=64"], r"^replay.memory_capacity=32: must be >= "),
        (["algo=iql", "n_steps=3"], r"^n_steps=3: .*algo=dqn only"),
        (["env.curriculum_frames=100"], r"env.curriculum_frames needs env.kind=random"),
        (["env.min_size=5"],
         r"^env.min_size and env.min_density mix random maps: they need env.kind=random or maze, got seed"),
        (["env=random_10x10", "env.min_size=12"], r"^env.min_size=12: must be <= env.height and env.width \(10x10\)"),
        (["env=random_10x10", "env.min_size=2"], r"^env.min_size=2: must be >= 3"),
        (["env=random_10x10", "env.min_density=0.2"], r"^env.min_density=0.2: must be <= env.density=0.15"),
        (["env=random_10x10", "env.density=1.0"], r"^env.density=1.0: must be in \[0, 1\) \(a grid all blocks"),
        (["env=maze", "env.density=1.5"], r"^env.density=1.5: must be in \[0, 1\]"),
        (["model.agent_id=true"], r"^model.agent_id=true is for the per-agent algos"),
        (["model.distance_prior=0.2"], r"^model.distance_prior reads the BFS distance planes"),
        (["+model.hiden=[8]"], r"^model.hiden: not a key of this config .*did you mean model.hidden\?"),
        (["algo=iql", "observation=fov"], r"^observation=fov and model=comm go together"),
        (["algo=iql", "observation=fov_priority"],
         r"^observation=fov and model=comm go together.*got observation=fov_priority model="),
        (["observation=fov_priority", "model=comm"], r"act per agent: use algo=iql, vdn or qmix, not algo=dqn"),
        (["algo=iql", "observation=fov", "model=comm", "env.fov_radius=0"], r"^env.fov_radius=0: must be >= 1"),
        (["algo=iql", "observation=fov", "model=comm", "model.hidden=[30]"], r"model.hidden must be one width"),
    ],
)
def test_cross_checks_run_in_validate(overrides, match):
    with pytest.raises(ValueError, match=match):
        validate(compose_train(*overrides))


def test_library_entry_points_validate_before_writing(tmp_path):
    from mapf_torchrl.train import train

    with pytest.raises(ValueError, match=r"^gamma=1.5: must be in \(0, 1\]$"):
        train(compose_train("gamma=1.5"), tmp_path)
    cfg = OmegaConf.merge(OmegaConf.structured(EvaluateConfig), {"run_dir": str(tmp_path), "episodes": 0})
    with pytest.raises(ValueError, match=r"^episodes=0: must be >= 1$"):
        run_evaluation(cfg, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_null_intervals_evaluate_and_checkpoint_only_at_the_end(tmp_path):
    from mapf_torchrl.train import train

    cfg = compose_train("env=tiny_4x4", *tiny("total_frames=1536", "eval_interval=null", "checkpoint_interval=null",
                                              "gif=false", "threads=1"))
    result = train(cfg, tmp_path)
    assert [p["frames"] for p in result["curve"]] == [1536], "only the final evaluation"
    assert json.loads((tmp_path / "eval.json").read_text())["frames"] == 1536
    assert (tmp_path / "checkpoint.pt").is_file()


def test_evaluate_refuses_the_shield_beside_loop_break():
    cfg = OmegaConf.merge(OmegaConf.structured(EvaluateConfig), {"run_dir": "x", "shield": "pibt", "loop_break": True})
    with pytest.raises(ValueError, match="pick one"):
        validate(cfg, EvaluateConfig)
