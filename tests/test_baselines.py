"""Baselines: CBS against the project's exact joint-space search, plan utilities, failure reporting."""

from __future__ import annotations

import dataclasses
import functools
import re
import warnings

import numpy as np
import pytest
import torch

from mapf_torchrl.planners import (
    LACAM_STAR_ITERATIONS,
    Plan,
    PlanningError,
    PlanningWarning,
    exhaustive_optimal,
    path_costs,
    plan_to_actions,
    plan_to_joint_actions,
    solve,
    solve_lacam_star,
    solve_optimal,
    solve_suboptimal,
    validate_plan,
)
from mapf_torchrl.envs.dynamics import decode_joint_action, resolve_moves
from mapf_torchrl.envs.grid import validate_instance
from mapf_torchrl.envs.instances import seed_instance

SEED_SOC = {2: 19, 3: 30, 4: 40}  # documented in mapf_torchrl/envs/instances.py


@functools.cache
def seed_cbs(n: int) -> Plan:
    inst = seed_instance(n)
    # No time limit: the expansion budget ends it, so the outcome does not depend on how loaded the machine is.
    return solve_optimal(inst.grid.astype(int), inst.starts, inst.goals, time_limit=None)


def seed_args(n: int):
    inst = seed_instance(n)
    return inst.grid.astype(int), inst.starts, inst.goals


# --------------------------------------------------------------------------- tiny instances

#: Hand-made corridors where agents must wait, dodge into a pocket, or leave their goal.
CORRIDORS = [
    # head-on swap in a 1x4 corridor with one pocket below column 2
    ([[0, 0, 0, 0], [1, 1, 0, 1]], [(0, 0), (0, 3)], [(0, 3), (0, 0)]),
    # head-on swap in a longer corridor, pocket in the middle
    ([[0, 0, 0, 0, 0], [1, 1, 0, 1, 1]], [(0, 0), (0, 4)], [(0, 4), (0, 0)]),
    # three agents through a T junction
    ([[0, 0, 0, 0, 0], [1, 1, 0, 1, 1], [1, 1, 0, 1, 1]], [(0, 0), (0, 4), (2, 2)], [(0, 4), (0, 0), (0, 2)]),
    # agent 0 starts on its goal in the corridor and must step aside for agent 1
    ([[0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 0, 1]], [(0, 4), (0, 0)], [(0, 4), (0, 5)]),
    # two agents chasing each other around a 2x3 ring
    ([[0, 0, 0], [0, 0, 0]], [(0, 0), (1, 2)], [(1, 2), (0, 0)]),
]


def tiny_instances(count: int, seed: int = 0):
    """``count`` feasible random instances on 3x3..4x4 grids with 0-3 blocks and 2-3 agents."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        h, w = (int(v) for v in rng.integers(3, 5, size=2))
        grid = np.zeros((h, w), dtype=int)
        grid.flat[rng.permutation(h * w)[: int(rng.integers(0, 4))]] = 1
        n = int(rng.integers(2, 4))
        free = np.flatnonzero(grid.reshape(-1) == 0)
        cells = rng.permutation(free)[: 2 * n]
        rc = np.stack([cells // w, cells % w], axis=1)
        try:
            validate_instance(grid, rc[:n], rc[n:])
        except ValueError:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PlanningWarning)
            exact = exhaustive_optimal(grid, rc[:n], rc[n:])
        if exact.status == "infeasible":  # jointly unsolvable: CBS would only time out
            continue
        out.append((grid, rc[:n], rc[n:], exact))
    return out


TINY = tiny_instances(40)


@pytest.mark.parametrize("index", range(len(TINY)))
def test_cbs_matches_exhaustive_on_random_tiny_instances(index):
    grid, starts, goals, exact = TINY[index]
    assert exact.status == "optimal" and exact.algorithm == "exhaustive"
    cbs = solve_optimal(grid, starts, goals, time_limit=10.0)
    assert cbs.status == "optimal" and cbs.solved and cbs.optimal
    assert cbs.sum_of_costs == exact.sum_of_costs
    for plan in (cbs, exact):
        validate_plan(grid, starts, goals, plan.paths)
        assert plan.sum_of_costs == sum(path_costs(plan.paths))
        assert plan.makespan == max(len(p) - 1 for p in plan.paths)


@pytest.mark.parametrize("grid,starts,goals", CORRIDORS)
def test_cbs_matches_exhaustive_on_corridors(grid, starts, goals):
    exact = exhaustive_optimal(grid, starts, goals)
    dijkstra = exhaustive_optimal(grid, starts, goals, use_heuristic=False)
    cbs = solve_optimal(grid, starts, goals)
    assert exact.status == dijkstra.status == cbs.status == "optimal"
    assert exact.sum_of_costs == dijkstra.sum_of_costs == cbs.sum_of_costs
    validate_plan(grid, starts, goals, cbs.paths)
    validate_plan(grid, starts, goals, exact.paths)


def test_swap_in_corridor_forces_a_detour():
    grid, starts, goals = CORRIDORS[0]
    plan = exhaustive_optimal(grid, starts, goals)
    # Individually 3 + 3; one agent must duck into the pocket and come back: 3 + 5.
    assert plan.sum_of_costs == 8 and plan.makespan == 5


def test_leaving_the_goal_pays_the_waits_before_it():
    # Agent 0 sits on its goal for 3 steps, steps into the pocket at t=4 and back at t=5,
    # so its cost is 5 (not 2): waits on the goal count once the agent leaves it.
    grid, starts, goals = CORRIDORS[3]
    for plan in (exhaustive_optimal(grid, starts, goals), solve_optimal(grid, starts, goals)):
        assert plan.sum_of_costs == 10
        assert path_costs(plan.paths) == [5, 5]


def test_dijkstra_and_astar_agree_on_random_tiny_instances():
    for grid, starts, goals, exact in TINY[:8]:
        assert exhaustive_optimal(grid, starts, goals, use_heuristic=False).sum_of_costs == exact.sum_of_costs


def test_exhaustive_reports_infeasible_instances():
    with pytest.warns(PlanningWarning, match="infeasible"):
        plan = exhaustive_optimal([[0, 0]], [(0, 0), (0, 1)], [(0, 1), (0, 0)])
    assert plan.status == "infeasible" and not plan.solved and plan.paths is None
    with pytest.raises(PlanningError):
        exhaustive_optimal([[0, 0]], [(0, 0), (0, 1)], [(0, 1), (0, 0)], strict=True)


def test_exhaustive_step_limit():
    grid, starts, goals = CORRIDORS[1]
    with pytest.warns(PlanningWarning, match="max_steps=3"):
        plan = exhaustive_optimal(grid, starts, goals, max_steps=3)
    assert plan.status == "step_limit" and not plan.solved


def test_exhaustive_refuses_large_instances():
    with pytest.raises(ValueError, match="tiny instances"):
        exhaustive_optimal(*seed_args(3))
    with pytest.raises(ValueError, match="tiny instances"):
        exhaustive_optimal(np.zeros((3, 3), int), [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)],
                           [(2, 0), (2, 1), (2, 2), (1, 2), (0, 0)])


# --------------------------------------------------------------------------- seed instances, CBS validity


@pytest.mark.parametrize("n", [2, 3, 4])
def test_seed_instances_cbs_soc(n):
    plan = seed_cbs(n)
    assert plan.status == "optimal" and plan.algorithm == "cbs"
    assert plan.sum_of_costs == SEED_SOC[n]
    grid, starts, goals = seed_args(n)
    validate_plan(grid, starts, goals, plan.paths)
    assert len(plan.paths) == n
    for i in range(n):
        assert plan.paths[i][0] == tuple(starts[i].tolist()) and plan.paths[i][-1] == tuple(goals[i].tolist())
        assert all(isinstance(c, tuple) and all(type(v) is int for v in c) for c in plan.paths[i])
    assert plan.sum_of_costs > sum(len(p) - 1 for p in _individual_paths(n))  # agents must coordinate


def _individual_paths(n):
    grid, starts, goals = seed_args(n)
    return [solve_optimal(grid, [s], [g]).paths[0] for s, g in zip(starts, goals)]


def test_plan_is_frozen():
    plan = seed_cbs(2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.status = "feasible"


def test_validate_plan_catches_conflicts():
    grid = [[0, 0, 0]]
    with pytest.raises(ValueError, match="swap"):
        validate_plan(grid, [(0, 0), (0, 1)], [(0, 1), (0, 0)], [[(0, 0), (0, 1)], [(0, 1), (0, 0)]])
    with pytest.raises(ValueError, match="vertex"):
        validate_plan(grid, [(0, 0), (0, 2)], [(0, 1), (0, 0)],
                      [[(0, 0), (0, 1)], [(0, 2), (0, 1), (0, 1), (0, 0)]])
    with pytest.raises(ValueError, match="vertex"):  # parked agents keep occupying their goal
        validate_plan(grid, [(0, 0), (0, 2)], [(0, 1), (0, 0)],
                      [[(0, 0), (0, 1)], [(0, 2), (0, 2), (0, 1), (0, 0)]])
    with pytest.raises(ValueError, match="not at its goal"):
        validate_plan(grid, [(0, 0)], [(0, 2)], [[(0, 0), (0, 1)]])
    # following is allowed
    validate_plan(grid, [(0, 0), (0, 1)], [(0, 1), (0, 2)], [[(0, 0), (0, 1)], [(0, 1), (0, 2)]])


# --------------------------------------------------------------------------- failure reporting and bad input


def test_timeout_is_reported_not_raised():
    with pytest.warns(PlanningWarning, match="time limit"):
        plan = solve_optimal(*seed_args(4), time_limit=1e-9)
    assert plan.status == "timeout" and not plan.solved
    assert "1e-09 s" in plan.reason
    assert plan.paths is None and plan.sum_of_costs is None and plan.makespan is None
    with pytest.raises(ValueError, match="no paths"):
        plan.actions()


def test_timeout_strict_raises():
    with pytest.raises(PlanningError, match="time limit"):
        solve_optimal(*seed_args(4), time_limit=1e-9, strict=True)


def test_expansion_limit_is_reported():
    with pytest.warns(PlanningWarning, match="expansion limit"):
        plan = solve_optimal(*seed_args(3), max_expansions=2)
    assert plan.status == "expansion_limit" and not plan.solved


BAD_INPUTS = [
    ([[0, 0], [0]], [(0, 0)], [(0, 1)]),  # ragged
    ([[0, 2], [0, 0]], [(0, 0)], [(1, 1)]),  # not 0/1
    ([[0, 1], [0, 0]], [(0, 1)], [(1, 1)]),  # start on a block
    ([[0, 0], [0, 0]], [(0, 0), (0, 0)], [(1, 0), (1, 1)]),  # duplicate starts
    ([[0, 0], [0, 0]], [(0, 0), (0, 1)], [(1, 0)]),  # mismatched counts
    ([[0, 0], [0, 0]], [(0, 0)], [(5, 5)]),  # off the grid
    ([[0, 1, 0]], [(0, 0)], [(0, 2)]),  # unreachable
]


@pytest.mark.parametrize("grid,starts,goals", BAD_INPUTS)
@pytest.mark.parametrize("solver", [solve_optimal, solve_suboptimal, exhaustive_optimal])
def test_bad_input_raises_value_error(solver, grid, starts, goals):
    with pytest.raises(ValueError):
        solver(grid, starts, goals)


def test_unknown_suboptimal_algorithm():
    with pytest.raises(ValueError, match="unknown algorithm"):
        solve_suboptimal(*seed_args(2), algorithm="nope")
    with pytest.raises(ValueError, match="solve_optimal"):
        solve_suboptimal(*seed_args(2), algorithm="cbs")


# --------------------------------------------------------------------------- plan_to_actions


def test_plan_to_actions_pads_with_stay():
    paths = [[(1, 1), (0, 1), (0, 2), (1, 2), (1, 1)], [(2, 2), (2, 2), (2, 1)], [(3, 3)]]
    actions = plan_to_actions(paths)
    assert actions.dtype == torch.long and actions.shape == (4, 3)
    assert actions[:, 0].tolist() == [0, 2, 1, 3]  # up, right, down, left
    assert actions[:, 1].tolist() == [4, 3, 4, 4]
    assert actions[:, 2].tolist() == [4, 4, 4, 4]
    joint = plan_to_joint_actions(paths)
    assert torch.equal(decode_joint_action(joint, 3), actions)


def test_plan_to_actions_replays_through_dynamics():
    plan = seed_cbs(3)
    grid, _, _ = seed_args(3)
    blocked = torch.as_tensor(grid, dtype=torch.bool).unsqueeze(0)
    pos = torch.tensor([p[0] for p in plan.paths]).unsqueeze(0)
    for t, a in enumerate(plan.actions()):
        pos, collided = resolve_moves(pos, a.unsqueeze(0), blocked)
        assert not collided.any()
        assert pos[0].tolist() == [list(p[min(t + 1, len(p) - 1)]) for p in plan.paths]


@pytest.mark.parametrize(
    "paths",
    [
        [[(0, 0), (0, 2)]],  # jump
        [[(0, 0), (1, 1)]],  # diagonal
        [[(0, 0)], [(1, 1), (1, 2), (3, 2)]],  # second agent jumps
        [[]],  # empty path
        [],  # no agents
    ],
)
def test_plan_to_actions_rejects_invalid_paths(paths):
    with pytest.raises(ValueError):
        plan_to_actions(paths)


# --------------------------------------------------------------------------- suboptimal solver


@pytest.mark.parametrize("n", [2, 3, 4])
def test_lacam_seed_instances_valid_and_not_better_than_cbs(n):
    grid, starts, goals = seed_args(n)
    plan = solve_suboptimal(grid, starts, goals, algorithm="lacam", time_limit=10.0)
    assert plan.status == "feasible" and plan.solved and not plan.optimal
    assert plan.algorithm == "lacam"
    validate_plan(grid, starts, goals, plan.paths)
    assert plan.sum_of_costs >= seed_cbs(n).sum_of_costs
    assert plan.sum_of_costs == sum(path_costs(plan.paths))


def test_lacam_tiny_instances_not_better_than_optimum():
    for grid, starts, goals, exact in TINY[:20]:
        plan = solve_suboptimal(grid, starts, goals, time_limit=5.0)
        assert plan.status == "feasible", plan.reason
        validate_plan(grid, starts, goals, plan.paths)
        assert plan.sum_of_costs >= exact.sum_of_costs


@pytest.mark.parametrize("algorithm", ["lns", "pibt", "prioritized", "wcbs"])
def test_other_suboptimal_solvers_give_valid_plans(algorithm):
    grid, starts, goals = seed_args(3)
    plan = solve_suboptimal(grid, starts, goals, algorithm=algorithm, time_limit=0.5)
    assert plan.status == "feasible" and plan.algorithm == algorithm
    validate_plan(grid, starts, goals, plan.paths)
    assert plan.sum_of_costs >= SEED_SOC[3]


# --------------------------------------------------------------------------- lacam_star (the LaCAM3 port)


def _mazes(count: int, side: int, n: int, seed: int):
    """``count`` POGEMA-style mazes of ``side`` × ``side`` with ``n`` agents, as numpy instances."""
    from mapf_torchrl.envs.grid import Instance, sample_maze_instances

    grids, starts, goals = sample_maze_instances(count, side, side, n, 1.0, torch.Generator().manual_seed(seed))
    return [Instance(g.numpy(), s.numpy(), t.numpy()) for g, s, t in zip(grids, starts, goals)]


@pytest.mark.parametrize("refine", [0, 2_000])
def test_lacam_star_plans_are_valid_and_never_below_the_optimum(refine):
    for grid, starts, goals, exact in TINY:
        plan = solve_lacam_star(grid, starts, goals, time_limit=None, refine_iterations=refine)
        assert plan.status == "feasible" and plan.algorithm == "lacam_star", plan.reason
        validate_plan(grid, starts, goals, plan.paths)
        assert plan.sum_of_costs >= exact.sum_of_costs


@pytest.mark.parametrize("grid,starts,goals", CORRIDORS)
def test_lacam_star_passes_in_corridors(grid, starts, goals):
    plan = solve_lacam_star(grid, starts, goals, time_limit=None, refine_iterations=2_000)
    assert plan.solved, plan.reason
    validate_plan(grid, starts, goals, plan.paths)


def test_lacam_star_refines_its_first_plan_and_repeats_itself():
    """The refinement never ends dearer than the first plan of the same seed, and cheaper on some instance of
    a crowded maze; with the iterations binding, a second call gives the same paths."""
    mazes = _mazes(6, 21, 32, seed=0)
    first = [solve_lacam_star(i.grid, i.starts, i.goals, None, refine_iterations=0) for i in mazes]
    refined = [solve_lacam_star(i.grid, i.starts, i.goals, None, refine_iterations=3_000) for i in mazes]
    assert all(p.solved for p in first + refined)
    assert all(r.sum_of_costs <= f.sum_of_costs for f, r in zip(first, refined))
    assert any(r.sum_of_costs < f.sum_of_costs for f, r in zip(first, refined))
    again = [solve_lacam_star(i.grid, i.starts, i.goals, None, refine_iterations=3_000) for i in mazes]
    assert [p.paths for p in again] == [p.paths for p in refined]
    assert all(p.sum_of_costs == sum(path_costs(p.paths)) for p in refined)


def test_lacam_star_solves_crowded_mazes_with_its_swap():
    """PIBT with swap plans 48 agents in 21x21 mazes at once; plain PIBT (swap=False) within the same iterations
    plans fewer of them (the corridors where two agents must pass)."""
    mazes = _mazes(8, 21, 48, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PlanningWarning)
        swap, plain = ([solve_lacam_star(i.grid, i.starts, i.goals, None, refine_iterations=0, max_iterations=3_000,
                                         swap=on) for i in mazes] for on in (True, False))
    assert all(p.solved for p in swap)
    assert sum(p.solved for p in plain) < len(mazes)
    assert {p.status for p in plain if not p.solved} == {"expansion_limit"}


def test_lacam_star_refines_after_a_first_plan_however_long_it_takes():
    """A 4-agent POGEMA puzzle whose first plan takes more search iterations than the refinement's budget: the
    planner lacam_star still plans it (the budget counts from the first plan), at no less than the optimum, 48."""
    from mapf_torchrl.envs.pogema import pogema_benchmark

    inst, = [i for i in pogema_benchmark("puzzles", 4) if i.map_name == "puzzle-09" and i.seed == 6]
    first = solve_lacam_star(inst.grid, inst.starts, inst.goals, None, refine_iterations=0)
    assert first.solved and int(re.search(r"after (\d+) iterations", first.reason)[1]) > LACAM_STAR_ITERATIONS
    plan = solve(inst.grid, inst.starts, inst.goals, "lacam_star")
    assert plan.solved and 48 <= plan.sum_of_costs < first.sum_of_costs

def test_lacam_star_reports_what_it_cannot_plan():
    with pytest.warns(PlanningWarning, match="exhausted the configuration space"):  # complete: exhausting proves it
        assert solve_lacam_star([[0, 0]], [(0, 0), (0, 1)], [(0, 1), (0, 0)], None).status == "infeasible"
    with pytest.raises(PlanningError, match="solve_lacam_star: infeasible"):
        solve_lacam_star([[0, 0]], [(0, 0), (0, 1)], [(0, 1), (0, 0)], None, strict=True)
    with pytest.raises(ValueError, match="unreachable"):
        solve_lacam_star([[0, 1, 0]], [(0, 0), (0, 2)], [(0, 2), (0, 0)])
    grid, starts, goals = seed_args(4)
    with pytest.warns(PlanningWarning, match="limit of 1 iterations"):
        assert solve_lacam_star(grid, starts, goals, None, max_iterations=1).status == "expansion_limit"
    with pytest.warns(PlanningWarning, match="time limit of 1e-09 s"):
        assert solve_lacam_star(grid, starts, goals, 1e-9).status == "timeout"
    with pytest.raises(ValueError, match="max_iterations must be at least 1"):
        solve_lacam_star(grid, starts, goals, max_iterations=0)
    with pytest.raises(ValueError, match="refine_iterations must be at least 0"):
        solve_lacam_star(grid, starts, goals, refine_iterations=-1)
    plan = solve(grid, starts, goals, "lacam_star")  # the planner name: a fixed number of iterations
    assert plan.paths == solve_lacam_star(grid, starts, goals, None, refine_iterations=LACAM_STAR_ITERATIONS).paths


def test_suboptimal_failures_are_reported():
    grid, starts, goals = seed_args(4)
    with pytest.warns(PlanningWarning, match="time limit of 1e-09 s"):
        assert solve_suboptimal(grid, starts, goals, time_limit=1e-9).status == "timeout"
    with pytest.warns(PlanningWarning, match="expansion limit of 3"):
        assert solve_suboptimal(grid, starts, goals, max_expansions=3).status == "expansion_limit"
    with pytest.warns(PlanningWarning, match="infeasible"):  # LaCAM is complete: exhausting proves it
        assert solve_suboptimal([[0, 0]], [(0, 0), (0, 1)], [(0, 1), (0, 0)]).status == "infeasible"
    with pytest.warns(PlanningWarning, match="failed"):  # PIBT is incomplete: it just gives up
        assert solve_suboptimal([[0, 0]], [(0, 0), (0, 1)], [(0, 1), (0, 0)], algorithm="pibt").status == "failed"
