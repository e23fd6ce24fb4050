"""PBS: valid solutions, near-optimal cost on reference instances, limits and status semantics."""

from __future__ import annotations

import numpy as np
import planner_instances
import pytest
from conftest import data_file
from hypothesis import given, settings
from hypothesis import strategies as st
from planner_instances import warehouse

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners import PBS, make_planner, sum_of_costs, validate_solution

# optimal SOC (CBSH2-RTC, issue 3), standard selection = first N rows
REFERENCE_SOC = [(1, 10, 869), (1, 30, 2658), (1, 50, 4822), (1, 100, 9782), (2, 50, 4912),
                 (3, 50, 4146), (5, 30, 2632)]


def random_instance(seed: int) -> Instance:
    return planner_instances.random_instance(seed, max_side=6, max_agents=6)


def check_result(instance: Instance, result) -> None:
    stats = result.stats
    assert stats.hl_expanded <= stats.hl_generated
    assert stats.ll_expanded <= stats.ll_generated
    assert stats.ll_calls >= instance.num_agents or result.status != "solved"
    if result.solved:
        assert validate_solution(instance, result.paths) == []
        assert stats.sum_of_costs == sum_of_costs(result.paths)
        assert stats.makespan == max(len(p) - 1 for p in result.paths)
        assert stats.sum_of_costs >= stats.lower_bound
        assert all(p.dtype == np.int32 for p in result.paths)
    else:
        assert result.paths == [] and stats.sum_of_costs == -1


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_pbs__solutions_on_random_small_instances_are_valid(seed):
    instance = random_instance(seed)
    result = PBS().solve(instance, time_limit=float("inf"))  # stops on solving, not the clock
    assert result.status in ("solved", "infeasible")
    check_result(instance, result)


def test_pbs__t_junction_needs_the_right_priority():
    # agent 0 would park on (0, 1), the only way of agent 1; PBS must put agent 1 first
    grid = GridMap.from_ascii("...\n@.@")
    instance = Instance(grid, np.array([grid.cell_id(1, 1), grid.cell_id(0, 0)]),
                        np.array([grid.cell_id(0, 1), grid.cell_id(0, 2)]))
    result = PBS().solve(instance)
    check_result(instance, result)
    assert result.solved and result.stats.sum_of_costs == 2 + 2


@pytest.mark.parametrize(
    ("ascii_map", "starts", "goals"),
    [
        ("..", [(0, 0), (0, 1)], [(0, 1), (0, 0)]),  # must swap in a 1x2 corridor
        ("...", [(0, 0), (0, 2)], [(0, 2), (0, 1)]),  # must pass each other in a corridor
    ],
)
def test_pbs__exhausted_priority_tree_is_infeasible(ascii_map, starts, goals):
    grid = GridMap.from_ascii(ascii_map)
    instance = Instance(grid, grid.cell_ids(np.array(starts)), grid.cell_ids(np.array(goals)))
    result = PBS().solve(instance)
    assert result.status == "infeasible"
    assert result.stats.extra["proof"] == "priority tree exhausted"
    check_result(instance, result)


@pytest.mark.parametrize(("scen", "num_agents", "optimal"), REFERENCE_SOC)
def test_pbs__soc_within_half_percent_of_optimal(scen, num_agents, optimal):
    instance = warehouse(scen, num_agents)
    result = PBS().solve(instance, time_limit=30.0)
    check_result(instance, result)
    assert optimal <= result.stats.sum_of_costs <= optimal * 1.005


def test_pbs__agent_starting_on_its_goal():
    instance = warehouse(5, 50)  # row 42 of even-5 has start == goal
    resting = np.flatnonzero(instance.starts == instance.goals)
    assert resting.size == 1
    result = PBS().solve(instance, time_limit=30.0)
    check_result(instance, result)


def test_pbs__timeout_is_honoured():
    PBS().solve(warehouse(1, 10))  # kernels compiled / loaded before timing
    instance = warehouse(1, 300)  # about 2 s unconstrained on the reference machine
    result = PBS().solve(instance, time_limit=0.2)
    # a status, never before the limit; how closely it is kept is a benchmark number
    assert result.status == "timeout"
    assert result.stats.runtime_s >= 0.2
    check_result(instance, result)


def test_pbs__node_limit():
    result = PBS(max_hl_nodes=1).solve(warehouse(1, 30))  # the root has 4 collisions
    assert result.status == "node_limit" and result.stats.hl_expanded == 2
    check_result(warehouse(1, 30), result)


def test_pbs__deterministic_and_registered():
    instance = warehouse(2, 50)
    first = make_planner("pbs").solve(instance, seed=1)
    second = PBS().solve(instance, seed=2)
    assert [p.tolist() for p in first.paths] == [p.tolist() for p in second.paths]
    for name in ("hl_generated", "hl_expanded", "ll_generated", "ll_expanded", "ll_calls"):
        assert getattr(first.stats, name) == getattr(second.stats, name)
    assert first.stats.algorithm == "pbs"
    assert set(first.stats.phase_s) >= {"root", "path_finding", "conflicts"}


def test_pbs__earliest_conflict_selection():
    instance = warehouse(1, 50)
    result = PBS(conflict_selection="earliest").solve(instance, time_limit=30.0)
    check_result(instance, result)
    assert result.solved and result.stats.sum_of_costs <= 4822 * 1.01


def test_pbs__bucket_selection_of_the_thesis():
    from mapf_env.maps import load_map, load_scenario

    grid = load_map(data_file("maps", "warehouse-10-20-10-2-1.map"))
    scenario = load_scenario(data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen"))
    instance = scenario.instance(grid, buckets=range(10))  # the thesis's 100 robots
    result = PBS().solve(instance, time_limit=30.0)
    check_result(instance, result)
    assert result.solved


@pytest.mark.parametrize(
    "options",
    [{"conflict_selection": "random"}, {"max_hl_nodes": 0}, {"max_ll_nodes": 0}],
)
def test_pbs__rejects_bad_options(options):
    with pytest.raises(PlannerError):
        PBS(**options)


def test_pbs__rejects_bad_time_limit():
    with pytest.raises(PlannerError):
        PBS().solve(random_instance(0), time_limit=0)
