"""LaCAM*: validity, the joint-space optimum as a floor, completeness, budgets, the expert."""

from __future__ import annotations

import numpy as np
from cbs_reference import joint_optimal_soc, tiny_instances
from hypothesis import HealthCheck, given, settings
from planner_instances import random_instance, warehouse

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import parallel_env
from mapf_env.evaluation import run_episode
from mapf_env.planners import make_planner, validate_solution
from mapf_env.policies import ExpertPolicy, make_policy

# a path graph of six cells (the pocket below col 0 only extends the corridor): agents can never
# pass each other, so exchanging their order is impossible
PATH_GRAPH = GridMap.from_ascii(".....\n.@@@@")
# the pocket below col 1 is a branch: there the agents can pass
POCKET = GridMap.from_ascii(".....\n@.@@@")


def _check(instance: Instance, result) -> None:
    assert result.solved
    assert validate_solution(instance, result.paths) == []
    assert result.stats.sum_of_costs == sum(len(p) - 1 for p in result.paths)
    assert result.stats.sum_of_costs >= result.stats.lower_bound


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_instances(max_agents=3, max_side=4))
def test_lacam__valid_and_never_better_than_the_joint_optimum(instance):
    optimum = joint_optimal_soc(instance)
    for anytime in (False, True):
        result = make_planner("lacam", anytime=anytime, max_nodes=20_000).solve(
            instance, time_limit=60.0, seed=0)
        if optimum is None:
            assert result.status in ("infeasible", "node_limit", "timeout")
            continue
        if result.status != "solved":  # the budget ran out: allowed, but never a false proof
            assert result.status in ("node_limit", "timeout")
            continue
        _check(instance, result)
        assert result.stats.sum_of_costs >= optimum


def test_lacam__solves_random_instances_validly():
    solved = 0
    for seed in range(30):
        inst = random_instance(seed)
        result = make_planner("lacam").solve(inst, time_limit=60.0, seed=seed)
        if result.status == "infeasible":  # a proof: the joint-space search agrees
            assert joint_optimal_soc(inst) is None
            continue
        _check(inst, result)
        solved += 1
    assert solved >= 25


def test_lacam__anytime_never_worse_than_first_and_search_exhaustion_on_tiny():
    inst = Instance(POCKET, np.array([0, 3]), np.array([4, 0]))
    result = make_planner("lacam", anytime=True).solve(inst, time_limit=60.0, seed=0)
    _check(inst, result)
    assert result.stats.extra["sol_optimal"] is True  # the open list emptied
    assert result.stats.sum_of_costs <= result.stats.extra["first_sum_of_costs"]
    assert result.stats.sum_of_costs == joint_optimal_soc(inst)


def test_lacam__complete_on_solvable_and_unsolvable():
    # solvable only by stepping aside: plain PIBT livelocks, LaCAM backtracks through it
    inst = Instance(POCKET, np.array([0, 3]), np.array([4, 0]))
    for swap in (False, True):
        _check(inst, make_planner("lacam", swap=swap).solve(inst, time_limit=60.0, seed=1))
    stuck = Instance(PATH_GRAPH, np.array([1, 3]), np.array([4, 0]))
    result = make_planner("lacam").solve(stuck, time_limit=60.0, seed=0)
    assert result.status == "infeasible" and result.paths == []
    assert "proof" in result.stats.extra
    assert joint_optimal_soc(stuck) is None
    # a three-agent rotation is needed on a 2x2 block: allowed, so solvable
    block = GridMap.from_ascii("..\n..")
    rot = Instance(block, np.array([0, 1, 3]), np.array([1, 3, 0]))
    _check(rot, make_planner("lacam").solve(rot, time_limit=60.0, seed=0))


def test_lacam__budgets_end_in_a_status_never_a_hang():
    inst = warehouse(1, 300)
    assert make_planner("lacam").solve(inst, time_limit=1e-4, seed=0).status == "timeout"
    result = make_planner("lacam", max_nodes=5).solve(inst, time_limit=60.0, seed=0)
    assert result.status == "node_limit" and result.stats.hl_generated == 5


def test_lacam__warehouse_first_solution_and_anytime(warehouse_map):
    inst = warehouse(2, 200)
    raw = make_planner("lacam", polish=0).solve(inst, time_limit=60.0, seed=0)
    _check(inst, raw)
    assert raw.stats.extra["first_sum_of_costs"] == raw.stats.sum_of_costs
    assert "polish_steps" not in raw.stats.extra
    # the default polishes the same first solution with 40 LNS steps: never a higher SOC
    polished = make_planner("lacam").solve(inst, time_limit=60.0, seed=0)
    _check(inst, polished)
    assert polished.stats.extra["first_sum_of_costs"] == raw.stats.sum_of_costs
    # 40 steps, fewer when 8 in a row were rejected
    assert 8 <= polished.stats.extra["polish_steps"] <= 40
    assert polished.stats.sum_of_costs <= raw.stats.sum_of_costs


def test_lacam__deterministic_for_a_seed():
    inst = random_instance(7)
    a = make_planner("lacam").solve(inst, time_limit=60.0, seed=4)
    b = make_planner("lacam").solve(inst, time_limit=60.0, seed=4)
    assert [p.tolist() for p in a.paths] == [p.tolist() for p in b.paths]


def test_lacam__expert_through_run_episode(warehouse_map, warehouse_even1):
    for agents, policy in ((30, make_policy("lacam", replan="on_deviation")),
                           (12, ExpertPolicy("lacam"))):
        env = parallel_env(warehouse_map, warehouse_even1, num_agents=agents, max_cycles=300)
        assert isinstance(policy, ExpertPolicy)
        record = run_episode(env, policy, seed=0)
        assert record.success
        assert sum(step.collisions for step in record.steps) == 0


def test_scatter__guide_paths_are_simple_bounded_paths_start_to_goal():
    from mapf_env.planners.scatter import Scatter

    inst = warehouse(3, 80)
    dist = inst.heuristics()
    compact = inst.goal_distances().table  # uint16 rows, as LaCAM passes them
    for deeper_first in (True, False):  # the default (cell-id ties) last: checked below
        sc = Scatter(inst.grid.neighbors, compact, inst.starts, inst.goals, margin=4,
                     rng=np.random.default_rng(0), deeper_first=deeper_first)
        assert sc.passes >= 2 and sc.collisions >= 0
        for i in range(inst.num_agents):
            path = sc.flat[sc.offsets[i]: sc.offsets[i] + sc.lengths[i]]
            assert path[0] == inst.starts[i] and path[-1] == inst.goals[i]
            assert len(set(path.tolist())) == len(path)  # no cell twice, no waits
            assert len(path) - 1 <= dist[i, inst.starts[i]] + 4
            assert validate_solution(Instance(inst.grid, path[:1], path[-1:]), [path]) == []
    # the boost: an agent on its guide path prefers the path's next cell
    prefs = np.zeros((inst.num_agents, 5))
    sc.apply(inst.starts, inst.grid.neighbors, prefs)
    for i in range(inst.num_agents):
        nxt = sc.flat[sc.offsets[i] + 1] if sc.lengths[i] > 1 else -1
        if nxt >= 0:
            assert inst.grid.neighbors[inst.starts[i], int(np.argmax(prefs[i]))] == nxt


def test_scatter__weighted_search_and_best_pass_keep_valid_paths():
    from mapf_env.planners.scatter import Scatter

    inst = warehouse(3, 80)
    dist = inst.heuristics()
    compact = inst.goal_distances().table
    by_passes = []
    for passes in (1, 2, 3, 4):  # the same seed replays the same passes: the best can only fall
        sc = Scatter(inst.grid.neighbors, compact, inst.starts, inst.goals, margin=30,
                     rng=np.random.default_rng(0), max_passes=passes, keep_best=True,
                     collision_weight=12)
        by_passes.append((sc.collisions, int(sc.lengths.sum())))
        for i in range(inst.num_agents):
            path = sc.flat[sc.offsets[i]: sc.offsets[i] + sc.lengths[i]]
            assert path[0] == inst.starts[i] and path[-1] == inst.goals[i]
            assert len(set(path.tolist())) == len(path)
            assert len(path) - 1 <= dist[i, inst.starts[i]] + 30
    assert by_passes == sorted(by_passes, reverse=True)


def test_lacam__lacam3_guide_path_settings_still_solve():
    inst = warehouse(2, 60)
    for opts in ({}, {"scatter_margin": 10, "scatter_weight": 0, "scatter_best": False}):
        result = make_planner("lacam", polish=0, **opts).solve(inst, time_limit=30.0, seed=0)
        _check(inst, result)


def test_lns__never_raises_the_sum_of_costs_and_stays_valid():
    from mapf_env.planners.lns import LNSRefiner

    inst = warehouse(4, 80)
    start = make_planner("pibt").solve(inst, seed=0)
    assert start.solved
    refiner = LNSRefiner(inst, start.paths, np.random.default_rng(0), size=6)
    soc = refiner.sum_of_costs
    assert soc == start.stats.sum_of_costs
    for _ in range(40):
        refiner.step(float("inf"))
        assert refiner.sum_of_costs <= soc
        soc = refiner.sum_of_costs
    assert refiner.accepted > 0 and soc < start.stats.sum_of_costs
    assert validate_solution(inst, refiner.paths) == []
    assert soc >= int(inst.shortest_path_lengths().sum())


def test_lacam__anytime_refines_a_warehouse_solution():
    inst = warehouse(1, 100)
    result = make_planner("lacam", anytime=True).solve(inst, time_limit=2.0, seed=0)
    _check(inst, result)
    assert result.stats.sum_of_costs <= result.stats.extra["first_sum_of_costs"]
    assert result.stats.extra["lns_steps"] >= 1
