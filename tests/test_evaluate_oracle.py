"""``evaluate()`` against an oracle: CBS plans played through it must score exactly the optimum, row by row."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from conftest import run_cli
from mapf_torchrl.envs.dynamics import STAY, encode_joint_action
from mapf_torchrl.envs.grid import Instance
from mapf_torchrl.envs.instances import RandomInstances
from mapf_torchrl.envs.mapf_env import MAPFEnv
from mapf_torchrl.evaluation import OptimumCache, evaluate, obstacle_density
from mapf_torchrl.planners import plan_cache_key

BATCH, EPISODES, SEED = 4, 10, 7  # 3 batches, the last one only half used


def make_env(action_mode: str) -> MAPFEnv:
    source = RandomInstances(10, 10, 3, 0.2, chunk=64, split="eval")
    return MAPFEnv(source=source, batch_size=(BATCH,), seed=SEED, max_steps=64, action_mode=action_mode,
                   observation="distance")


def instance_key(grid, starts, goals) -> tuple:
    return tuple(np.asarray(x.cpu() if torch.is_tensor(x) else x, dtype=np.int64).tobytes()
                 for x in (grid, starts, goals))


def reference_instances(action_mode: str, batches: int) -> list[tuple]:
    """The instances ``evaluate`` should play, drawn independently: one reset of the reseeded env per batch."""
    env, out = make_env(action_mode), []
    env.set_seed(SEED)
    for _ in range(batches):
        td = env.reset()
        out += [(td["grid"][b].long().numpy(), td["positions"][b].numpy(), td["goals"][b].numpy())
                for b in range(BATCH)]
    return out


class PlanPlayer(torch.nn.Module):
    """Plays each batch element's CBS plan: the instance is read off the td at step 0 and looked up in ``plans``.

    Records the instances in the order it met them (``played``).
    """

    def __init__(self, env: MAPFEnv, plans: dict):
        super().__init__()
        self.env, self.plans, self.current, self.played = env, plans, [None] * BATCH, []

    def forward(self, td):
        n, step = self.env.num_agents, td["step_count"].squeeze(-1)
        actions = torch.full((BATCH, n), STAY, dtype=torch.long)
        for b in range(BATCH):
            if int(step[b]) == 0:
                key = instance_key(td["grid"][b], td["positions"][b], td["goals"][b])
                self.current[b] = self.plans[key].actions()
                self.played.append(key)
            plan = self.current[b]
            if int(step[b]) < len(plan):
                actions[b] = plan[int(step[b])]
        if self.env.factored:
            td["agents", "action"] = actions
        else:
            td["action"] = encode_joint_action(actions)
        return td


class Stay(torch.nn.Module):
    def __init__(self, env: MAPFEnv):
        super().__init__()
        self.env = env

    def forward(self, td):
        actions = torch.full((BATCH, self.env.num_agents), STAY, dtype=torch.long)
        if self.env.factored:
            td["agents", "action"] = actions
        else:
            td["action"] = encode_joint_action(actions)
        return td


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_cbs_plans_played_through_evaluate_score_the_optimum_on_their_own_instances(action_mode):
    batches = -(-EPISODES // BATCH)
    instances = reference_instances(action_mode, batches)
    optimum = OptimumCache(20.0)
    plans = {instance_key(*inst): optimum(*inst) for inst in instances}
    assert all(p.optimal for p in plans.values())
    socs = [plans[instance_key(*inst)].sum_of_costs for inst in instances[:EPISODES]]
    assert len(set(socs)) > 3, "instances of different optimal costs, so that a mismatched row would show"

    env = make_env(action_mode)
    env.reset()  # the env is used before: evaluate's seed= must rewind its stream
    player = PlanPlayer(env, plans)
    metrics, _ = evaluate(player, env, EPISODES, optimum, seed=SEED, keep_rollout=False)
    assert player.played == [instance_key(*inst) for inst in instances], "evaluate plays the reseeded stream in order"
    assert metrics["episodes"] == EPISODES
    assert metrics["success_rate"] == 1.0 and metrics["soc_ratio"] == 1.0 and metrics["makespan_ratio"] == 1.0
    assert metrics["collisions_per_episode"] == 0.0
    assert metrics["sum_of_costs"] == metrics["optimal_sum_of_costs"] == np.mean(socs)
    for row, inst in zip(metrics["rows"], instances):
        plan = plans[instance_key(*inst)]
        assert (row["soc"], row["opt_soc"]) == (plan.sum_of_costs, plan.sum_of_costs)
        assert (row["makespan"], row["opt_makespan"]) == (plan.makespan, plan.makespan)
        assert row["density"] == obstacle_density(inst[0]) and row["reference"] == "cbs"
        assert row["instance"] == plan_cache_key(Instance(*inst)), "rows name their instance, to pair two policies"

    again, _ = evaluate(PlanPlayer(env, plans), env, EPISODES, optimum, seed=SEED, keep_rollout=False)
    assert again["rows"] == metrics["rows"], "the same seed, the same episodes"

    stay, _ = evaluate(Stay(env), env, EPISODES, optimum, seed=SEED, keep_rollout=False)
    assert stay["success_rate"] == 0.0 and math.isnan(stay["soc_ratio"])
    assert [r["opt_soc"] for r in stay["rows"]] == socs, "unsolved rows still carry their own optimum"
    assert stay["optimal_sum_of_costs"] == np.mean(socs)


def test_evaluate_cli_on_the_eval_seed_reproduces_the_training_s_final_eval(trained_run, tmp_path):
    """The checkpoint reloaded by ``python -m mapf_torchrl.evaluate`` scores what the training scored last."""
    run = trained_run.run_dir
    trained = json.loads((run / "eval.json").read_text())
    proc = run_cli("evaluate", f"run_dir={run}", f"episodes={trained['episodes']}", "gif=false", cwd=tmp_path)
    out = Path(proc.stdout.strip().splitlines()[-1].split("|")[-1].strip())
    reloaded = json.loads((out / "eval.json").read_text())
    assert reloaded["seed"] == yaml.safe_load((run / "config.yaml").read_text())["env"]["eval_seed"]
    keys = [k for k in trained["curve"][-1] if k not in ("frames", "wall_time_s")]
    assert {"success_rate", "soc_ratio", "sum_of_costs", "optimal_sum_of_costs", "isr"} <= set(keys)
    assert {k: reloaded[k] for k in keys} == {k: trained[k] for k in keys}
