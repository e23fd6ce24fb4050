"""CBS: optimal sum of costs (reference values and brute force), statuses, limits and stats."""

from __future__ import annotations

import os

import numpy as np
import pytest
from cbs_reference import (
    crossing_instances,
    joint_optimal_soc,
    random_tiny_instance,
    tiny_instances,
)
from hypothesis import HealthCheck, given, settings

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners import CBS, make_planner
from mapf_env.planners.base import Deadline, path_costs
from mapf_env.planners.conflicts import all_conflicts
from mapf_env.planners.validate import sum_of_costs, validate_solution

#: No wall-clock limit: tests decide by node limits (``max_nodes``), never by the clock.
NO_CLOCK = float("inf")

#: Benchmark-sized tests run only with MAPF_ENV_SLOW=1 (they take tens of seconds).
SLOW = pytest.mark.skipif(os.environ.get("MAPF_ENV_SLOW") != "1",
                          reason="slow benchmark test: set MAPF_ENV_SLOW=1")

# Optimal SOC of CBSH2-RTC on warehouse-10-20-10-2-1, standard selection (first N rows).
REFERENCE_SOC = [
    ("even-1", 10, 869),
    ("even-1", 30, 2658),
    ("even-5", 30, 2632),
    ("even-1", 50, 4822),
    ("even-2", 50, 4912),
    ("even-3", 50, 4146),
]


def _warehouse_instance(name: str, num_agents: int) -> Instance:
    from conftest import data_file

    from mapf_env.maps import load_map, load_scenario

    grid = load_map(data_file("maps", "warehouse-10-20-10-2-1.map"))
    scen = load_scenario(data_file("scen-even", f"warehouse-10-20-10-2-1-{name}.scen"))
    return scen.instance(grid, num_agents=num_agents)


def check_result(instance: Instance, result, expected_soc: int | None = None) -> None:
    """Every solved output is valid and its stats agree with the validator."""
    stats = result.stats
    assert stats.algorithm == "cbs"
    assert stats.hl_expanded <= stats.hl_generated
    assert stats.ll_expanded <= stats.ll_generated
    assert stats.runtime_s > 0
    if result.status != "solved":
        assert result.paths == [] and stats.sum_of_costs == -1
        return
    assert validate_solution(instance, result.paths) == []
    assert stats.sum_of_costs == sum_of_costs(result.paths)
    assert stats.makespan == int(path_costs(result.paths).max())
    assert stats.lower_bound <= stats.sum_of_costs
    for path in result.paths:  # no trailing waits
        assert len(path) == 1 or path[-2] != path[-1]
    if expected_soc is not None:
        assert stats.sum_of_costs == expected_soc
        assert stats.lower_bound == expected_soc


def check_against_optimum(instance: Instance, result, expected: int | None) -> None:
    """``result`` against the joint-space optimum ``expected`` (None: no solution exists): an
    unsolvable instance is reported infeasible, a node-limited search keeps a valid lower
    bound, and anything else is a valid optimal solution."""
    if expected is None:
        assert result.status == "infeasible"
        return
    assert result.stats.lower_bound <= expected
    if result.status != "node_limit":
        check_result(instance, result, expected)


@pytest.fixture(scope="module", autouse=True)
def _warm_up():
    """Compile the kernels once, so that time limits below measure search time only."""
    grid = GridMap.from_ascii("""
        ....
        .@..
        ....
    """)
    inst = Instance(grid, np.array([0, 3]), np.array([3, 0]))
    CBS(heuristic="none").solve(inst)


ICBS = {"heuristic": "none", "reasoning": (), "disjoint_splitting": False}
PLAIN = {**ICBS, "prioritize_conflicts": False, "bypass": False}


@pytest.mark.parametrize("config", ["default", "icbs"])
@pytest.mark.parametrize(("scen", "num_agents", "soc"), REFERENCE_SOC)
def test_cbs__reference_optimal_soc(scen, num_agents, soc, config):
    inst = _warehouse_instance(scen, num_agents)
    result = CBS(**({} if config == "default" else ICBS)).solve(inst, time_limit=NO_CLOCK)
    assert result.status == "solved"
    check_result(inst, result, soc)


@SLOW
@pytest.mark.parametrize("scen", ["even-1", "even-2", "even-3", "even-4", "even-5"])
def test_cbs__default_solves_every_warehouse_instance_at_100_agents(scen):
    inst = _warehouse_instance(scen, 100)
    result = CBS().solve(inst, time_limit=NO_CLOCK)
    assert result.status == "solved"
    check_result(inst, result, 9782 if scen == "even-1" else None)


def test_cbs__default_matches_reference_at_100_agents():
    inst = _warehouse_instance("even-1", 100)
    result = CBS().solve(inst, time_limit=NO_CLOCK)
    check_result(inst, result, 9782)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_instances())
def test_cbs__matches_joint_space_brute_force(instance):
    expected = joint_optimal_soc(instance)
    result = CBS(max_nodes=3000, **ICBS).solve(instance, time_limit=NO_CLOCK)
    if expected is None:
        assert result.status == "infeasible"
    elif result.status == "node_limit":
        # plain ICBS is exponential in the cost increments a corridor forces (a 3-agent 4x4
        # instance can need > 10^5 CT nodes); the bound it proved must still be a lower bound
        assert result.stats.lower_bound <= expected
    else:
        assert result.status == "solved"
        check_result(instance, result, expected)


def test_cbs__solves_most_tiny_instances_within_a_small_node_budget():
    rng = np.random.default_rng(7)
    outcomes = []
    for _ in range(100):
        instance = random_tiny_instance(rng)
        result = CBS(max_nodes=3000, **ICBS).solve(instance, time_limit=NO_CLOCK)
        expected = joint_optimal_soc(instance)
        if result.status == "solved":
            assert result.stats.sum_of_costs == expected
        elif result.status == "infeasible":
            assert expected is None
        outcomes.append(result.status)
    assert outcomes.count("node_limit") <= 5, outcomes


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tiny_instances())
def test_cbs__plain_cbs_without_icbs_parts_is_also_optimal(instance):
    expected = joint_optimal_soc(instance)
    if expected is None:
        return
    result = CBS(max_nodes=3000, **PLAIN).solve(instance)
    if result.status == "node_limit":
        assert result.stats.lower_bound <= expected
    else:
        assert result.status == "solved"
        check_result(instance, result, expected)


def test_cbs__corridor_swap_is_infeasible():
    grid = GridMap.from_ascii("....")
    inst = Instance(grid, np.array([0, 3]), np.array([3, 0]))
    result = CBS().solve(inst)
    assert result.status == "infeasible"
    check_result(inst, result)
    # without the solvability check plain CBS never runs out of nodes: the node limit stops it
    result = CBS(feasibility_states=0, max_nodes=200, **PLAIN).solve(inst)
    assert result.status == "node_limit"
    assert result.stats.hl_generated >= 200
    check_result(inst, result)


def test_cbs__swap_with_a_side_pocket_is_solved():
    grid = GridMap.from_ascii("""
        ....
        @.@@
    """)
    inst = Instance(grid, np.array([grid.cell_id(0, 0), grid.cell_id(0, 3)]),
                    np.array([grid.cell_id(0, 3), grid.cell_id(0, 0)]))
    result = CBS().solve(inst)
    assert result.status == "solved"
    check_result(inst, result, joint_optimal_soc(inst))


def test_cbs__target_conflict_agent_must_wait_for_passer():
    """Agent 0's goal lies on agent 1's only route: agent 0 must arrive after agent 1 passes."""
    grid = GridMap.from_ascii("""
        @.@@@
        .....
    """)
    inst = Instance(grid, np.array([grid.cell_id(0, 1), grid.cell_id(1, 0)]),
                    np.array([grid.cell_id(1, 2), grid.cell_id(1, 4)]))
    result = CBS().solve(inst)
    check_result(inst, result, joint_optimal_soc(inst))


def test_cbs__agent_on_its_goal_costs_zero_or_steps_aside():
    grid = GridMap.from_ascii("""
        .....
        @@.@@
    """)
    mid = grid.cell_id(0, 2)
    inst = Instance(grid, np.array([mid, grid.cell_id(0, 0)]), np.array([mid, grid.cell_id(0, 4)]))
    result = CBS().solve(inst)
    check_result(inst, result, joint_optimal_soc(inst))
    lone = Instance(grid, np.array([mid]), np.array([mid]))
    result = CBS().solve(lone)
    assert result.status == "solved" and result.paths[0].tolist() == [mid]
    assert result.stats.sum_of_costs == 0


@pytest.mark.parametrize("config", ["default", "icbs"])
def test_cbs__timeout_is_honoured(config, monkeypatch):
    # the deadline expires at its 30th check, however fast the machine is: the search stops
    # with status "timeout" (how closely a real limit is kept is a benchmark number,
    # benchmarks/planners.py, not a unit-test assertion)
    inst = _warehouse_instance("even-2" if config == "default" else "even-1",
                               150 if config == "default" else 100)
    checks = {"n": 0}

    def expired(self) -> bool:
        checks["n"] += 1
        return checks["n"] > 30

    monkeypatch.setattr(Deadline, "expired", expired)
    result = CBS(**({} if config == "default" else ICBS)).solve(inst, time_limit=NO_CLOCK)
    assert result.status == "timeout"
    assert checks["n"] == 31  # it stops at the first expired check
    check_result(inst, result)
    assert result.stats.lower_bound >= int(inst.shortest_path_lengths().sum())


def test_cbs__node_limit():
    inst = _warehouse_instance("even-1", 100)
    result = CBS(max_nodes=20, **ICBS).solve(inst, time_limit=NO_CLOCK)
    assert result.status == "node_limit"
    assert 20 <= result.stats.hl_generated <= 22
    check_result(inst, result)


def test_cbs__deterministic_and_seed_independent():
    inst = _warehouse_instance("even-4", 30)
    first = CBS().solve(inst, seed=0)
    second = CBS().solve(inst, seed=123)
    assert first.status == second.status == "solved"
    assert all(np.array_equal(p, q) for p, q in zip(first.paths, second.paths, strict=True))
    assert first.stats.hl_generated == second.stats.hl_generated


def test_cbs__stats_and_phases_are_filled():
    inst = _warehouse_instance("even-2", 30)
    result = CBS().solve(inst)
    check_result(inst, result)
    stats = result.stats
    assert stats.ll_calls >= inst.num_agents
    assert stats.hl_generated >= 1 and stats.ll_generated > 0
    assert {"root", "low_level", "conflicts", "classify"} <= set(stats.phase_s)
    assert sum(stats.phase_s.values()) <= stats.runtime_s + 1e-6
    assert stats.extra["options"]["heuristic"] == "dg"


def test_cbs__root_has_no_conflicts_when_paths_are_independent():
    grid = GridMap.from_ascii("""
        ....
        ....
    """)
    inst = Instance(grid, np.array([0, 4]), np.array([3, 7]))
    result = CBS().solve(inst)
    check_result(inst, result, 6)
    assert result.stats.hl_generated == 1 and result.stats.hl_expanded == 0


def test_cbs__registry_and_option_errors():
    assert isinstance(make_planner("cbs"), CBS)
    assert make_planner("cbs", bypass=False).bypass is False
    with pytest.raises(PlannerError, match="heuristic"):
        CBS(heuristic="magic")
    with pytest.raises(PlannerError, match="max_nodes"):
        CBS(max_nodes=0)


def test_all_conflicts__kinds_and_times():
    grid = GridMap.from_ascii("""
        .....
        .....
    """)
    # agent 0 walks right along row 0; agent 1 walks left along row 0 (swap), agent 2 sits
    a = np.array([0, 1, 2, 3], dtype=np.int32)
    b = np.array([4, 3, 2, 1], dtype=np.int32)
    c = np.array([2], dtype=np.int32)
    conflicts = all_conflicts([a, b, c], grid.num_cells)
    rows = {tuple(r) for r in conflicts.tolist()}
    assert (0, 0, 1, 2, -1, 2) in rows  # vertex: both at cell 2 at t=2
    assert (2, 2, 0, 2, -1, 2) in rows  # target: agent 2 finished at cell 2, agent 0 passes
    assert (2, 2, 1, 2, -1, 2) in rows
    assert len(rows) == 3
    swap = all_conflicts([np.array([0, 1], np.int32), np.array([1, 0], np.int32)], grid.num_cells)
    assert swap.tolist() == [[1, 0, 1, 0, 1, 1]]


# ---------------------------------------------------------------------------------------------
# issue 7: heuristics and symmetry reasoning keep the optimum
# ---------------------------------------------------------------------------------------------
OPTION_SETS = [
    {"heuristic": "cg"},
    {"heuristic": "dg"},
    {"heuristic": "wdg"},
    {"reasoning": ("target",)},
    {"reasoning": ("corridor",)},
    {"disjoint_splitting": True},
    {"heuristic": "wdg", "reasoning": ("target", "corridor")},
    {"heuristic": "wdg", "reasoning": ("target", "corridor"), "disjoint_splitting": True},
    {"heuristic": "cg", "prioritize_conflicts": False, "bypass": False, "reasoning": ("target",)},
    {"reasoning": ("rectangle",)},
    {"heuristic": "wdg", "reasoning": "all"},
    {"heuristic": "wdg", "reasoning": "all", "disjoint_splitting": True},
    {"heuristic": "dg", "reasoning": "all", "disjoint_splitting": True},  # the default
]


@pytest.mark.parametrize("options", OPTION_SETS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()))
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=tiny_instances())
def test_cbs__every_option_set_keeps_the_brute_force_optimum(options, instance):
    expected = joint_optimal_soc(instance)
    result = CBS(max_nodes=2000, **{**ICBS, **options}).solve(instance, time_limit=NO_CLOCK)
    if expected is None:
        assert result.status == "infeasible"
        return
    assert result.stats.lower_bound <= expected
    assert result.stats.extra.get("root_soc", 0) + result.stats.extra.get("root_h", 0) <= expected
    if result.status != "node_limit":
        assert result.status == "solved"
        check_result(instance, result, expected)


@pytest.mark.parametrize("options", [{"reasoning": ("rectangle",)},
                                     {"heuristic": "wdg", "reasoning": "all"},
                                     {"heuristic": "dg", "reasoning": "all",
                                      "disjoint_splitting": True}],
                         ids=["rectangle", "wdg+symmetry", "dg+symmetry+disjoint"])
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=crossing_instances())
def test_cbs__rectangle_reasoning_keeps_the_optimum_on_crossing_agents(options, instance):
    expected = joint_optimal_soc(instance, max_states=3_000_000)
    # WDG runs a two-agent sub-search per CT node: a rare hard draw spent ~1 min on 3000 nodes
    max_nodes = 500 if options.get("heuristic") == "wdg" else 3000
    result = CBS(max_nodes=max_nodes, **{**ICBS, **options}).solve(instance, time_limit=NO_CLOCK)
    check_against_optimum(instance, result, expected)


def test_cbs__rectangle_reasoning_solves_a_forced_crossing_in_a_few_nodes():
    # a1 must cross columns 2..5 within rows 2..5, a2 rows 2..5 within columns 2..5, both on the
    # same wavefront: plain CBS splits the rectangle one collision cell at a time
    grid = GridMap.from_passable(np.ones((8, 8), dtype=bool))
    inst = Instance(grid, np.array([grid.cell_id(2, 0), grid.cell_id(0, 2)]),
                    np.array([grid.cell_id(5, 6), grid.cell_id(6, 5)]))
    plain = CBS(**ICBS).solve(inst)
    smart = CBS(**{**ICBS, "reasoning": ("rectangle",)}).solve(inst)
    check_result(inst, plain, 19)
    check_result(inst, smart, 19)
    assert plain.stats.hl_generated > 100
    assert smart.stats.hl_generated <= 5 and smart.stats.extra["rectangle"] >= 1
    big = GridMap.from_passable(np.ones((12, 12), dtype=bool))
    inst = Instance(big, np.array([big.cell_id(2, 0), big.cell_id(0, 2)]),
                    np.array([big.cell_id(9, 10), big.cell_id(10, 9)]))
    assert CBS(max_nodes=2000, **ICBS).solve(inst).status == "node_limit"
    result = CBS(**{**ICBS, "reasoning": ("rectangle",)}).solve(inst)
    check_result(inst, result, 35)
    assert result.stats.hl_generated <= 5


def _ascii_instance(text: str, starts, goals) -> Instance:
    grid = GridMap.from_ascii(text)
    return Instance(grid, np.array([grid.cell_id(*s) for s in starts]),
                    np.array([grid.cell_id(*g) for g in goals]))


def test_cbs__corridor_reasoning_solves_a_head_on_corridor_in_a_few_nodes():
    inst = _ascii_instance("""
        ..@@@@@@@@..
        ............
        ..@@@@@@@@..
    """, [(1, 0), (1, 11)], [(1, 11), (1, 0)])
    plain = CBS(feasibility_states=0, **ICBS).solve(inst)
    smart = CBS(feasibility_states=0, **{**ICBS, "reasoning": ("corridor",)}).solve(inst)
    check_result(inst, plain, 32)
    check_result(inst, smart, 32)
    assert plain.stats.hl_generated > 1000
    assert smart.stats.hl_generated <= 5 and smart.stats.extra["corridor"] >= 1


def test_cbs__target_reasoning_solves_a_late_passer_in_a_few_nodes():
    # agent 0 finishes at t=1 in the corridor below its pocket; agent 1 passes at t=17
    inst = _ascii_instance("""
        @@@@@@@@@@@@@@@@@.@@
        ....................
    """, [(0, 17), (1, 0)], [(1, 17), (1, 19)])
    plain = CBS(feasibility_states=0, **ICBS).solve(inst)
    smart = CBS(feasibility_states=0, **{**ICBS, "reasoning": ("target",)}).solve(inst)
    check_result(inst, plain, 37)
    check_result(inst, smart, 37)
    assert plain.stats.hl_generated >= 30
    assert smart.stats.hl_generated <= 5 and smart.stats.extra["target"] >= 1


@pytest.mark.parametrize("heuristic", ["cg", "dg", "wdg"])
def test_cbs__heuristics_keep_reference_optimum_and_raise_the_root_bound(heuristic):
    inst = _warehouse_instance("even-1", 50)
    result = CBS(heuristic=heuristic, reasoning=("target", "corridor")).solve(inst)
    check_result(inst, result, 4822)
    assert result.stats.extra["root_soc"] + result.stats.extra["root_h"] <= 4822


def test_cbs__wdg_root_bound_is_tight_on_a_two_agent_swap():
    """Two agents meeting head-on in a corridor with one pocket: the WDG edge weight is exactly
    the pair's extra cost, so the root bound equals the optimum."""
    inst = _ascii_instance("""
        ......
        @@.@@@
    """, [(0, 0), (0, 5)], [(0, 5), (0, 0)])
    expected = joint_optimal_soc(inst)
    result = CBS(heuristic="wdg").solve(inst)
    check_result(inst, result, expected)
    assert result.stats.extra["root_soc"] + result.stats.extra["root_h"] == expected


def test_constraints__rows_for_owner_and_others_and_violations():
    from mapf_env.planners.constraints import (
        EDGE,
        INF_TIME,
        LENGTH_MAX,
        LENGTH_MIN,
        POSITIVE,
        VERTEX,
        Constraint,
        agent_constraint_rows,
        path_violates,
    )

    cons = [Constraint.positive(0, 5, 3), Constraint.positive_edge(1, 6, 7, 4),
            Constraint.length_max(2, 9, 8), Constraint.vertex(3, 1, 2), Constraint.edge(3, 1, 2, 5)]
    rows3 = agent_constraint_rows(cons, 3).tolist()
    assert rows3 == [[VERTEX, 5, -1, 3, 3], [VERTEX, 6, -1, 3, 3], [VERTEX, 7, -1, 4, 4],
                     [EDGE, 7, 6, 4, 4], [VERTEX, 9, -1, 8, INF_TIME], [VERTEX, 1, -1, 2, 2],
                     [EDGE, 1, 2, 5, 5]]
    assert agent_constraint_rows(cons, 1).tolist()[1:3] == [[POSITIVE, 6, -1, 3, 3],
                                                           [POSITIVE, 7, -1, 4, 4]]
    assert agent_constraint_rows(cons, 2).tolist()[-1] == [LENGTH_MAX, 9, -1, 8, 8]
    path = np.array([0, 1, 2, 2, 3], dtype=np.int32)  # cost 4, then at 3 forever
    rows = lambda *r: np.array([r], dtype=np.int64)  # noqa: E731
    assert path_violates(path, rows(VERTEX, 2, -1, 3, 3))
    assert not path_violates(path, rows(VERTEX, 2, -1, 4, 9))
    assert path_violates(path, rows(VERTEX, 3, -1, 50, INF_TIME))  # stays at its goal
    assert path_violates(path, rows(EDGE, 1, 2, 0, 9)) and not path_violates(path, rows(EDGE, 1, 2, 3, 9))
    assert path_violates(path, rows(POSITIVE, 1, -1, 2, 2)) and not path_violates(path, rows(POSITIVE, 3, -1, 7, 7))
    assert path_violates(path, rows(LENGTH_MAX, 3, -1, 3, 3)) and not path_violates(path, rows(LENGTH_MAX, 3, -1, 4, 4))
    assert path_violates(path, rows(LENGTH_MIN, 3, -1, 4, 4)) and not path_violates(path, rows(LENGTH_MIN, 3, -1, 3, 3))
