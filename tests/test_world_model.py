"""GridMap, Instance and the BFS tables: golden values on hand-made maps, a reference BFS, pickling."""

from __future__ import annotations

import pickle
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import InstanceError, MapFormatError
from mapf_env.types import MOVES, UNREACHABLE, Action

# .@.      ids 0 1 2
# ...          3 4 5
# ..@          6 7 8
WALLED = GridMap.from_ascii(".@.\n...\n..@", name="walled")
U = int(UNREACHABLE)


def test_neighbor_table_golden():
    #            wait up down left right
    expected = [[0, -1, 3, -1, -1],
                [-1, -1, -1, -1, -1],  # blocked cell: nothing, not even wait
                [2, -1, 5, -1, -1],
                [3, 0, 6, -1, 4],
                [4, -1, 7, 3, 5],
                [5, 2, -1, 4, -1],
                [6, 3, -1, -1, 7],
                [7, 4, -1, 6, -1],
                [-1, -1, -1, -1, -1]]
    assert WALLED.neighbors.dtype == np.int32
    assert WALLED.neighbors.tolist() == expected


def test_action_columns_follow_moves():
    for action in Action:
        d_row, d_col = MOVES[action]
        row, col = WALLED.coord(WALLED.neighbors[4, action])
        assert (row - 1, col - 1) == (d_row, d_col) or WALLED.neighbors[4, action] == -1


def test_distances_golden():
    table = WALLED.distances(0)
    assert table.tolist() == [0, U, 4, 1, 2, 3, 2, 3, U]
    assert WALLED.distances(8).tolist() == [U] * 9  # from a blocked cell nothing is reachable
    assert table.dtype == np.int32
    assert not table.flags.writeable
    assert WALLED.distances(0) is table  # cached


def test_distance_matrix_matches_tables():
    matrix = WALLED.distance_matrix([7, 0, 7])
    assert matrix.shape == (3, 9)
    assert matrix.flags.writeable
    for row, source in zip(matrix, [7, 0, 7], strict=True):
        assert row.tolist() == WALLED.distances(source).tolist()
    matrix[0, 0] = 99  # a fresh array: the cache is untouched
    assert WALLED.distances(7)[0] != 99


def test_ids_and_coordinates():
    assert WALLED.cell_id(2, 1) == 7
    assert WALLED.coord(5) == (1, 2)
    coords = np.array([[0, 0], [2, 1], [1, 2]])
    ids = WALLED.cell_ids(coords)
    assert ids.dtype == np.int32 and ids.tolist() == [0, 7, 5]
    np.testing.assert_array_equal(WALLED.coords(ids), coords)
    assert WALLED.free_cells().tolist() == [0, 2, 3, 4, 5, 6, 7]
    assert WALLED.num_free_cells == 7 and WALLED.num_cells == 9 and WALLED.shape == (3, 3)
    assert WALLED.in_bounds(2, 2) and not WALLED.in_bounds(3, 0) and not WALLED.in_bounds(0, -1)
    assert WALLED.is_passable(0) and not WALLED.is_passable(1)


def test_components():
    split = GridMap.from_ascii("..@..\n..@..\n@@@.@")
    labels = split.components().reshape(3, 5)
    assert labels.tolist() == [[0, 0, -1, 1, 1], [0, 0, -1, 1, 1], [-1, -1, -1, 1, -1]]


def test_terrain_characters():
    grid = GridMap.from_ascii(".GS\n@OT\nW..")
    assert grid.passable.tolist() == [[True, True, True], [False, False, False],
                                      [False, True, True]]
    with pytest.raises(MapFormatError, match="'x' at .row 0, col 1."):
        GridMap.from_ascii(".x.")
    with pytest.raises(MapFormatError, match="equal length"):
        GridMap.from_ascii("..\n...")


def test_from_passable_and_equality():
    grid = GridMap.from_passable(WALLED.passable, name="other", blocked_char="@")
    assert grid == WALLED  # equality ignores the name
    assert grid.name == "other"
    assert grid.to_ascii() == ".@.\n...\n..@"


def test_equality_is_by_terrain():
    same = GridMap.from_ascii(".@.\n...\n..@", name="renamed")
    assert same == WALLED and hash(same) == hash(WALLED)
    trees = GridMap.from_passable(WALLED.passable, blocked_char="T")
    assert trees != WALLED  # same passability, different terrain characters
    np.testing.assert_array_equal(trees.neighbors, WALLED.neighbors)


def test_grid_is_immutable():
    with pytest.raises(AttributeError):
        WALLED.name = "x"
    with pytest.raises(ValueError):
        WALLED.passable[0, 0] = False
    with pytest.raises(ValueError):
        WALLED.neighbors[0, 0] = 1


def test_grid_pickles():
    WALLED.distances(4)
    clone = pickle.loads(pickle.dumps(WALLED))
    assert clone == WALLED and clone.name == "walled"
    np.testing.assert_array_equal(clone.neighbors, WALLED.neighbors)
    assert clone.distances(0).tolist() == WALLED.distances(0).tolist()


def _reference_bfs(passable: np.ndarray, source: tuple[int, int]) -> np.ndarray:
    height, width = passable.shape
    dist = np.full((height, width), U, dtype=np.int64)
    if not passable[source]:
        return dist.reshape(-1)
    dist[source] = 0
    queue = deque([source])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < height and 0 <= cc < width and passable[rr, cc] and dist[rr, cc] == U:
                dist[rr, cc] = dist[r, c] + 1
                queue.append((rr, cc))
    return dist.reshape(-1)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1), st.floats(0.0, 0.6))
def test_bfs_matches_reference(height, width, seed, density):
    rng = np.random.default_rng(seed)
    passable = rng.random((height, width)) >= density
    grid = GridMap.from_passable(passable)
    source = int(rng.integers(grid.num_cells))
    expected = _reference_bfs(passable, divmod(source, width))
    assert grid.distances(source).tolist() == expected.tolist()


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1), st.floats(0.0, 0.6),
       st.sampled_from([None, np.int32, np.uint16, np.int16]))
def test_distance_rows__match_reference_and_refill_only_changed(height, width, seed, density,
                                                               dtype):
    from mapf_env.core.distance import DistanceRows

    rng = np.random.default_rng(seed)
    passable = rng.random((height, width)) >= density
    grid = GridMap.from_passable(passable)
    sources = rng.integers(grid.num_cells, size=3).astype(np.int32)
    rows = DistanceRows(grid.neighbors, 3, sources, dtype=dtype)
    if dtype is None:
        assert rows.table.dtype == np.uint16  # tiny grids take the compact type
    if rows.table.dtype == np.int32:
        assert rows.unreachable == UNREACHABLE
    for k in range(3):
        expected = _reference_bfs(passable, divmod(int(sources[k]), width))
        assert rows.lookup(np.full(grid.num_cells, k), np.arange(grid.num_cells)).tolist() == (
            expected.tolist())
    assert np.array_equal(rows.as_int32(), grid.distance_matrix(sources))
    # same source again: nothing refilled; a new source for slot 1 only: only position 1
    assert rows.assign(sources[[1]], rows=[1]).tolist() == []
    new_source = (int(sources[1]) + 1) % grid.num_cells
    refilled = rows.assign(np.array([sources[0], new_source]), rows=[0, 1]).tolist()
    assert refilled == ([1] if new_source != sources[1] else [])
    assert np.array_equal(rows.as_int32()[1], grid.distances(new_source))


def test_distance_rows__type_follows_the_grid_size():
    from mapf_env.core.distance import DistanceRows, compact_distance_dtype

    assert compact_distance_dtype(65535) == np.uint16
    assert compact_distance_dtype(65536) == np.int32
    small = GridMap.from_passable(np.ones((3, 3), dtype=bool))
    assert DistanceRows(small.neighbors, 1, [4], dtype=np.int8).unreachable == 127
    big = GridMap.from_passable(np.ones((12, 12), dtype=bool))  # 144 cells: too many for int8
    for dtype in (np.int8, np.float32):
        with pytest.raises(ValueError, match="holds"):
            DistanceRows(big.neighbors, 1, dtype=dtype)


def test_instance__compact_rows_equal_heuristics():
    inst = Instance(WALLED, np.array([0, 7]), np.array([2, 3]), name="two")
    fresh = Instance(WALLED, np.array([0, 7]), np.array([2, 3]), name="two")
    lengths = fresh.shortest_path_lengths()  # from the compact rows (no int32 matrix yet)
    assert not fresh._heuristics
    assert np.array_equal(inst.goal_distances().as_int32(), inst.heuristics())
    assert np.array_equal(lengths, inst.shortest_path_lengths())
    assert not inst.goal_distances().table.flags.writeable


# ---------------------------------------------------------------------------------------------
# Instance
# ---------------------------------------------------------------------------------------------
def test_instance_golden():
    inst = Instance(WALLED, np.array([0, 7]), np.array([2, 3]), name="two")
    assert inst.num_agents == 2
    assert inst.starts.dtype == np.int32 and inst.goals.dtype == np.int32
    assert inst.shortest_path_lengths().tolist() == [4, 2]
    assert inst.heuristics().shape == (2, 9)
    assert inst.heuristics()[0].tolist() == WALLED.distances(2).tolist()
    assert inst.start_coords().tolist() == [[0, 0], [2, 1]]
    assert inst.goal_coords().tolist() == [[0, 2], [1, 0]]
    sub = inst.subset([1])
    assert sub.starts.tolist() == [7] and sub.goals.tolist() == [3]


def test_instance_allows_start_on_goal_and_shared_start_goal():
    inst = Instance(WALLED, [4, 0], [4, 3])
    assert inst.shortest_path_lengths().tolist() == [0, 1]
    swap = Instance(WALLED, [0, 3], [3, 0])  # agent 0's goal is agent 1's start and vice versa
    assert swap.num_agents == 2


@pytest.mark.parametrize(
    ("starts", "goals", "fragment"),
    [
        pytest.param([0, 9], [2, 3], "agent 1's start inside the 3x3 map, found cell id 9",
                     id="start-out-of-bounds"),
        pytest.param([0], [-1], "agent 0's goal inside", id="goal-negative"),
        pytest.param([1], [0], "agent 0's start on a passable cell", id="start-blocked"),
        pytest.param([0, 3], [2, 8], "agent 1's goal on a passable cell", id="goal-blocked"),
        pytest.param([0, 2, 0], [3, 4, 5], "distinct starts, found agents 0 and 2", id="dup-start"),
        pytest.param([0, 2], [5, 5], "distinct goals, found agents 0 and 1", id="dup-goal"),
        pytest.param([0, 2], [3], "as many goals as starts", id="length-mismatch"),
        pytest.param(np.array([0.0]), np.array([3.0]), "integer cell ids", id="float-ids"),
        pytest.param(np.array([[0]]), np.array([[3]]), "1-D array", id="two-dimensional"),
    ],
)
def test_instance_validation_errors(starts, goals, fragment):
    with pytest.raises(InstanceError) as info:
        Instance(WALLED, starts, goals)
    assert fragment in str(info.value)


def test_instance_unreachable_goal():
    split = GridMap.from_ascii(".@.\n.@.")
    Instance(split, [0], [3])
    with pytest.raises(InstanceError, match=r"agent 1's goal \(0, 2\) to be reachable from its "
                                            r"start \(1, 0\)"):
        Instance(split, [0, 3], [3, 2])


def test_instance_is_immutable_and_pickles():
    inst = Instance(WALLED, [0, 7], [2, 3], name="two")
    with pytest.raises(ValueError):
        inst.starts[0] = 4
    inst.heuristics()
    clone = pickle.loads(pickle.dumps(inst))
    assert clone.name == "two" and clone.grid == WALLED
    np.testing.assert_array_equal(clone.starts, inst.starts)
    np.testing.assert_array_equal(clone.goals, inst.goals)
    np.testing.assert_array_equal(clone.heuristics(), inst.heuristics())


def test_grid__distance_cache_is_bounded_lru(monkeypatch):
    from mapf_env.core.grid import GridMap

    grid = GridMap.from_passable(np.ones((4, 4), dtype=bool), name="open-4-4")
    table_bytes = grid.num_cells * 4
    monkeypatch.setattr(GridMap, "distance_cache_bytes", 3 * table_bytes)
    first = grid.distances(0)
    for cell in (1, 2, 3, 4, 5):
        grid.distances(cell)
    assert grid.num_cached_distance_tables == 3
    # evicted tables are recomputed identically; the matrix path obeys the bound too
    assert np.array_equal(grid.distances(0), first)
    matrix = grid.distance_matrix([6, 7, 8, 9, 0])
    assert grid.num_cached_distance_tables == 3
    assert np.array_equal(matrix[4], first)
    assert matrix[0, 6] == 0 and matrix[1, 7] == 0


def test_buckets__format_is_the_inverse_of_parse():
    from mapf_env.core import format_buckets, parse_buckets

    assert format_buckets([5, 0, 2, 1]) == "0-2,5"
    assert parse_buckets(format_buckets([0, 1, 2, 5, 7, 8])) == [0, 1, 2, 5, 7, 8]


def test_instance__trusted_equals_validated_without_checking():
    from mapf_env.core.grid import GridMap
    from mapf_env.core.instance import Instance

    grid = GridMap.from_ascii("...\n.@.\n...")
    checked = Instance(grid, np.array([0, 2]), np.array([8, 6]), name="x")
    trusted = Instance.trusted(grid, [0, 2], [8, 6], name="x")
    assert np.array_equal(trusted.starts, checked.starts) and trusted.starts.dtype == np.int32
    assert np.array_equal(trusted.heuristics(), checked.heuristics())
    assert not trusted.goals.flags.writeable and trusted.name == "x"
    source = np.array([0, 2])
    copy_made = Instance.trusted(grid, source, [8, 6])
    source[0] = 5  # the instance keeps its own copy
    assert copy_made.starts[0] == 0
