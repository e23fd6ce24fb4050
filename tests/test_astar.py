"""Space-time A* against an independent time-expanded BFS, goal handling, limits and growth."""

from __future__ import annotations

import numpy as np
from cbs_reference import check_path, grid_and_constraints, reference_cost
from hypothesis import given, settings

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.planners.astar import OccupancyTable, SpaceTimeAStar, index_constraints
from mapf_env.planners.constraints import EDGE, INF_TIME, LENGTH_MAX, POSITIVE, VERTEX

NO_ROWS = np.zeros((0, 5), dtype=np.int64)


@settings(max_examples=300, deadline=None)
@given(grid_and_constraints())
def test_astar__matches_time_expanded_bfs(case):
    grid, start, goal, rows = case
    inst = Instance(grid, np.array([start]), np.array([goal]))
    result = SpaceTimeAStar(inst).plan(0, np.array(rows, dtype=np.int64).reshape(-1, 5))
    expected = reference_cost(grid, start, goal, rows)
    if expected is None:
        assert result.status == "no_path"
    else:
        assert result.status == "found", (expected, rows)
        assert len(result.path) - 1 == expected
        check_path(grid, result.path, start, goal, rows)
    assert result.expanded <= result.generated


def _corridor() -> GridMap:
    return GridMap.from_ascii("""
        .......
        @@@.@@@
        @@@.@@@
    """)


def test_astar__unconstrained_cost_is_bfs_distance(warehouse_map, warehouse_even1):
    inst = warehouse_even1.instance(warehouse_map, num_agents=30)
    ll = SpaceTimeAStar(inst)
    for a in range(inst.num_agents):
        res = ll.plan(a, NO_ROWS)
        assert res.status == "found"
        assert len(res.path) - 1 == inst.shortest_path_lengths()[a]


def test_astar__goal_constraint_later_delays_finish():
    grid = _corridor()
    inst = Instance(grid, np.array([grid.cell_id(0, 0)]), np.array([grid.cell_id(0, 3)]))
    goal = grid.cell_id(0, 3)
    ll = SpaceTimeAStar(inst)
    assert len(ll.plan(0, NO_ROWS).path) - 1 == 3
    # the goal is taken at t=9: the agent may pass earlier but finishes at 10 at the soonest
    res = ll.plan(0, np.array([[VERTEX, goal, -1, 9, 9]]))
    assert res.status == "found" and len(res.path) - 1 == 10
    assert res.path[9] != goal and res.path[-1] == goal
    # the goal is taken forever from t=9: no path
    assert ll.plan(0, np.array([[VERTEX, goal, -1, 9, INF_TIME]])).status == "no_path"


def test_astar__length_max_and_positive_constraints():
    grid = _corridor()
    start, goal = grid.cell_id(0, 0), grid.cell_id(2, 3)
    inst = Instance(grid, np.array([start]), np.array([goal]))
    ll = SpaceTimeAStar(inst)
    assert len(ll.plan(0, NO_ROWS).path) - 1 == 5
    assert ll.plan(0, np.array([[LENGTH_MAX, goal, -1, 4, 4]])).status == "no_path"
    assert len(ll.plan(0, np.array([[LENGTH_MAX, goal, -1, 5, 5]])).path) - 1 == 5
    # must be at the corridor's far end at t=6: detour of 6 steps out and back
    far = grid.cell_id(0, 6)
    res = ll.plan(0, np.array([[POSITIVE, far, -1, 6, 6]]))
    assert res.status == "found" and res.path[6] == far and len(res.path) - 1 == 11
    # positive and length caps that cannot both hold
    rows = np.array([[POSITIVE, far, -1, 6, 6], [LENGTH_MAX, goal, -1, 10, 10]])
    assert ll.plan(0, rows).status == "no_path"


def test_astar__edge_constraint_forces_wait():
    grid = GridMap.from_ascii("...")
    inst = Instance(grid, np.array([0]), np.array([2]))
    res = SpaceTimeAStar(inst).plan(0, np.array([[EDGE, 0, 1, 1, 1]]))
    assert res.path.tolist() == [0, 0, 1, 2]


def test_astar__start_constrained_at_time_zero_has_no_path():
    grid = GridMap.from_ascii("...")
    inst = Instance(grid, np.array([0]), np.array([2]))
    assert SpaceTimeAStar(inst).plan(0, np.array([[VERTEX, 0, -1, 0, 0]])).status == "no_path"


def test_astar__start_on_goal_costs_zero_unless_goal_taken_later():
    grid = GridMap.from_ascii("...")
    inst = Instance(grid, np.array([1]), np.array([1]))
    ll = SpaceTimeAStar(inst)
    assert ll.plan(0, NO_ROWS).path.tolist() == [1]
    res = ll.plan(0, np.array([[VERTEX, 1, -1, 2, 2]]))
    assert len(res.path) - 1 == 3 and res.path[2] != 1


def test_astar__conflict_avoidance_picks_collision_free_equal_cost_path():
    grid = GridMap.from_ascii("""
        .....
        .....
        .....
    """)
    # another agent walks along the middle row; ours goes from (0, 2) to (2, 2)
    other = np.array([grid.cell_id(1, c) for c in range(5)], dtype=np.int32)
    start, goal = grid.cell_id(0, 2), grid.cell_id(2, 2)
    inst = Instance(grid, np.array([start, other[0]]), np.array([goal, other[-1]]))
    table = OccupancyTable.from_paths([None, other], grid.num_cells)
    ll = SpaceTimeAStar(inst)
    for _ in range(2):
        res = ll.plan(0, NO_ROWS, table)
        assert len(res.path) - 1 == 2
        padded = [int(res.path[min(t, 2)]) for t in range(5)]
        assert all(padded[t] != other[t] for t in range(5)), padded
        # passing the middle row at t=1 is only possible away from the other agent's cell
        assert res.path[1] != other[1]


def test_astar__small_workspace_grows_and_gives_the_same_answer(warehouse_map, warehouse_even1):
    inst = warehouse_even1.instance(warehouse_map, num_agents=5)
    goal = int(inst.goals[0])
    far = inst.shortest_path_lengths()[0] + 40
    rows = np.array([[VERTEX, goal, -1, far, far]])
    big = SpaceTimeAStar(inst).plan(0, rows)
    small = SpaceTimeAStar(inst, chunk=7)
    small._nodes = small._nodes[:16]
    small._heap = small._heap[:16]
    small._hkeys, small._hvals, small._hstamp = (a[:32] for a in
                                                (small._hkeys, small._hvals, small._hstamp))
    res = small.plan(0, rows)
    assert res.status == big.status == "found"
    assert len(res.path) == len(big.path) == far + 2
    assert small._nodes.shape[0] > 16 and small._hkeys.shape[0] > 32


def test_astar__permanently_cut_off_goal_is_no_path_without_search(warehouse_map,
                                                                     warehouse_even1):
    inst = warehouse_even1.instance(warehouse_map, num_agents=1)
    goal = int(inst.goals[0])
    entrances = [int(c) for c in inst.grid.neighbors[goal, 1:] if c >= 0]
    rows = [[VERTEX, goal, -1, 3000, 3000]] + [[VERTEX, c, -1, 0, INF_TIME] for c in entrances]
    res = SpaceTimeAStar(inst).plan(0, np.array(rows))
    assert res.status == "no_path" and res.expanded == 0
    # closed only from t=1000 on: the agent gets in before
    rows = [[VERTEX, c, -1, 1000, INF_TIME] for c in entrances]
    res = SpaceTimeAStar(inst).plan(0, np.array(rows))
    assert res.status == "found" and len(res.path) - 1 == inst.shortest_path_lengths()[0]


class _ExpiresAfter:
    """A deadline that expires at its ``n``-th look: the test counts checks, not seconds."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.looks = 0

    def expired(self) -> bool:
        self.looks += 1
        return self.looks >= self.n


def test_astar__deadline_is_honoured_inside_one_search(warehouse_map, warehouse_even1):
    """The goal is taken at t = 3 000 000: the only paths wander for that long, a search of
    millions of expansions; the deadline, looked at between chunks of expansions, stops it."""
    inst = warehouse_even1.instance(warehouse_map, num_agents=1)
    goal = int(inst.goals[0])
    rows = [[VERTEX, goal, -1, 3_000_000, 3_000_000]]
    ll = SpaceTimeAStar(inst)
    deadline = _ExpiresAfter(3)
    res = ll.plan(0, np.array(rows), deadline=deadline)
    assert res.status == "timeout" and deadline.looks == 3
    # a look after every chunk (and after every growth of the node pool or hash table)
    assert 0 < res.expanded <= 3 * ll.chunk


def test_index_constraints__earliest_finish_and_horizon():
    rows = np.array([[VERTEX, 5, -1, 3, 7], [VERTEX, 9, -1, 12, 12], [EDGE, 1, 2, 15, 15],
                     [POSITIVE, 4, -1, 20, 20]], dtype=np.int64)
    *_, earliest, length_max, horizon, pos_cell = index_constraints(rows, 5)
    assert earliest == 21 and length_max == INF_TIME and horizon == 22
    assert pos_cell[20] == 4 and (pos_cell[:20] == -1).all()
    *_, earliest, _, _, _ = index_constraints(np.array([[VERTEX, 5, -1, 3, INF_TIME]]), 5)
    assert earliest == INF_TIME


def test_component_labels__removed_cells_split_the_map():
    from mapf_env.core.distance import component_labels

    grid = GridMap.from_ascii("""
        .....
        ..@..
    """)
    removed = np.zeros(grid.num_cells, dtype=bool)
    labels = component_labels(grid.neighbors, removed)
    assert labels[grid.cell_id(1, 2)] == -1 and len(set(labels.tolist()) - {-1}) == 1
    removed[grid.cell_id(0, 2)] = True  # the only link between the two halves
    labels = component_labels(grid.neighbors, removed)
    assert labels[grid.cell_id(0, 0)] != labels[grid.cell_id(1, 4)]
    assert labels[grid.cell_id(0, 0)] == labels[grid.cell_id(1, 1)] >= 0


def test_earliest_arrivals__stopping_early_keeps_exact_targets_and_lower_bounds(warehouse_map):
    from mapf_env.planners.astar import earliest_arrivals

    start = int(warehouse_map.free_cells()[0])
    rows = np.array([[VERTEX, int(warehouse_map.free_cells()[5]), -1, 0, 7]], dtype=np.int64)
    index = index_constraints(rows, -1)[:3]
    full = earliest_arrivals(warehouse_map.neighbors, start, rows, *index, INF_TIME - 1,
                             np.zeros(0, dtype=np.int64))
    targets = np.array(warehouse_map.free_cells()[[5, 40]], dtype=np.int64)
    part = earliest_arrivals(warehouse_map.neighbors, start, rows, *index, INF_TIME - 1, targets)
    assert np.array_equal(part[targets], full[targets])
    assert np.all(part <= full) and np.any(part < full)  # stopped early, bounds stay below
