"""``compile=true``: the shorthand, the refusals, and a compiled update that computes what the eager one does."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import step_mdp

from conftest import compose_train, refused_in_process, tiny
from mapf_torchrl import builders as B
from mapf_torchrl.algorithms import get_algo
from mapf_torchrl.cli import expand_shorthands
from mapf_torchrl.config import validate


def test_shorthands_spell_out_the_compile_node():
    assert expand_shorthands(["compile=true,false", "cudagraphs=false", "compile.mode=default", "seed=compile"]) == [
        "compile.enabled=true,false", "compile.cudagraphs=false", "compile.mode=default", "seed=compile"]
    cfg = compose_train("compile=true", "compile.mode=max-autotune-no-cudagraphs")
    assert cfg.compile.enabled and cfg.compile.mode == "max-autotune-no-cudagraphs"
    assert B.compile_mode(cfg) == "max-autotune-no-cudagraphs"
    assert B.compile_mode(compose_train("compile=true")) == "reduce-overhead"  # TorchRL's sota dqn's choice
    assert B.compile_mode(compose_train()) is None
    assert B.compile_kwargs(compose_train()) == {"compile_policy": False, "cudagraph_policy": False}


@pytest.mark.skipif(torch.cuda.is_available(), reason="refused where there is no CUDA device")
def test_cudagraphs_without_cuda_is_one_error(tmp_path):
    with pytest.raises(ValueError, match="cudagraphs=true captures CUDA graphs: it needs a CUDA device"):
        validate(compose_train(*tiny("cudagraphs=true", "device=auto")))
    proc = refused_in_process("train", *tiny("cudagraphs=true"), cwd=tmp_path)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: cudagraphs=true captures CUDA graphs: it needs a CUDA device, got device=cpu and no GPU here"]
    assert not list(tmp_path.iterdir()), "refused before Hydra makes a run dir"


def test_compiled_update_matches_the_eager_one():
    """One optimizer step of the compiled :meth:`Learner.optimize` gives the eager step's loss and weights."""
    cfg = compose_train(*tiny("env=tiny_4x4", "model.hidden=[32]", "replay.batch_size=32"))
    env = B.make_env(cfg, num_envs=8, device=torch.device("cpu"))
    learners = []
    for compiled in (False, True):
        torch.manual_seed(0)
        learner = get_algo(cfg).build(env)
        learner.compile("default" if compiled else None)
        learners.append(learner)
    td = env.reset()
    for _ in range(4):
        td = env.rand_step(td)
        learners[0].extend(td)
        td = step_mdp(td)
    sample = learners[0].replay.sample()
    before = [p.detach().clone() for p in learners[0].actor.parameters()]
    eager, compiled = (learner.optimize(sample.clone()) for learner in learners)
    torch.testing.assert_close(compiled["loss"], eager["loss"])
    for a, b in zip(learners[0].actor.parameters(), learners[1].actor.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    assert not all(torch.equal(a, b) for a, b in zip(before, learners[0].actor.parameters())), "the step trained"
