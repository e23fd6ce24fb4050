"""GoalRows: distance rows shared by goal, cached after release, filled within a budget.

Checked against a naive BFS on hand-made and generated maps, over sequences of goal updates."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapf_env.core.distance import GoalRows
from mapf_env.core.grid import GridMap
from mapf_env.types import UNREACHABLE


def _naive_bfs(passable: np.ndarray, source: int) -> list[int]:
    height, width = passable.shape
    dist = [int(UNREACHABLE)] * (height * width)
    if not passable.reshape(-1)[source]:
        return dist
    dist[source] = 0
    queue = deque([source])
    while queue:
        cell = queue.popleft()
        r, c = divmod(cell, width)
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            nxt = rr * width + cc
            if 0 <= rr < height and 0 <= cc < width and passable[rr, cc] \
                    and dist[nxt] == UNREACHABLE:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return dist


def _check(rows: GoalRows, passable: np.ndarray, agents: np.ndarray, goals: np.ndarray,
           slots: np.ndarray) -> None:
    """Every agent with a slot reads its goal's exact distances; refs count the readers."""
    cells = np.arange(passable.size)
    for agent, goal, slot in zip(agents.tolist(), goals.tolist(), slots.tolist(), strict=True):
        assert slot == rows.agent_row[agent]
        if slot < 0:
            continue
        assert rows.sources[slot] == goal
        assert rows.lookup(np.full(cells.size, slot), cells).tolist() == _naive_bfs(passable, goal)
    live = rows.agent_row[rows.agent_row >= 0]
    assert np.array_equal(np.bincount(live, minlength=rows.num_rows), rows.refs)
    held = rows.sources[rows.sources >= 0]
    assert np.unique(held).size == held.size   # one slot per goal
    assert (rows.table[rows.zero_row] == 0).all()


# a hand-made map: a wall splits it, cell 0 is cut off from the rest
HAND = np.array([[1, 0, 1, 1],
                 [0, 1, 1, 0],
                 [1, 1, 0, 1],
                 [1, 1, 1, 1]], dtype=bool)


def test_hand_made__shared_cached_and_budgeted():
    grid = GridMap.from_passable(HAND)
    rows = GoalRows(grid.neighbors, 4)
    agents = np.arange(4)
    goals = np.array([5, 5, 15, 0])
    slots, got = rows.update(agents, goals)
    assert rows.filled == 3 and slots[0] == slots[1] and got.tolist() == [0, 1, 2, 3]
    _check(rows, HAND, agents, goals, slots)
    assert rows.lookup([slots[3]], [5]).tolist() == [UNREACHABLE]   # other component
    # agents 0 and 1 leave goal 5; agent 2 takes it back from the cache: no BFS
    goals = np.array([6, 7, 5, 0])
    slots, got = rows.update(agents, goals, max_fills=1)
    assert rows.filled == 1 and got.tolist() == [0, 2]
    assert slots[1] == -1          # over the budget: no row yet
    _check(rows, HAND, agents, goals, slots)
    slots, got = rows.update(agents, goals, max_fills=1)
    assert rows.filled == 1 and got.tolist() == [1] and slots[1] >= 0
    _check(rows, HAND, agents, goals, slots)
    # unchanged goals: nothing filled, nobody new
    slots, got = rows.update(agents, goals)
    assert rows.filled == 0 and got.size == 0
    with pytest.raises(TypeError, match="update"):
        rows.assign(goals)


def test_released_rows_cached_and_recycled_oldest_first():
    grid = GridMap.from_passable(np.ones((3, 3), dtype=bool))
    rows = GoalRows(grid.neighbors, 3)
    rows.update([0, 1, 2], [0, 0, 0])          # one shared slot (0); slots 1, 2 unused
    assert rows.filled == 1 and rows.agent_row.tolist() == [0, 0, 0]
    rows.update([2], [1])                      # the oldest released slot: 1
    rows.update([0, 1], [1, 1])                # slot 0 released, goal 0 stays cached
    assert rows.filled == 0 and rows.agent_row.tolist() == [1, 1, 1]
    rows.update([2], [0])                      # cache hit: no BFS
    assert rows.filled == 0 and rows.agent_row[2] == 0
    rows.update([0], [4])                      # recycles slot 2 (never used), not slot 0
    assert rows.filled == 1 and rows.agent_row[0] == 2 and rows.sources[0] == 0


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 8), st.integers(1, 8), st.integers(0, 2**32 - 1), st.floats(0.0, 0.5),
       st.integers(1, 6), st.sampled_from([None, 1, 2]))
def test_updates_match_naive_bfs(height, width, seed, density, num_agents, budget):
    rng = np.random.default_rng(seed)
    passable = rng.random((height, width)) >= density
    grid = GridMap.from_passable(passable)
    rows = GoalRows(grid.neighbors, num_agents, dtype=rng.choice([np.uint16, np.int32]))
    goals = rng.integers(grid.num_cells, size=num_agents)
    for _ in range(6):
        change = rng.random(num_agents) < 0.5
        goals = np.where(change, rng.integers(grid.num_cells, size=num_agents), goals)
        agents = rng.permutation(num_agents)[: rng.integers(1, num_agents + 1)]
        slots, got = rows.update(agents, goals[agents], budget)
        assert budget is None or rows.filled <= budget
        assert np.all(slots[got] >= 0)
        _check(rows, passable, agents, goals[agents], slots)


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1), st.floats(0.0, 0.6),
       st.integers(1, 3))
def test_threaded_and_table_driven_fills_match_naive_bfs(height, width, seed, density, threads):
    from mapf_env.core import distance
    from mapf_env.core.distance import DistanceRows, grid_move_mask

    rng = np.random.default_rng(seed)
    passable = rng.random((height, width)) >= density
    grid = GridMap.from_passable(passable)
    assert grid_move_mask(grid.neighbors) is not None    # the package's grids: the grid kernel
    sources = rng.integers(grid.num_cells, size=distance.THREAD_MIN_ROWS + 5).astype(np.int32)
    expected = [_naive_bfs(passable, int(s)) for s in sources]
    real = distance.fill_threads
    try:
        distance.fill_threads = lambda: threads        # type: ignore[assignment]
        rows = DistanceRows(grid.neighbors, sources.size, sources, dtype=np.int32)
    finally:
        distance.fill_threads = real                   # type: ignore[assignment]
    assert rows.table.tolist() == expected
    table_driven = DistanceRows(grid.neighbors, sources.size, dtype=np.int32)
    table_driven._grid = None                          # as for a table without the grid layout
    table_driven.assign(sources)
    assert table_driven.table.tolist() == expected


def test_move_mask_rejects_other_layouts():
    from mapf_env.core.distance import grid_move_mask

    grid = GridMap.from_passable(HAND)
    moves, width = grid_move_mask(grid.neighbors)   # type: ignore[misc]
    assert width == 4 and moves[0] == 16 and moves[5] == 16 | 2 | 8   # (1,1): down, right
    wrapped = grid.neighbors.copy()
    wrapped[15, 4] = 12                              # (3,3) -> right wraps round to (3,0)
    assert grid_move_mask(wrapped) is None
