"""LoopBreaker: the greedy policy that never steps back into a joint configuration it has visited."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import step_mdp

from mapf_torchrl.envs.dynamics import (configuration_key, decode_joint_action, framed_cell_positions, framed_cells,
                                        framed_free_cells, joint_outcomes, joint_successors, resolve_framed_moves,
                                        solo_successors)
from mapf_torchrl.envs.grid import bfs_distances
from mapf_torchrl.envs.instances import RandomInstances
from mapf_torchrl.envs.mapf_env import MAPFEnv
from mapf_torchrl.evaluation import greedy_rollout
from mapf_torchrl.policies import LoopBreaker, ShortestPathPolicy


def random_env(action_mode="joint", num_agents=3, batch=8, seed=0, max_steps=24) -> MAPFEnv:
    source = RandomInstances(10, 10, num_agents, 0.2, chunk=64)
    return MAPFEnv(source=source, batch_size=(batch,), seed=seed, max_steps=max_steps, action_mode=action_mode,
                   observation="distance")


class FixedValues(torch.nn.Module):
    """A stand-in Q-network: action values from ``values(td)``, greedy action their arg-max."""

    def __init__(self, env: MAPFEnv, values):
        super().__init__()
        self.env, self.values = env, values

    def forward(self, td):
        q = self.values(td)
        if self.env.factored:
            td["agents", "action_value"], td["agents", "action"] = q, q.argmax(-1)
        else:
            td["action_value"], td["action"] = q, q.argmax(-1)
        return td


def stay_values(env: MAPFEnv):
    """Every agent prefers to stay: the plain greedy policy revisits its start forever."""
    n, B = env.num_agents, env.batch_size[0]
    if env.factored:
        return lambda td: torch.tensor([0.0, 0.1, 0.2, 0.3, 1.0]).expand(B, n, 5).clone()
    stays = decode_joint_action(torch.arange(5**n), n).eq(4).sum(-1).float()
    return lambda td: (stays + 0.01 * torch.arange(5**n)).expand(B, -1).clone()


def test_joint_successors_apply_each_joint_action_by_the_env_rules():
    env = random_env(num_agents=2)
    td = env.reset()
    here, free = framed_cells(td["positions"], env.width), framed_free_cells(td["grid"])
    joint = decode_joint_action(torch.arange(25), 2)
    succ, cancelled = joint_outcomes(here, free, env.width, joint)
    assert succ.shape == cancelled.shape == (8, 25, 2)
    assert torch.equal(joint_successors(here, free, env.width, joint), succ)
    for j in range(25):
        cells, collided = resolve_framed_moves(here, joint[j].expand(8, 2), free, env.width)
        assert torch.equal(succ[:, j], cells) and torch.equal(cancelled[:, j], collided)


def test_configuration_key_tells_configurations_apart_and_refuses_overflow():
    cells = torch.tensor([[3, 7], [7, 3], [3, 8], [3, 7]])
    keys = configuration_key(cells, 144)
    assert keys[0] == keys[3] and len(set(keys[:3].tolist())) == 3  # agent order matters
    with pytest.raises(ValueError, match="int64"):
        configuration_key(torch.zeros(1, 9, dtype=torch.long), 144)


def total_bfs_distance(td, cells, width: int) -> torch.Tensor:
    """Σ over agents of the BFS distance to their goals from framed cells ``(B, J, n)``, straight from the grid."""
    fields = bfs_distances(td["grid"], td["goals"])  # (B, n, H, W)
    rc = framed_cell_positions(td["grid"].shape[-2], width, cells.device)[cells]  # (B, J, n, 2)
    b = torch.arange(cells.shape[0])[:, None, None]
    i = torch.arange(cells.shape[-1])[None, None, :]
    return fields[b, i, rc[..., 0], rc[..., 1]].sum(-1)


def test_goal_distances_are_the_bfs_distances_of_any_configuration():
    env = random_env("factored")
    td = env.reset()
    here = framed_cells(td["positions"], env.width)
    succ = joint_successors(here, framed_free_cells(td["grid"]), env.width, decode_joint_action(torch.arange(125), 3))
    assert torch.equal(env.goal_distances(succ).sum(-1).long(), total_bfs_distance(td, succ, env.width))
    assert torch.equal(env.goal_distances(here).long().sum(-1), total_bfs_distance(td, here[:, None], env.width)[:, 0])


@pytest.mark.parametrize("escape", ["value", "distance", "handover"])
@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_loop_breaker_keeps_fresh_greedy_actions_and_avoids_visited_ones(action_mode, escape):
    env = random_env(action_mode)
    gen = torch.Generator().manual_seed(0)
    shape = (8, 3, 5) if env.factored else (8, 125)
    policy = FixedValues(env, lambda td: torch.randn(shape, generator=gen))
    breaker, visited = LoopBreaker(env, escape), [set() for _ in range(8)]
    joint = decode_joint_action(torch.arange(125), 3)
    td, changed, handed_over = env.reset(), 0, [False] * 8
    for _ in range(env.max_steps):
        td = policy(td)
        greedy = td["agents", "action"].clone() if env.factored else joint[td["action"]]
        here = framed_cells(td["positions"], env.width)
        for b, key in enumerate(configuration_key(here, 144).tolist()):
            visited[b].add(key)
        td = breaker(td)
        chosen = td["agents", "action"] if env.factored else joint[td["action"]]
        free = framed_free_cells(td["grid"])
        after = lambda a: configuration_key(resolve_framed_moves(here, a, free, env.width)[0], 144).tolist()  # noqa: E731
        successors = joint_successors(here, free, env.width, joint)
        fresh = configuration_key(successors, 144)
        chosen_cells = resolve_framed_moves(here, chosen, free, env.width)[0]
        distance, chosen_distance = (total_bfs_distance(td, c, env.width) for c in (successors, chosen_cells[:, None]))
        for b, (g, c) in enumerate(zip(after(greedy), after(chosen))):
            new = [j for j, k in enumerate(fresh[b].tolist()) if k not in visited[b]]
            handed_over[b] |= escape == "handover" and g in visited[b]
            if g not in visited[b] and not handed_over[b]:
                assert torch.equal(chosen[b], greedy[b]), "a greedy action into a new configuration is kept"
            elif new:
                assert c not in visited[b], "a loop is left for a configuration not yet visited"
                if escape != "value":
                    assert chosen_distance[b, 0] == distance[b, new].min(), "towards the goals"
                changed += 1
        td = env.step(td)["next"]
    assert changed > 0


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_loop_break_moves_a_policy_that_would_stay_forever(action_mode):
    env = random_env(action_mode, max_steps=12)
    policy = FixedValues(env, stay_values(env))
    rollout, _ = greedy_rollout(policy, env)
    assert (rollout["next", "positions"] == rollout["positions"][:, :1]).all(), "plain greedy never moves"
    env.set_seed(0)
    rollout, _ = greedy_rollout(policy, env, loop_break=True)
    keys = configuration_key(framed_cells(rollout["next", "positions"], env.width), 144)  # (B, T)
    for b in range(8):
        done = rollout["next", "done"][b].squeeze(-1).nonzero()
        row = keys[b, : int(done[0]) + 1 if len(done) else None].tolist()
        assert len(set(row)) == len(row), "no configuration is entered twice"


def test_loop_breaker_refuses_too_many_agents():
    env = MAPFEnv(source=RandomInstances(10, 10, 6, 0.1, chunk=8), batch_size=(2,), seed=0, action_mode="factored",
                  observation="distance")
    with pytest.raises(ValueError, match="num_agents=6"):
        LoopBreaker(env)


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_loop_breaker_is_a_tensordict_module_that_resets(action_mode):
    """It names what it reads and writes, and reset() starts a new rollout: the same actions as a fresh one."""
    from tensordict.nn import TensorDictModuleBase

    env = random_env(action_mode)
    breaker = LoopBreaker(env, "distance")
    assert isinstance(breaker, TensorDictModuleBase)
    values, action = ("agents", "action_value"), ("agents", "action")
    if action_mode == "joint":
        values, action = "action_value", "action"
    assert breaker.in_keys == ["positions", "grid", values] and breaker.out_keys == [action]
    policy = FixedValues(env, stay_values(env))

    def actions(module):
        env.set_seed(3)
        td, out = env.reset(), []
        for _ in range(6):
            td = module(policy(td))
            out.append(td[action].clone())
            td = step_mdp(env.step(td))
        return torch.stack(out)

    first = actions(breaker)
    breaker.reset()
    assert torch.equal(actions(breaker), first)
    assert torch.equal(actions(LoopBreaker(env, "distance")), first)


def test_loop_breaker_refuses_an_unknown_escape():
    with pytest.raises(ValueError, match="loop_escape='nearest'.*'distance'"):
        LoopBreaker(random_env(), "nearest")


def test_solo_successors_move_one_agent_by_the_env_rules():
    env = random_env(num_agents=3)
    td = env.reset()
    here, free = framed_cells(td["positions"], env.width), framed_free_cells(td["grid"])
    cells = solo_successors(here, free, env.width)
    for i in range(3):
        for a in range(5):
            alone, _ = resolve_framed_moves(here[:, i:i + 1], torch.full((8, 1), a), free, env.width)
            assert torch.equal(cells[:, i, a], alone[:, 0])


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_shortest_path_policy_walks_shortest_paths(action_mode):
    env = random_env(action_mode, num_agents=2, batch=32, max_steps=64)
    td0 = env.reset()
    start = framed_cells(td0["positions"], env.width)
    shortest = total_bfs_distance(td0, start[:, None], env.width)[:, 0]
    env.set_seed(0)
    rollout, final = greedy_rollout(ShortestPathPolicy(env), env)
    assert torch.equal(rollout[:, 0]["positions"], td0["positions"]), "the same instances"
    solved = final["terminated"].squeeze(-1)
    soc = final["arrival_step"].sum(-1)[solved]
    assert (soc >= shortest[solved]).all()
    assert (soc == shortest[solved]).sum() >= 24, "each agent on a shortest path, no step wasted, unless they meet"


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
def test_shortest_path_policy_scores_joint_outcomes_and_lets_values_break_its_ties(action_mode):
    env = random_env(action_mode, num_agents=3, max_steps=12)
    shape = (8, 3, 5) if env.factored else (8, 125)
    joint = decode_joint_action(torch.arange(125), 3)
    for tie_break in (None, FixedValues(env, lambda td: torch.randn(shape, generator=gen))):
        gen, td, avoided = torch.Generator().manual_seed(1), env.reset(), 0
        policy = ShortestPathPolicy(env, joint=True, tie_break=tie_break)
        for _ in range(env.max_steps):  # agents reach their goals, where bumping ties with staying
            here, free = framed_cells(td["positions"], env.width), framed_free_cells(td["grid"])
            distance = total_bfs_distance(td, joint_successors(here, free, env.width, joint), env.width)
            cancelled = torch.stack([resolve_framed_moves(here, joint[j].expand(8, 3), free, env.width)[1].any(-1)
                                     for j in range(125)], 1)  # (8, 125)
            nearest = distance == distance.min(-1, keepdim=True).values
            clean = nearest & ~cancelled
            preferred = torch.where(clean.any(-1, keepdim=True), clean, nearest)
            avoided += int((preferred != nearest).any(-1).sum())
            state = gen.get_state()
            td = policy(td)
            chosen = td["agents", "action"] if env.factored else joint[td["action"]]
            index = (chosen.unsqueeze(1) == joint).all(-1).float().argmax(-1)  # (8,) joint ids
            assert preferred.gather(1, index[:, None]).all(), "nearest the goals, without a cancelled move if it can"
            if tie_break is not None:
                gen.set_state(state)
                q = tie_break(td.clone())
                q = q["action_value"] if not env.factored else sum(
                    q["agents", "action_value"][:, i, joint[:, i]] for i in range(3))
                assert torch.equal(index, q.masked_fill(~preferred, -torch.inf).argmax(-1)), "the best-valued"
            td = env.step(td)["next"]
        assert avoided > 0, "some ties were between a bump and a clean move"
    with pytest.raises(ValueError, match="joint=True"):
        ShortestPathPolicy(env, joint=False, tie_break=tie_break)


def test_loop_break_follows_a_policy_that_ranks_joint_actions_on_a_factored_env():
    env = random_env("factored", max_steps=24)
    rollout, _ = greedy_rollout(ShortestPathPolicy(env, joint=True), env, loop_break=True)
    keys = configuration_key(framed_cells(rollout["next", "positions"], env.width), 144)
    for b in range(8):
        done = rollout["next", "done"][b].squeeze(-1).nonzero()
        row = keys[b, : int(done[0]) + 1 if len(done) else None].tolist()
        assert len(set(row)) == len(row), "no configuration is entered twice"


def dead_end_env(action_mode: str) -> MAPFEnv:
    """One agent in a 1x4 corridor, its goal east; :func:`west_values` walk it into the west dead end."""
    grid = torch.zeros(1, 4, dtype=torch.long).numpy()
    return MAPFEnv(grid, [[0, 1]], [[0, 3]], batch_size=(4,), max_steps=8, seed=0, action_mode=action_mode,
                   observation="distance")


def west_values(shape, gen):
    """Random values with "left" (action 3) far ahead: at the dead end, every successor has been visited."""
    return lambda td: torch.randn(shape, generator=gen) + 10.0 * (torch.arange(5) == 3).expand(shape)


@pytest.mark.parametrize("action_mode", ["joint", "factored"])
@pytest.mark.parametrize("make_env", [random_env, dead_end_env], ids=["random_10x10", "dead_end_1x4"])
def test_loop_breaker_value_escape_is_the_brute_force_argmax_over_unvisited_successors(make_env, action_mode):
    """Every one of the 5ⁿ joint actions applied by the env's rules: the breaker keeps a greedy action into a new
    configuration, else takes the best-valued joint action into a new one, else (all visited) the greedy one."""
    env = make_env(action_mode)
    B, n = env.batch_size[0], env.num_agents
    joint = decode_joint_action(torch.arange(5**n), n)
    gen = torch.Generator().manual_seed(3)
    shape = (B, n, 5) if env.factored else (B, 5**n)
    values = west_values(shape, gen) if make_env is dead_end_env else lambda td: torch.randn(shape, generator=gen)
    policy = FixedValues(env, values)
    breaker, visited = LoopBreaker(env, "value"), [set() for _ in range(B)]
    td, counts = env.reset(), {"kept": 0, "escaped": 0, "all_visited": 0}
    ended = torch.zeros(B, dtype=torch.bool)
    for _ in range(env.max_steps):
        td = policy(td)
        q = td["action_value"] if not env.factored else sum(td["agents", "action_value"][:, i, joint[:, i]]
                                                             for i in range(n))  # (B, 5ⁿ)
        greedy = q.argmax(-1)
        here, free = framed_cells(td["positions"], env.width), framed_free_cells(td["grid"])
        for b, key in enumerate(configuration_key(here, (env.height + 2) * (env.width + 2)).tolist()):
            visited[b].add(key)
        after = torch.stack([configuration_key(resolve_framed_moves(here, joint[j].expand(B, n), free, env.width)[0],
                                               (env.height + 2) * (env.width + 2)) for j in range(5**n)], 1)
        td = breaker(td)
        chosen = (td["agents", "action"].unsqueeze(1) == joint).all(-1).float().argmax(-1) if env.factored \
            else td["action"]
        for b in range(B):
            if ended[b]:
                continue
            new = [j for j in range(5**n) if after[b, j].item() not in visited[b]]
            if after[b, greedy[b]].item() not in visited[b]:
                expected, case = greedy[b], "kept"
            elif new:
                expected, case = max(new, key=lambda j: q[b, j].item()), "escaped"
            else:
                expected, case = greedy[b], "all_visited"
            assert int(chosen[b]) == int(expected), f"{case}: element {b} took {int(chosen[b])}, not {int(expected)}"
            counts[case] += 1
        td = env.step(td)["next"]
        ended |= td["done"].squeeze(-1)
        if bool(ended.all()):
            break
    if make_env is dead_end_env:  # west into the dead end, then every step stuck there
        assert counts == {"kept": B, "escaped": 0, "all_visited": B * (env.max_steps - 1)}, counts
    else:
        assert counts["kept"] > 0 and counts["escaped"] > 0, counts
