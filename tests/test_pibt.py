"""The PIBT step kernel, the PIBT planner and the PIBT policy.

The kernel's output is checked by a naive conflict check written here (coordinates, no neighbour
table) and by stepping the env, which must execute every move exactly.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from planner_instances import random_instance, warehouse

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import parallel_env
from mapf_env.evaluation import run_episode
from mapf_env.planners import make_planner, validate_solution
from mapf_env.planners.pibt import (
    greedy_preferences,
    init_priorities,
    moves_to_actions,
    pibt_step,
    update_priorities,
)
from mapf_env.policies import PIBTPolicy, make_policy

NEG = -np.inf


def naive_conflicts(grid: GridMap, cells, nxt) -> list[str]:
    """Violations of the step rule, computed from coordinates only."""
    errors = []
    cells = [int(c) for c in cells]
    nxt = [int(c) for c in nxt]
    for i, (a, b) in enumerate(zip(cells, nxt, strict=True)):
        (r0, c0), (r1, c1) = grid.coord(a), grid.coord(b)
        if abs(r0 - r1) + abs(c0 - c1) > 1 or not grid.passable[r1, c1]:
            errors.append(f"agent {i}: {a} -> {b} is no move")
    if len(set(nxt)) != len(nxt):
        errors.append("vertex conflict")
    where = {c: i for i, c in enumerate(cells)}
    for i, (a, b) in enumerate(zip(cells, nxt, strict=True)):
        j = where.get(b)
        if j is not None and j != i and nxt[j] == a:
            errors.append(f"swap {i} <-> {j}")
    return errors


@st.composite
def step_inputs(draw):
    height = draw(st.integers(1, 6))
    width = draw(st.integers(2, 7))
    flat = draw(st.lists(st.sampled_from([True, True, True, False]),
                         min_size=height * width, max_size=height * width))
    passable = np.array(flat, dtype=bool).reshape(height, width)
    passable[0, 0] = True
    grid = GridMap.from_passable(passable)
    labels = grid.components()
    comp = np.flatnonzero(labels == labels[0])
    n = draw(st.integers(1, len(comp)))
    cells = np.array(draw(st.permutations(comp.tolist()))[:n], dtype=np.int32)
    goals = np.array(draw(st.permutations(comp.tolist()))[:n], dtype=np.int32)
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    prefs = rng.normal(size=(n, 5))
    prefs[rng.random((n, 5)) < 0.15] = NEG
    prefs = np.round(prefs, 1)  # many ties
    priorities = np.round(rng.random(n), 1)
    swap = draw(st.booleans())
    greedy = draw(st.booleans())
    return grid, cells, goals, prefs, priorities, swap, greedy, seed


def _env_executes(grid: GridMap, cells, goals, nxt) -> None:
    inst = Instance(grid, cells, goals)
    env = parallel_env(grid, None, num_agents=len(cells), max_cycles=10, obs_radius=1)
    env.reset(options={"instance": inst})
    actions = moves_to_actions(grid.neighbors, cells, nxt)
    _, _, _, _, infos = env.step({f"agent_{i}": int(a) for i, a in enumerate(actions)})
    np.testing.assert_array_equal(env.unwrapped.instance().starts, nxt)
    assert all(info["collisions"] == 0 for info in infos.values())


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(step_inputs())
def test_pibt_step__never_conflicts_and_the_env_executes_it(data):
    grid, cells, goals, prefs, priorities, swap, greedy, seed = data
    inst = Instance(grid, cells, goals)
    dist = inst.heuristics()
    if greedy:
        prefs = greedy_preferences(grid.neighbors, cells, dist,
                                   rng=np.random.default_rng(seed))
    nxt, ok = pibt_step(grid.neighbors, cells, prefs, priorities, swap=swap, goal_dist=dist)
    assert ok
    assert naive_conflicts(grid, cells, nxt) == []
    _env_executes(grid, cells, goals, nxt)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(step_inputs(), st.integers(0, 2**31))
def test_pibt_step__presets_are_kept_or_reported(data, seed):
    grid, cells, goals, prefs, priorities, swap, _, _ = data
    rng = np.random.default_rng(seed)
    n = len(cells)
    preset = np.full(n, -1, dtype=np.int32)
    for i in np.flatnonzero(rng.random(n) < 0.3):
        options = grid.neighbors[cells[i]]
        options = options[options >= 0]
        preset[i] = rng.choice(options)
    dist = Instance(grid, cells, goals).heuristics()
    nxt, ok = pibt_step(grid.neighbors, cells, prefs, priorities, swap=swap, goal_dist=dist,
                        preset=preset)
    fixed = preset >= 0
    np.testing.assert_array_equal(nxt[fixed], preset[fixed])
    if ok:
        assert naive_conflicts(grid, cells, nxt) == []
    else:  # only when the presets themselves (or an agent boxed in by them) conflict
        assert fixed.any()


CORRIDOR = GridMap.from_ascii("""
.....
""")


def _one(cells, prefs, priorities, **kw):
    nxt, ok = pibt_step(CORRIDOR.neighbors, np.array(cells, np.int32),
                        np.array(prefs, float), np.array(priorities, float), **kw)
    assert ok
    return nxt.tolist()


def test_pibt_step__golden_priority_inheritance_and_backtracking():
    # corridor cells 0..4; columns: wait, up, down, left, right
    stay = [2, NEG, NEG, 0, 1]     # prefers to wait, then right, then left
    right = [0, NEG, NEG, NEG, 5]  # prefers right, else waits
    # agent 0 (first) wants agent 1's cell: agent 1 inherits the priority and moves on
    assert _one([1, 2], [right, stay], [2, 1]) == [2, 3]
    # agent 1 first: it waits, and agent 0 falls back to waiting
    assert _one([1, 2], [right, stay], [1, 2]) == [1, 2]
    # a chain of pushes
    assert _one([0, 1, 2], [right, right, right], [3, 2, 1]) == [1, 2, 3]
    # backtracking: 0 pushes 1 pushes 2, who may only go left or wait: both are taken, so 2
    # stays, then 1 and 0 fall back to waiting
    left_only = [1, NEG, NEG, 2, NEG]
    assert _one([1, 2, 3], [right, right, left_only], [3, 1, 2]) == [1, 2, 3]


def test_pibt_step__golden_no_swap_in_a_corridor():
    # facing agents want each other's cells: the pushed one may not swap, so it backs off
    assert _one([1, 2], [[0, NEG, NEG, -1, 5], [0, NEG, NEG, 5, -1]], [2, 1]) == [2, 3]


def test_pibt_planner__golden_swap_passes_at_a_side_pocket():
    # A at col 0 must reach col 4 and B at col 3 must reach col 0; the pocket below col 1 is the
    # only place to pass. Plain PIBT pushes the pair back and forth; the swap operation passes.
    grid = GridMap.from_ascii(".....\n@.@@@")
    inst = Instance(grid, np.array([0, 3]), np.array([4, 0]))
    for seed in range(5):
        result = make_planner("pibt", max_steps=100).solve(inst, seed=seed)
        assert result.solved and validate_solution(inst, result.paths) == []
        plain = make_planner("pibt", swap=False, max_steps=100).solve(inst, seed=seed)
        assert plain.status == "node_limit"


def test_pibt_step__golden_ties_follow_action_order():
    grid = GridMap.from_ascii("...\n...\n...")
    nxt, _ = pibt_step(grid.neighbors, np.array([4], np.int32), np.zeros((1, 5)), np.zeros(1))
    assert nxt.tolist() == [4]  # wait is action 0
    prefs = np.array([[0.0, 1, 1, 1, 1]])
    nxt, _ = pibt_step(grid.neighbors, np.array([4], np.int32), prefs, np.zeros(1))
    assert nxt.tolist() == [1]  # up (row - 1) is the first of the tied moves


def test_pibt_step__rotation_of_four_is_allowed():
    grid = GridMap.from_ascii("..\n..")
    cells = np.array([0, 1, 3, 2], np.int32)  # a cycle 0 -> 1 -> 3 -> 2 -> 0
    prefs = np.full((4, 5), NEG)
    prefs[0, 4] = prefs[1, 2] = prefs[2, 3] = prefs[3, 1] = 1.0  # right, down, left, up
    prefs[:, 0] = 0.0
    nxt, ok = pibt_step(grid.neighbors, cells, prefs, np.array([4.0, 3, 2, 1]))
    assert ok and nxt.tolist() == [1, 3, 2, 0]
    _env_executes(grid, cells, np.array([1, 3, 2, 0]), nxt)


def test_greedy_preferences__closer_is_always_preferred():
    inst = random_instance(3)
    dist = inst.heuristics()
    prefs = greedy_preferences(inst.grid.neighbors, inst.starts, dist,
                               rng=np.random.default_rng(0))
    nb = inst.grid.neighbors[inst.starts]
    for i in range(inst.num_agents):
        for a in range(5):
            if nb[i, a] < 0:
                assert prefs[i, a] == NEG
        d = np.where(nb[i] >= 0, dist[i, np.maximum(nb[i], 0)], 10**9)
        best = np.argmax(prefs[i])
        assert d[best] == d.min()


def test_priorities__pibt_rule():
    p = init_priorities(np.array([3, 0, 10]), 100)
    np.testing.assert_allclose(p, [0.03, 0.0, 0.1])
    update_priorities(p, np.array([False, True, False]))
    np.testing.assert_allclose(p, [1.03, 0.0, 1.1])
    update_priorities(p, np.array([True, False, False]))
    np.testing.assert_allclose(p, [0.03, 1.0, 2.1])


# -- planner ------------------------------------------------------------------------------------
def test_pibt_planner__solutions_are_valid_on_random_instances():
    planner = make_planner("pibt", max_steps=300)
    solved = 0
    for seed in range(40):
        inst = random_instance(seed)
        result = planner.solve(inst, seed=seed)
        assert result.status in ("solved", "node_limit")
        if result.solved:
            solved += 1
            assert validate_solution(inst, result.paths) == []
            assert result.stats.sum_of_costs >= result.stats.lower_bound
    assert solved >= 30


def test_pibt_planner__warehouse_swap_solves_where_plain_livelocks():
    inst = warehouse(1, 100)
    swap = make_planner("pibt").solve(inst, seed=0)
    assert swap.solved and validate_solution(inst, swap.paths) == []
    plain = make_planner("pibt", swap=False, max_steps=1000).solve(inst, seed=0)
    assert plain.status == "node_limit" and plain.stats.extra["reason"] == "max_steps"
    assert plain.paths == [] and plain.stats.extra["at_goal"] < 100


def test_pibt_planner__deterministic_and_never_infeasible():
    inst = random_instance(5)
    a = make_planner("pibt").solve(inst, seed=3)
    b = make_planner("pibt").solve(inst, seed=3)
    assert a.status == b.status
    assert [p.tolist() for p in a.paths] == [p.tolist() for p in b.paths]
    # two agents that must swap in a dead-end corridor: PIBT cannot, and says so by its limit
    grid = GridMap.from_ascii("...")
    stuck = Instance(grid, np.array([0, 1]), np.array([1, 0]))
    result = make_planner("pibt", max_steps=50).solve(stuck, seed=0)
    assert result.status == "node_limit"


# -- policy -------------------------------------------------------------------------------------
def test_pibt_policy__run_episode_reaches_goals_without_collisions(warehouse_map,
                                                                    warehouse_even1):
    env = parallel_env(warehouse_map, warehouse_even1, num_agents=100, max_cycles=400)
    policy = make_policy("pibt")
    assert isinstance(policy, PIBTPolicy) and policy.needs_observations is False
    record = run_episode(env, policy, seed=0)
    assert record.success
    assert sum(step.collisions + step.invalid_actions for step in record.steps) == 0
    lower = int(env.unwrapped.instance().heuristics()[np.arange(100), warehouse(1, 100).starts]
                .sum())
    assert record.sum_of_costs >= lower
    plain = run_episode(env, make_policy("pibt:swap=false"), seed=0)
    assert not plain.success  # livelock in the aisles (the planner test says the same)


def test_pibt_policy__new_goal_gets_new_preferences():
    grid = GridMap.from_ascii(".....")
    env = parallel_env(grid, None, num_agents=1, max_cycles=20, obs_radius=1)
    env.reset(options={"instance": Instance(grid, np.array([2]), np.array([4]))})
    policy = PIBTPolicy(seed=0)
    policy.reset(env, seed=0)
    assert policy.act(env, {"agent_0": None}) == {"agent_0": 4}  # right
    env.reset(options={"instance": Instance(grid, np.array([2]), np.array([0]))})
    assert policy.act(env, {"agent_0": None}) == {"agent_0": 3}  # left: the goal moved


def test_pibt_policy__remove_mode_keeps_rows_by_agent_name(warehouse_map, warehouse_even1):
    env = parallel_env(warehouse_map, warehouse_even1, num_agents=40, max_cycles=300,
                       on_goal="remove")
    record = run_episode(env, PIBTPolicy(seed=1), seed=0)
    assert record.success
    assert sum(step.collisions for step in record.steps) == 0
