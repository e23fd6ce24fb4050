"""Corridor and corridor-target reasoning (mapf_env.planners.cbs.corridor, .corridor_target): the
optimum is kept with every option set on corridor-rich random instances, and hand-made corridors
that make ICBS explode are solved in a few CT nodes."""

from __future__ import annotations

import pytest
from cbs_reference import corridor_instances, joint_optimal_soc
from hypothesis import HealthCheck, given, settings
from test_cbs import ICBS, NO_CLOCK, _ascii_instance, check_against_optimum, check_result

from mapf_env.core.grid import GridMap
from mapf_env.planners import CBS
from mapf_env.planners.cbs.corridor import find_corridor

CORRIDOR_OPTIONS = [
    {"reasoning": ("corridor",)},
    {"reasoning": ("corridor_target",)},
    {"reasoning": ("corridor", "corridor_target")},
    {"reasoning": ("target", "corridor_target")},
    {"reasoning": ("target", "corridor", "corridor_target"), "disjoint_splitting": True},
    {"heuristic": "cg", "reasoning": "all"},
    {"prioritize_conflicts": False, "bypass": False,
     "reasoning": ("corridor", "corridor_target")},
    {},  # the default configuration
]


@pytest.mark.parametrize("options", CORRIDOR_OPTIONS,
                         ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "default")
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=corridor_instances())
def test_cbs__corridor_options_keep_the_brute_force_optimum(options, instance):
    expected = joint_optimal_soc(instance, max_states=1_000_000)
    config = {**ICBS, **options} if options else {}
    result = CBS(max_nodes=3000, **config).solve(instance, time_limit=NO_CLOCK)
    check_against_optimum(instance, result, expected)


# A shelf aisle: row 1 is a corridor from (1, 0) to (1, 10); the four corner cells are pockets.
AISLE = """
    .@@@@@@@@@.
    ...........
    .@@@@@@@@@.
"""


def test_cbs__corridor_reasoning_splits_agents_starting_inside_a_corridor_in_a_few_nodes():
    # both start inside, facing each other: one of them must leave the aisle at the far end and
    # step into a pocket (the even-2 pattern of the thesis selection at 100 robots)
    inst = _ascii_instance(AISLE, [(1, 6), (1, 4)], [(0, 0), (2, 10)])
    assert joint_optimal_soc(inst) == 25
    plain = CBS(feasibility_states=0, **ICBS).solve(inst)
    smart = CBS(feasibility_states=0, **{**ICBS, "reasoning": ("corridor",)}).solve(inst)
    check_result(inst, plain, 25)
    check_result(inst, smart, 25)
    assert plain.stats.hl_generated > 1000
    assert smart.stats.hl_generated <= 5 and smart.stats.extra["corridor"] == 1


def test_cbs__corridor_target_reasoning_solves_a_goal_in_front_of_a_follower_in_a_few_nodes():
    # agent 0's goal is one step ahead of it in the aisle; agent 1, right behind, must pass that
    # goal: agent 0 has to leave the aisle, let agent 1 by and come back (the even-4 pattern).
    # Target reasoning splits this one time step at a time.
    inst = _ascii_instance(AISLE, [(1, 5), (1, 6)], [(1, 4), (0, 0)])
    assert joint_optimal_soc(inst) == 18
    for options in ({}, {"reasoning": ("target",)}, {"reasoning": ("corridor",)}):
        result = CBS(feasibility_states=0, max_nodes=3000, **{**ICBS, **options}).solve(inst)
        assert result.status == "node_limit"
    for options in ({"reasoning": ("corridor_target",)}, {}):
        result = CBS(feasibility_states=0, **({**ICBS, **options} if options else {})).solve(inst)
        check_result(inst, result, 18)
        assert result.stats.hl_generated <= 5 and result.stats.extra["corridor_target"] == 1


def test_find_corridor__endpoints_dead_ends_bends_and_rings():
    def corridor(text, cell):
        grid = GridMap.from_ascii(text)
        degree = (grid.neighbors[:, 1:] >= 0).sum(axis=1)
        found = find_corridor(grid.neighbors, degree, grid.cell_id(*cell))
        return None if found is None else [grid.coord(c) for c in found.cells]

    # the aisle: junction cells (degree 3) at both ends
    assert corridor(AISLE, (1, 5)) == [(1, c) for c in range(11)]
    assert corridor(AISLE, (1, 0)) is None  # a junction is no inner cell
    assert corridor(AISLE, (0, 0)) is None  # nor is a pocket (degree 1)
    # a bend between two dead ends
    bend = """
        ...
        @@.
        @@.
    """
    assert corridor(bend, (1, 2)) == [(0, 0), (0, 1), (0, 2), (1, 2), (2, 2)]
    # a ring has no endpoints
    ring = """
        ...
        .@.
        ...
    """
    assert corridor(ring, (0, 1)) is None
