"""EECBS (mapf_env.planners.cbs.eecbs) and its focal low level (mapf_env.planners.focal): valid
solutions within w x the joint-space optimum, the bound they report, limits and the expert."""

from __future__ import annotations

import math

import numpy as np
import pytest
from cbs_reference import (
    check_path,
    corridor_instances,
    grid_and_constraints,
    joint_optimal_soc,
    reference_cost,
    tiny_instances,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_cbs import NO_CLOCK, _ascii_instance, _warehouse_instance

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners import make_planner
from mapf_env.planners.astar import OccupancyTable, SpaceTimeAStar
from mapf_env.planners.base import Deadline, PlannerStats, path_costs
from mapf_env.planners.cbs.eecbs import EECBS, EECBSSearch, _branch_order
from mapf_env.planners.cbs.node import CTNode
from mapf_env.planners.constraints import (
    CONFLICT_TARGET,
    CONFLICT_VERTEX,
    UNKNOWN,
    Conflict,
    Constraint,
)
from mapf_env.planners.focal import FocalSpaceTimeAStar
from mapf_env.planners.validate import sum_of_costs, validate_solution

WEIGHTS = [1.0, 1.1, 1.2, 1.5, 2.0]


def check_bounded(instance: Instance, result, w: float, optimum: int | None) -> None:
    """A solved result is valid, its SOC is within ``w`` x ``optimum`` and within ``w`` x the
    lower bound it reports, and that bound is a lower bound of ``optimum``."""
    stats = result.stats
    assert stats.algorithm == "eecbs" and stats.extra["suboptimality"] == w
    if optimum is None:
        assert result.status == "infeasible"
        return
    assert stats.lower_bound <= optimum
    if result.status != "solved":
        assert result.status == "node_limit" and result.paths == []
        return
    assert validate_solution(instance, result.paths) == []
    soc = sum_of_costs(result.paths)
    assert stats.sum_of_costs == soc and stats.makespan == int(path_costs(result.paths).max())
    assert optimum <= soc <= math.floor(w * optimum + 1e-9)
    assert soc <= w * stats.lower_bound + 1e-9
    assert stats.extra["suboptimality_bound"] == (soc / stats.lower_bound if soc else 1.0)
    assert stats.extra["suboptimality_bound"] <= w + 1e-9
    for path in result.paths:
        assert len(path) == 1 or path[-2] != path[-1]


# -- the focal low level ------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(grid_and_constraints(), st.sampled_from(WEIGHTS), st.integers(0, 4))
def test_focal__path_within_w_of_its_bound_and_bound_below_the_optimum(case, w, lower):
    grid, start, goal, rows = case
    inst = Instance(grid, np.array([start]), np.array([goal]))
    array = np.array(rows, dtype=np.int64).reshape(-1, 5)
    expected = reference_cost(grid, start, goal, rows)
    lower = 0 if expected is None else min(lower, expected)  # a valid known bound
    result, lb = FocalSpaceTimeAStar(inst, w).plan_focal(0, array, lower=lower)
    if expected is None:
        assert result.status == "no_path"
        return
    assert result.status == "found"
    check_path(grid, result.path, start, goal, rows)
    cost = len(result.path) - 1
    assert lower <= lb <= expected <= cost <= math.floor(w * lb + 1e-9)
    if w == 1.0:
        assert cost == expected


def test_focal__avoids_collisions_within_the_bound():
    # agent 1 runs head-on along row 0; agent 0 can let it pass in the pocket below (cost 7),
    # which the bound admits at w = 2 (8) but not at w = 1.5 (6)
    inst = _ascii_instance("""
        .....
        ..@..
    """, [(0, 0), (0, 4)], [(0, 4), (0, 0)])
    rows = np.zeros((0, 5), np.int64)
    other = SpaceTimeAStar(inst).plan(1, rows).path
    table = OccupancyTable.from_paths([None, other], inst.grid.num_cells)
    for w, collision_free in ((1.0, False), (1.5, False), (2.0, True)):
        result, lb = FocalSpaceTimeAStar(inst, w).plan_focal(0, rows, table)
        assert lb == 4 and 4 <= len(result.path) - 1 <= math.floor(w * 4)
        assert (_collisions(result.path, other) == 0) is collision_free


def test_focal__later_visits_to_the_goal_are_not_charged():
    # agent 1 waits below agent 0's goal and crosses it at t = 6, after agent 0 arrived (t = 2):
    # only steps are charged, so agent 0 keeps its shortest path although w = 4 would admit
    # waiting until the crossing is over (the high level splits that target conflict)
    inst = _ascii_instance("""
        ....
        ....
        ....
    """, [(0, 0), (2, 2)], [(0, 2), (0, 3)])
    cell = inst.grid.cell_id
    other = np.array([cell(2, 2)] * 5 + [cell(1, 2), cell(0, 2), cell(0, 3)], dtype=np.int32)
    table = OccupancyTable.from_paths([None, other], inst.grid.num_cells)
    result, lb = FocalSpaceTimeAStar(inst, 4.0).plan_focal(0, np.zeros((0, 5), np.int64), table)
    assert lb == 2 and result.path.tolist() == [cell(0, 0), cell(0, 1), cell(0, 2)]


def _collisions(path: np.ndarray, other: np.ndarray) -> int:
    horizon = max(len(path), len(other))
    at = lambda p, t: int(p[min(t, len(p) - 1)])  # noqa: E731
    vertex = sum(at(path, t) == at(other, t) for t in range(horizon))
    swap = sum(at(path, t) == at(other, t + 1) and at(path, t + 1) == at(other, t)
               for t in range(horizon - 1))
    return vertex + swap


def test_focal__deadline_is_honoured(warehouse_map, warehouse_even1):
    inst = warehouse_even1.instance(warehouse_map, num_agents=1)
    planner = FocalSpaceTimeAStar(inst, 1.2, chunk=4)
    dead = Deadline(0.0)
    result, _ = planner.plan_focal(0, np.zeros((0, 5), np.int64), deadline=dead)
    assert result.status == "timeout"


# -- EECBS against the joint-space optimum -----------------------------------------------------
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_instances(), st.sampled_from(WEIGHTS))
def test_eecbs__within_w_of_the_brute_force_optimum(instance, w):
    result = EECBS(suboptimality=w, max_nodes=2000).solve(instance, time_limit=NO_CLOCK)
    check_bounded(instance, result, w, joint_optimal_soc(instance))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(corridor_instances(), st.sampled_from([1.0, 1.2, 1.5]))
def test_eecbs__within_w_of_the_optimum_on_corridor_instances(instance, w):
    result = EECBS(suboptimality=w, max_nodes=2000).solve(instance, time_limit=NO_CLOCK)
    check_bounded(instance, result, w, joint_optimal_soc(instance, max_states=1_000_000))


@pytest.mark.parametrize("options", [{"reasoning": "none"}, {"bypass": False},
                                     {"prioritize_conflicts": False},
                                     {"disjoint_splitting": True}, {"conflict_budget": 0}],
                         ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=tiny_instances())
def test_eecbs__every_option_keeps_the_bound(options, instance):
    result = EECBS(suboptimality=1.2, max_nodes=2000, **options).solve(instance,
                                                                       time_limit=NO_CLOCK)
    check_bounded(instance, result, 1.2, joint_optimal_soc(instance))


@pytest.mark.parametrize(("scen", "num_agents", "optimum"), [("even-1", 50, 4822),
                                                             ("even-3", 50, 4146)])
def test_eecbs__warehouse_within_the_bound_of_the_reference_optimum(scen, num_agents, optimum):
    inst = _warehouse_instance(scen, num_agents)
    result = make_planner("eecbs", suboptimality=1.2).solve(inst, time_limit=NO_CLOCK)
    assert result.status == "solved"
    check_bounded(inst, result, 1.2, optimum)
    assert result.stats.extra["chosen_from"]["focal"] >= 1


# -- limits, options, the expert -----------------------------------------------------------------
def test_eecbs__deadline_gives_a_status(monkeypatch):
    inst = _warehouse_instance("even-1", 100)
    checks = {"n": 0}

    def expired(self) -> bool:
        checks["n"] += 1
        return checks["n"] > 5

    monkeypatch.setattr(Deadline, "expired", expired)
    result = EECBS().solve(inst, time_limit=NO_CLOCK)
    assert result.status == "timeout" and result.paths == []
    assert result.stats.sum_of_costs == -1


def test_eecbs__node_limit_and_infeasible():
    inst = _ascii_instance("""
        ..@@@@@@@@..
        ............
        ..@@@@@@@@..
    """, [(1, 0), (1, 11)], [(1, 11), (1, 0)])
    result = EECBS(suboptimality=1.0, reasoning="none", max_nodes=3,
                   feasibility_states=0).solve(inst, time_limit=NO_CLOCK)
    assert result.status == "node_limit" and result.paths == []
    assert result.stats.hl_generated >= 3
    dead_end = _ascii_instance("""
        ...
    """, [(0, 0), (0, 1)], [(0, 1), (0, 0)])
    assert EECBS().solve(dead_end, time_limit=NO_CLOCK).status == "infeasible"


def test_eecbs__options_and_errors():
    planner = make_planner("eecbs", suboptimality=1.5, reasoning="target+corridor")
    assert planner.options()["suboptimality"] == 1.5
    assert planner.options()["reasoning"] == ("target", "corridor")
    assert "EECBS(suboptimality=1.5" in repr(planner)
    for bad in (0.9, float("nan"), float("inf")):
        with pytest.raises(PlannerError, match="suboptimality"):
            EECBS(suboptimality=bad)
    with pytest.raises(PlannerError):
        make_planner("eecbs", heuristic="wdg")


def test_eecbs__expert_through_run_episode(warehouse_map, warehouse_even1):
    import mapf_env
    from mapf_env.evaluation import run_episode, thesis_buckets
    from mapf_env.policies import ExpertPolicy, make_policy

    env = mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=30,
                                buckets=thesis_buckets(30))
    record = run_episode(env, ExpertPolicy("eecbs", replan="once", time_limit=NO_CLOCK))
    assert record.success and record.planner_calls == 1
    policy = make_policy("eecbs:suboptimality=1.5", replan="once")
    assert policy.planner.suboptimality == 1.5
    again = run_episode(env, policy)
    assert again.success


def test_eecbs__target_split_offers_the_keep_off_branch_first():
    # the branch in which the finished agent keeps its arrival (everybody else keeps off its
    # goal) is generated, and offered to the bypass, first; other splits keep their order
    stay = (Constraint.length_max(0, 5, 7),)
    wait = (Constraint.length_min(0, 5, 7),)
    target = Conflict(CONFLICT_TARGET, 0, 1, 5, -1, 7, UNKNOWN, wait, stay)
    assert _branch_order(target) == (stay, wait)
    first, second = (Constraint.vertex(0, 3, 2),), (Constraint.vertex(1, 3, 2),)
    vertex = Conflict(CONFLICT_VERTEX, 0, 1, 3, -1, 2, UNKNOWN, first, second)
    assert _branch_order(vertex) == (first, second)


def test_eecbs__distance_to_go_counts_conflicting_pairs():
    inst = _ascii_instance("""
        ....
    """, [(0, 0), (0, 1), (0, 2)], [(0, 3), (0, 2), (0, 1)])
    search = EECBSSearch(EECBS().config, 1.2, inst, Deadline(math.inf),
                         PlannerStats(algorithm="eecbs"))
    node = CTNode(None, 0, (), {}, (), 0)
    node.conflicts = np.array([[CONFLICT_VERTEX, 0, 1, 1, -1, 1], [CONFLICT_VERTEX, 1, 0, 2, -1, 2],
                               [CONFLICT_VERTEX, 2, 0, 1, -1, 3]], dtype=np.int64)
    assert search._distance(node) == 2
    node.conflicts = node.conflicts[:0]
    assert search._distance(node) == 0
