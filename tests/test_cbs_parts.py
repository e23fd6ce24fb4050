"""The CBS core's public parts (mapf_env.planners.cbs): the ``reasoning`` option, the reasoner
chain, the protocols, rectangle corners, and the two-agent sub-search of WDG."""

from __future__ import annotations

import numpy as np
import pytest
from test_cbs import ICBS, NO_CLOCK, check_result

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners import make_planner
from mapf_env.planners.base import Deadline, PlannerStats
from mapf_env.planners.cbs import (
    CBS,
    REASONING,
    CBSSearch,
    ConflictReasoner,
    Heuristic,
    SearchContext,
    SearchOptions,
    pair_search,
    parse_reasoning,
)
from mapf_env.planners.cbs.parts import CHAIN_ORDER, make_heuristic, make_reasoners
from mapf_env.planners.cbs.rectangle import RectangleReasoner
from mapf_env.planners.cbs.tree import make_root
from mapf_env.planners.mdd import build_mdd
from mapf_env.policies.factory import parse_planner_spec


def _crossing() -> Instance:
    grid = GridMap.from_passable(np.ones((8, 8), dtype=bool))
    return Instance(grid, np.array([grid.cell_id(2, 0), grid.cell_id(0, 2)]),
                    np.array([grid.cell_id(5, 6), grid.cell_id(6, 5)]))


def test_reasoning__names_strings_and_order():
    assert parse_reasoning("all") == REASONING
    assert parse_reasoning("none") == parse_reasoning("") == parse_reasoning(()) == ()
    assert parse_reasoning("rectangle+target") == ("target", "rectangle")
    assert parse_reasoning(["corridor-target", "corridor"]) == ("corridor", "corridor_target")
    assert CBS().reasoning == REASONING
    with pytest.raises(PlannerError, match="symmetry"):
        parse_reasoning("target+symmetry")
    with pytest.raises(PlannerError):
        parse_reasoning(3)


def test_reasoning__planner_specs_and_removed_flags():
    name, options = parse_planner_spec("cbs:heuristic=wdg:reasoning=target+corridor")
    planner = make_planner(name, **options)
    assert planner.reasoning == ("target", "corridor") and planner.heuristic == "wdg"
    assert planner.options()["reasoning"] == ("target", "corridor")
    assert "reasoning=('target', 'corridor')" in repr(planner)
    for removed in ("symmetry", "target_reasoning", "generalised_rectangles"):
        with pytest.raises(PlannerError):
            make_planner("cbs", **{removed: True})


def test_parts__chain_order_is_fixed_and_parts_meet_their_protocols():
    ctx = SearchContext(_crossing(), SearchOptions(), Deadline(NO_CLOCK), PlannerStats("cbs"))
    chain = make_reasoners(("rectangle", "target", "corridor", "corridor_target"), ctx)
    assert tuple(r.name for r in chain) == CHAIN_ORDER
    assert all(isinstance(r, ConflictReasoner) for r in chain)
    assert make_heuristic("none", ctx) is None
    for name in ("cg", "dg", "wdg"):
        h = make_heuristic(name, ctx, lambda view, a, b: ("solved", [], PlannerStats("cbs")))
        assert isinstance(h, Heuristic)
    with pytest.raises(PlannerError):
        make_heuristic("wdg", ctx)


def _rectangle_reasoner(grid: GridMap) -> RectangleReasoner:
    instance = Instance(grid, np.array([0]), np.array([1]))
    return RectangleReasoner(SearchContext(instance, SearchOptions(), Deadline(NO_CLOCK),
                                           PlannerStats("cbs")))


def test_rectangle__corners_need_mdd_singletons():
    # an agent one step behind its shortest time (one wait of slack): its MDD is wider than one
    # cell at every level but the goal's, so the singleton rule finds no near corner
    grid = GridMap.from_passable(np.ones((4, 6), dtype=bool))
    start, goal = grid.cell_id(0, 0), grid.cell_id(2, 4)
    mdd = build_mdd(grid.neighbors, grid.distances(goal), start, goal, 7,
                    np.zeros((0, 5), dtype=np.int64))
    assert [mdd.width(t) for t in range(8)] == [1, 3, 5, 6, 6, 5, 2, 1]
    moves = [(0, 0), (0, 0), (0, 1), (1, 1), (1, 2), (2, 2), (2, 3), (2, 4)]  # waits at t = 0
    path = np.array([grid.cell_id(*rc) for rc in moves], dtype=np.int32)
    assert _rectangle_reasoner(grid)._corners(path, mdd, int(path[4]), 4) is None
    # a monotone shortest path: start and goal are singletons and end the straight run
    mdd = build_mdd(grid.neighbors, grid.distances(goal), start, goal, 6,
                    np.zeros((0, 5), dtype=np.int64))
    path = path[1:]
    assert _rectangle_reasoner(grid)._corners(path, mdd, int(path[3]), 3) == (start, goal)


def test_pair_search__is_the_two_agent_cbs_under_the_parents_constraints():
    inst = _crossing()
    stats = PlannerStats(algorithm="cbs")
    search = CBSSearch(SearchOptions(heuristic="none", reasoning=()), inst, Deadline(NO_CLOCK),
                       stats)
    status, paths = search.run()
    assert status == "solved"
    root = CBSSearch(SearchOptions(), inst, Deadline(NO_CLOCK), PlannerStats("cbs"))
    node = make_root(root.ctx)
    assert node is not None and node.num_conflicts > 0
    sub_stats = PlannerStats(algorithm="cbs")
    sub = pair_search(root.ctx, root.ctx.view(node), 0, 1, sub_stats)
    assert sub.options.max_nodes == SearchOptions().wdg_nodes and sub.options.heuristic == "none"
    sub_status, sub_paths = sub.run()
    assert sub_status == "solved"
    assert sum(len(p) - 1 for p in sub_paths) == sum(len(p) - 1 for p in paths) == 19


def test_cbs__options_are_a_frozen_config():
    planner = CBS(**ICBS, max_nodes=7)
    assert planner.options() == {"heuristic": "none", "prioritize_conflicts": True, "bypass": True,
                                 "reasoning": (), "disjoint_splitting": False, "max_nodes": 7,
                                 "wdg_nodes": 64, "feasibility_states": 1 << 20}
    inst = _crossing()
    result = planner.solve(inst, time_limit=NO_CLOCK)
    assert result.status == "node_limit"
    check_result(inst, result)
    # the stats hold lists where the config holds tuples, so they survive a JSON round trip
    assert result.stats.extra["options"] == {**planner.options(), "reasoning": []}
