"""Generalised rectangle corners (``CBS(generalised_rectangles=True)``): rectangle corners may
come from the agent's path where its MDD is wider than one cell. Only the candidates change (the
explicit soundness check of every rectangle stays), so the optimum must be kept; the option is
off by default and leaves the default search untouched."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from cbs_reference import crossing_instances, joint_optimal_soc, tiny_instances
from hypothesis import HealthCheck, given, settings
from test_cbs import ICBS, SLOW, _warehouse_instance, check_against_optimum, check_result

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.planners import CBS, make_planner
from mapf_env.planners.cbs_reasoning import SymmetryReasoner
from mapf_env.planners.mdd import build_mdd

GENERALISED_OPTIONS = [
    {**ICBS, "rectangle_reasoning": True, "generalised_rectangles": True},
    {"generalised_rectangles": True},  # the default configuration otherwise
]
IDS = ["icbs+rectangle+generalised", "default+generalised"]


def _check_optimum(instance: Instance, options: dict, max_states: int) -> None:
    expected = joint_optimal_soc(instance, max_states=max_states)
    result = CBS(max_nodes=3000, **options).solve(instance, time_limit=20.0)
    assert result.stats.extra["options"]["generalised_rectangles"] is True
    check_against_optimum(instance, result, expected)


@pytest.mark.parametrize("options", GENERALISED_OPTIONS, ids=IDS)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=crossing_instances())
def test_cbs__generalised_rectangles_keep_the_optimum_on_crossing_agents(options, instance):
    _check_optimum(instance, options, max_states=3_000_000)


@pytest.mark.parametrize("options", GENERALISED_OPTIONS, ids=IDS)
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=tiny_instances())
def test_cbs__generalised_rectangles_keep_the_optimum_on_tiny_instances(options, instance):
    _check_optimum(instance, options, max_states=400_000)


def test_cbs__generalised_rectangles_is_an_opt_in_option_reported_with_the_others():
    assert CBS().generalised_rectangles is False
    assert make_planner("cbs").options()["generalised_rectangles"] is False
    planner = make_planner("cbs", generalised_rectangles=True)
    assert planner.options()["generalised_rectangles"] is True
    assert "generalised_rectangles=True" in repr(planner)
    grid = GridMap.from_passable(np.ones((8, 8), dtype=bool))
    inst = Instance(grid, np.array([grid.cell_id(2, 0), grid.cell_id(0, 2)]),
                    np.array([grid.cell_id(5, 6), grid.cell_id(6, 5)]))
    on = planner.solve(inst)
    assert on.stats.extra["options"]["generalised_rectangles"] is True
    assert on.stats.extra["rectangle_generalised"] == 0  # singleton corners suffice here
    off = make_planner("cbs").solve(inst)
    assert "rectangle_generalised" not in off.stats.extra
    # without rectangle reasoning the option has no effect (and no counter)
    idle = CBS(rectangle_reasoning=False, generalised_rectangles=True).solve(inst)
    assert "rectangle_generalised" not in idle.stats.extra


def test_cbs__generalised_rectangles_leave_the_forced_crossing_unchanged():
    # the singleton rule already finds this rectangle: the option must try it first and end
    # with the very same search (same CT, same SOC)
    grid = GridMap.from_passable(np.ones((8, 8), dtype=bool))
    inst = Instance(grid, np.array([grid.cell_id(2, 0), grid.cell_id(0, 2)]),
                    np.array([grid.cell_id(5, 6), grid.cell_id(6, 5)]))
    base = CBS(**{**ICBS, "rectangle_reasoning": True}).solve(inst)
    gen = CBS(**{**ICBS, "rectangle_reasoning": True, "generalised_rectangles": True}).solve(inst)
    check_result(inst, gen, 19)
    assert gen.stats.hl_generated == base.stats.hl_generated
    assert gen.stats.extra["rectangle"] == base.stats.extra["rectangle"] >= 1


def _reasoner(grid: GridMap, generalised: bool) -> SymmetryReasoner:
    # _candidates reads only the grid and the flag
    reasoner = SymmetryReasoner.__new__(SymmetryReasoner)
    reasoner.search = SimpleNamespace(instance=SimpleNamespace(grid=grid))
    reasoner.generalised = generalised
    return reasoner


def test_candidates__generalised_corners_where_the_mdd_has_no_singleton():
    # an agent one step behind its shortest time (one wait of slack): its MDD is wider than one
    # cell at every level but the goal's, so the singleton rule finds no near corner for a
    # conflict after the wait; the generalised rule takes the start of the straight run
    grid = GridMap.from_passable(np.ones((4, 6), dtype=bool))
    start, goal = grid.cell_id(0, 0), grid.cell_id(2, 4)
    mdd = build_mdd(grid.neighbors, grid.distances(goal), start, goal, 7,
                    np.zeros((0, 5), dtype=np.int64))
    assert [mdd.width(t) for t in range(8)] == [1, 3, 5, 6, 6, 5, 2, 1]
    moves = [(0, 0), (0, 0), (0, 1), (1, 1), (1, 2), (2, 2), (2, 3), (2, 4)]  # waits at t = 0
    path = np.array([grid.cell_id(*rc) for rc in moves], dtype=np.int32)
    cell, t = int(path[4]), 4
    assert _reasoner(grid, False)._candidates(path, mdd, cell, t) == ([], [7])
    # the straight run through the conflict is t = 1..7 (the wait at t = 0 breaks it)
    assert _reasoner(grid, True)._candidates(path, mdd, cell, t) == ([1], [7])


def test_candidates__the_singleton_choice_comes_first():
    grid = GridMap.from_passable(np.ones((4, 6), dtype=bool))
    start, goal = grid.cell_id(0, 0), grid.cell_id(2, 4)
    mdd = build_mdd(grid.neighbors, grid.distances(goal), start, goal, 6,
                    np.zeros((0, 5), dtype=np.int64))
    moves = [(0, 0), (0, 1), (1, 1), (1, 2), (2, 2), (2, 3), (2, 4)]
    path = np.array([grid.cell_id(*rc) for rc in moves], dtype=np.int32)
    for generalised in (False, True):
        # a monotone shortest path: start and goal are singletons and end the straight run,
        # so both rules give the same single choice
        assert _reasoner(grid, generalised)._candidates(path, mdd, int(path[3]), 3) == ([0], [6])


@SLOW
def test_cbs__generalised_rectangles_on_the_one_warehouse_instance_where_they_apply():
    # warehouse even-4, standard selection, N = 120: the only instance of even-1..5 at N = 60,
    # 80, 100, 105, 110, 115, 120 where a generalised corner gives a rectangle that the
    # singleton rule misses (one rectangle, one CT node fewer, the same optimal SOC)
    inst = _warehouse_instance("even-4", 120)
    off = CBS().solve(inst, time_limit=60.0)
    on = CBS(generalised_rectangles=True).solve(inst, time_limit=60.0)
    check_result(inst, off, 11777)
    check_result(inst, on, 11777)
    assert on.stats.extra["rectangle_generalised"] == 1
    assert (off.stats.hl_generated, on.stats.hl_generated) == (752, 751)
