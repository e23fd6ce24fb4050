"""Prioritized planning: valid solutions, orders, restarts, seeds and status semantics."""

from __future__ import annotations

import numpy as np
import planner_instances
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planner_instances import warehouse

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners import PrioritizedPlanner, make_planner, sum_of_costs, validate_solution


def random_instance(seed: int) -> Instance:
    return planner_instances.random_instance(seed, max_side=7, max_agents=8)


def t_junction() -> Instance:
    # agent 0 parks on (0, 1), the only way of agent 1, unless agent 1 goes first
    grid = GridMap.from_ascii("...\n@.@")
    return Instance(grid, np.array([grid.cell_id(1, 1), grid.cell_id(0, 0)]),
                    np.array([grid.cell_id(0, 1), grid.cell_id(0, 2)]))


def check_result(instance: Instance, result) -> None:
    stats = result.stats
    assert stats.hl_expanded <= stats.hl_generated
    assert stats.ll_expanded <= stats.ll_generated
    if result.solved:
        assert validate_solution(instance, result.paths) == []
        assert stats.sum_of_costs == sum_of_costs(result.paths)
        assert stats.sum_of_costs >= stats.lower_bound
    else:
        assert result.paths == []


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["given", "random", "shortest_first"]))
def test_pp__solutions_on_random_small_instances_are_valid(seed, order):
    instance = random_instance(seed)
    result = PrioritizedPlanner(order=order, restarts=2).solve(instance, seed=seed)
    assert result.status in ("solved", "infeasible")
    check_result(instance, result)
    assert result.stats.hl_expanded <= 3


def test_pp__warehouse_30_agents():
    instance = warehouse(1, 30)
    result = make_planner("pp", order="shortest_first").solve(instance)
    check_result(instance, result)
    assert result.solved and result.stats.algorithm == "pp"
    assert result.stats.ll_calls == 30


def test_pp__given_order_can_fail_where_another_order_succeeds():
    instance = t_junction()
    failed = PrioritizedPlanner().solve(instance)
    assert failed.status == "infeasible"
    assert failed.stats.extra["proof"] == "no tried agent order succeeded"
    assert failed.stats.extra["failed_agents"] == [1]
    solved = PrioritizedPlanner(order=[1, 0]).solve(instance)
    check_result(instance, solved)
    assert solved.solved and solved.stats.sum_of_costs == 4


def test_pp__restarts_try_random_orders():
    instance = t_junction()
    result = PrioritizedPlanner(restarts=20).solve(instance, seed=0)
    check_result(instance, result)
    assert result.solved and result.stats.extra["order"] == [1, 0]
    assert result.stats.hl_expanded == len(result.stats.extra["failed_agents"]) + 1


def test_pp__same_seed_same_result():
    instance = warehouse(2, 50)
    runs = [PrioritizedPlanner(order="random").solve(instance, seed=7) for _ in range(2)]
    assert runs[0].stats.extra["order"] == runs[1].stats.extra["order"]
    assert [p.tolist() for p in runs[0].paths] == [p.tolist() for p in runs[1].paths]
    other = PrioritizedPlanner(order="random").solve(instance, seed=8)
    assert other.stats.extra["order"] != runs[0].stats.extra["order"]


def test_pp__impossible_swap_is_infeasible():
    grid = GridMap.from_ascii("..")
    instance = Instance(grid, np.array([0, 1]), np.array([1, 0]))
    result = PrioritizedPlanner(restarts=3).solve(instance, seed=0)
    assert result.status == "infeasible" and result.stats.hl_expanded == 4


def test_pp__timeout_is_honoured():
    PrioritizedPlanner().solve(warehouse(1, 10))  # kernels compiled / loaded before timing
    instance = warehouse(1, 300)
    result = PrioritizedPlanner().solve(instance, time_limit=0.001)
    assert result.status == "timeout"   # a status, never a hang (how fast: a benchmark number)
    assert result.stats.runtime_s >= 0.001


@pytest.mark.parametrize(
    "options", [{"order": "tallest_first"}, {"restarts": -1}, {"max_ll_nodes": 0}])
def test_pp__rejects_bad_options(options):
    with pytest.raises(PlannerError):
        PrioritizedPlanner(**options)


def test_pp__rejects_an_order_that_is_not_a_permutation():
    with pytest.raises(PlannerError, match="permutation"):
        PrioritizedPlanner(order=[0, 0]).solve(t_junction())
