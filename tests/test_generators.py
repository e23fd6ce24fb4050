"""Map generators, octile distances and scenario generation."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from conftest import data_file
from hypothesis import given, settings
from hypothesis import strategies as st

from mapf_env.core.grid import GridMap
from mapf_env.errors import InstanceError, MapFormatError, ScenarioError
from mapf_env.maps import (
    WarehouseSpec,
    builtin_map,
    empty,
    load_map,
    load_scenario,
    octile_distances,
    octile_lengths,
    random_map,
    warehouse,
    write_scenario,
)
from mapf_env.maps.resolve import resolve_map
from mapf_env.maps.scenarios import generate, largest_component_cells

WAREHOUSES = ["10-20-10-2-1", "10-20-10-2-2", "20-40-10-2-1", "20-40-10-2-2"]


# ---------------------------------------------------------------------------------------------
# warehouse
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("spec", WAREHOUSES)
def test_warehouse_reproduces_movingai_map(spec: str):
    expected = load_map(data_file("maps", f"warehouse-{spec}.map"))
    grid = warehouse(spec)
    assert grid.name == expected.name == f"warehouse-{spec}"
    assert grid.shape == expected.shape
    np.testing.assert_array_equal(grid.terrain, expected.terrain)  # characters, cell for cell


def test_warehouse_small_golden():
    """2 shelves of 3x1 per row, 2 rows, aisle 1, side 1 (C*L//4 = 1)."""
    expected = "\n".join([
        "TTTTTTTTTTT",
        "T.........T",
        "T.TTT.TTT.T",
        "T.........T",
        "T.TTT.TTT.T",
        "T.........T",
        "TTTTTTTTTTT",
    ])
    assert warehouse("2-2-3-1-1").to_ascii() == expected


def test_warehouse_geometry_formula():
    spec = WarehouseSpec.parse("3-4-5-2-2")
    assert spec.side_width == 3 * 5 // 4
    assert spec.shape == (2 + 2 * 2 + 4 * 2 + 3 * 2, 2 + 2 * 3 + 3 * 5 + 2 * 2)
    grid = warehouse(spec)
    assert grid.shape == spec.shape
    assert int((grid.terrain == ord("T")).sum()) == 3 * 4 * 5 * 2 + 2 * sum(spec.shape) - 4
    # shelf (1, 2): rows 1 + A + 1 * (D + A) .., cols 1 + side + 2 * (L + A) ..
    top, left = 1 + 2 + 1 * (2 + 2), 1 + 3 + 2 * (5 + 2)
    assert np.all(grid.terrain[top:top + 2, left:left + 5] == ord("T"))
    assert not np.any(grid.passable[top:top + 2, left:left + 5])
    assert np.all(grid.passable[[top - 2, top - 1, top + 2, top + 3], left])  # aisles of width 2
    assert np.all(grid.passable[top, [left - 2, left - 1, left + 5, left + 6]])


def test_warehouse_side_override():
    grid = warehouse("2-2-3-1-1", side=0)
    assert grid.name == "warehouse-2-2-3-1-1-side0"
    assert grid.to_ascii().splitlines()[2] == "TTTT.TTTT"
    assert warehouse("10-20-10-2-1", side=25).name == "warehouse-10-20-10-2-1"


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 5), st.integers(1, 5), st.integers(1, 6), st.integers(1, 3),
       st.integers(1, 3), st.one_of(st.none(), st.integers(0, 4)))
def test_warehouse_free_cells_form_one_component(c, r, length, depth, aisle, side):
    if side == 0 and c == 1:
        side = None  # rejected, tested below
    grid = warehouse((c, r, length, depth, aisle), side=side)
    assert grid.components().max() == 0
    shelves = c * r * length * depth
    wall = 2 * (grid.height + grid.width) - 4
    assert grid.num_cells - grid.num_free_cells == shelves + wall


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ("10-20-10-2", "five positive integers"),
        ("10-20-10-2-1-3", "five positive integers"),
        ("10-20-x-2-1", "five positive integers"),
        ("10--20-10-2-1", "five positive integers"),
        ("0-20-10-2-1", "shelf_columns >= 1, found 0"),
        ("10-20-10-0-1", "shelf_depth >= 1, found 0"),
        ("10-20-10-2-0", "aisle >= 1, found 0"),
        ((1, 2, 3), "five warehouse parameters"),
        ((1, 2, 3, 4, -5), "aisle >= 1, found -5"),
        ((1, 2, 3.5, 4, 5), "integer warehouse shelf_length"),
        ((True, 2, 3, 4, 5), "integer warehouse shelf_columns"),
        ("100000-100000-10-2-1", "at most"),
    ],
)
def test_warehouse_bad_specs(spec, fragment):
    with pytest.raises(MapFormatError) as info:
        warehouse(spec)
    assert fragment in str(info.value)
    assert "expected" in str(info.value)


def test_warehouse_bad_side():
    with pytest.raises(MapFormatError, match="side >= 0, found -1"):
        warehouse("2-2-3-1-1", side=-1)
    with pytest.raises(MapFormatError, match="single shelf column"):
        warehouse("1-2-3-1-1", side=0)
    assert warehouse("1-1-1-1-1").to_ascii() == "TTTTT\nT...T\nT.T.T\nT...T\nTTTTT"


# ---------------------------------------------------------------------------------------------
# empty, random_map, built-in names
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["empty-8-8", "empty-16-16", "empty-32-32"])
def test_empty_reproduces_movingai_map(name: str):
    assert builtin_map(name) == load_map(data_file("maps", f"{name}.map"))


def test_empty_shape_and_errors():
    grid = empty(3, 5)
    assert grid.shape == (3, 5) and grid.num_free_cells == 15 and grid.name == "empty-3-5"
    for bad in (0, -1, 2.0, True):
        with pytest.raises(MapFormatError, match="positive integer map height"):
            empty(bad, 4)


@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.3, 0.4, 0.55, 0.8])
def test_random_map_one_component_exact_count(fraction: float):
    grid = random_map(17, 23, fraction, seed=5)
    assert grid.shape == (17, 23)
    assert grid.num_cells - grid.num_free_cells == round(fraction * 17 * 23)
    assert grid.components().max() == 0
    assert set(np.unique(grid.terrain).tolist()) <= {ord("."), ord("@")}


def test_random_map_is_deterministic_per_seed():
    a = random_map(12, 12, 0.25, seed=3)
    assert a == random_map(12, 12, 0.25, seed=3)
    assert a != random_map(12, 12, 0.25, seed=4)
    assert a.name == "random-12-12-25-s3"


def test_random_map_errors():
    with pytest.raises(MapFormatError, match=r"\[0, 1\)"):
        random_map(4, 4, 1.0, seed=0)
    with pytest.raises(MapFormatError, match=r"\[0, 1\)"):
        random_map(4, 4, -0.1, seed=0)
    with pytest.raises(MapFormatError, match="at least one free cell"):
        random_map(1, 2, 0.99, seed=0)


def test_builtin_names():
    assert builtin_map("warehouse-10-20-10-2-1.map") == warehouse("10-20-10-2-1")
    assert builtin_map("empty-4-6").shape == (4, 6)
    assert builtin_map("den520d") is None
    assert builtin_map("warehouse-10-20") is None
    with pytest.raises(MapFormatError, match="shelf_columns >= 1"):
        builtin_map("warehouse-0-20-10-2-1")


def test_builtin_name_resolves_without_files(monkeypatch, tmp_path):
    monkeypatch.setenv("MAPF_ENV_DATA", str(tmp_path))  # an empty data folder
    assert resolve_map("warehouse-2-2-3-1-1") == warehouse("2-2-3-1-1")
    assert resolve_map("empty-5-5").num_free_cells == 25
    with pytest.raises(MapFormatError, match="built-in map name"):
        resolve_map("den520d")


# ---------------------------------------------------------------------------------------------
# octile distances
# ---------------------------------------------------------------------------------------------
def _reference_octile(passable: np.ndarray, source: tuple[int, int]) -> np.ndarray:
    """Plain Dijkstra on the 8-connected grid without corner cutting."""
    height, width = passable.shape
    dist = np.full((height, width), np.inf)
    if not passable[source]:
        return dist.reshape(-1)
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < height and 0 <= cc < width):
                    continue
                if not passable[rr, cc] or (dr and dc and not (passable[rr, c] and passable[r, cc])):
                    continue
                nd = d + (math.sqrt(2) if dr and dc else 1.0)
                if nd < dist[rr, cc]:
                    dist[rr, cc] = nd
                    heapq.heappush(heap, (nd, (rr, cc)))
    return dist.reshape(-1)


def test_octile_golden_no_corner_cutting():
    grid = GridMap.from_ascii("..\n@.")
    # (0,0) -> (1,1): the diagonal would cut the corner of (1,0), so two straight moves
    assert octile_distances(grid, 0).tolist() == [0.0, 1.0, np.inf, 2.0]
    open_grid = empty(2, 2)
    assert octile_distances(open_grid, 0)[3] == pytest.approx(math.sqrt(2))
    assert octile_lengths(open_grid, [0, 3, 1], [3, 3, 2]).tolist() == pytest.approx(
        [math.sqrt(2), 0.0, math.sqrt(2)])
    split = GridMap.from_ascii(".@.")
    assert octile_lengths(split, [0], [2]).tolist() == [np.inf]
    with pytest.raises(InstanceError, match=r"cell id in \[0, 3\), found 3"):
        octile_distances(split, 3)
    with pytest.raises(InstanceError, match="as many goals as starts"):
        octile_lengths(split, [0, 2], [2])
    with pytest.raises(InstanceError, match=r"goals as cell ids in \[0, 3\), found -1..2"):
        octile_lengths(split, [0, 2], [2, -1])


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 10), st.integers(1, 10), st.integers(0, 2**32 - 1), st.floats(0.0, 0.5))
def test_octile_kernels_match_reference(height, width, seed, density):
    rng = np.random.default_rng(seed)
    passable = rng.random((height, width)) >= density
    grid = GridMap.from_passable(passable)
    source = int(rng.integers(grid.num_cells))
    expected = _reference_octile(passable, divmod(source, width))
    np.testing.assert_allclose(octile_distances(grid, source), expected, rtol=0, atol=1e-9)
    free = grid.free_cells()
    if free.size and passable.reshape(-1)[source]:
        np.testing.assert_allclose(octile_lengths(grid, np.full(free.size, source), free),
                                   expected[free], rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "scen",
    ["scen-even/warehouse-10-20-10-2-1-even-1.scen", "scen-random/random-32-32-20-random-1.scen",
     "scen-even/maze-32-32-2-even-1.scen", "scen-random/room-32-32-4-random-2.scen"],
)
def test_octile_matches_column_9(scen: str):
    scenario = load_scenario(data_file(*scen.split("/")))
    grid = load_map(data_file("maps", scenario.map_name))
    lengths = octile_lengths(grid, grid.cell_ids(scenario.starts), grid.cell_ids(scenario.goals))
    np.testing.assert_allclose(lengths, scenario.optimal_lengths, rtol=0, atol=1e-6)
    assert np.all(np.floor(lengths / 4) == scenario.buckets)


def test_octile_rejects_bad_ids():
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        octile_lengths(empty(2, 2), [0], [4])
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        octile_distances(empty(2, 2), -1)


# ---------------------------------------------------------------------------------------------
# scenario generation
# ---------------------------------------------------------------------------------------------
def _check_scenario(scenario, grid: GridMap, num_agents: int):
    assert scenario.num_agents == num_agents
    assert scenario.map_name == grid.name + ".map"
    assert (scenario.width, scenario.height) == (grid.width, grid.height)
    starts, goals = grid.cell_ids(scenario.starts), grid.cell_ids(scenario.goals)
    assert len(set(starts.tolist())) == num_agents and len(set(goals.tolist())) == num_agents
    component = set(largest_component_cells(grid).tolist())
    assert set(starts.tolist()) <= component and set(goals.tolist()) <= component
    exact = octile_lengths(grid, starts, goals)
    np.testing.assert_allclose(scenario.optimal_lengths, exact, rtol=0, atol=5e-9)
    np.testing.assert_array_equal(scenario.buckets, np.floor(exact / 4))
    return scenario.instance(grid)  # every goal reachable, all distinct


@pytest.mark.parametrize("kind", ["random", "even"])
def test_generate_valid_and_deterministic(kind: str):
    grid = warehouse("3-3-4-2-1")
    a = generate(grid, 40, kind=kind, seed=7)
    _check_scenario(a, grid, 40)
    b = generate(grid, 40, kind=kind, seed=7)
    for attr in ("buckets", "starts", "goals", "optimal_lengths"):
        np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    c = generate(grid, 40, kind=kind, seed=8)
    assert not np.array_equal(a.starts, c.starts)
    assert a.name == f"{grid.name}-{kind}-s7"


def test_generate_even_buckets_hold_ten():
    grid = warehouse("10-20-10-2-1")
    scenario = generate(grid, 300, kind="even", seed=0)
    _check_scenario(scenario, grid, 300)
    counts = np.bincount(scenario.buckets)
    assert counts.max() == 10
    assert counts.sum() == 300
    assert not np.all(np.diff(scenario.buckets) >= 0)  # acceptance order, not sorted by bucket
    prefix = generate(grid, 40, kind="even", seed=0)
    assert np.bincount(prefix.buckets).max() <= 10


def test_generate_random_uses_largest_component():
    grid = GridMap.from_ascii("...@.\n...@.\n...@.", name="two-rooms")
    scenario = generate(grid, 9, kind="random", seed=1)
    _check_scenario(scenario, grid, 9)
    assert set(scenario.starts[:, 1].tolist()) <= {0, 1, 2}
    with pytest.raises(ScenarioError, match="at most 9 agents"):
        generate(grid, 10, kind="random", seed=1)


def test_generate_even_capacity_exhausted():
    # empty 4x4: bucket 0 holds lengths < 4; bucket 1 only the 4 corner-to-opposite-corner
    # pairs, which need their corners unused by bucket 0, so at most 14 agents fit
    with pytest.raises(ScenarioError, match="found only 1[0-4] after 20000"):
        generate(empty(4, 4), 15, kind="even", seed=0, max_attempts=20_000)


def test_generate_rejects_bad_arguments():
    grid = empty(3, 3)
    with pytest.raises(ScenarioError, match="kind in"):
        generate(grid, 2, kind="uniform")
    with pytest.raises(ScenarioError, match="num_agents >= 1"):
        generate(grid, 0)
    with pytest.raises(ScenarioError, match="integer num_agents"):
        generate(grid, 2.5)
    with pytest.raises(ScenarioError, match="no free cell|free cells, found none"):
        generate(GridMap.from_ascii("@@"), 1)


def test_generated_scenario_writes_and_reads_back(tmp_path):
    grid = warehouse("10-20-10-2-1")
    scenario = generate(grid, 25, kind="even", seed=11)
    path = write_scenario(scenario, tmp_path / "gen.scen")
    lines = path.read_text().splitlines()
    assert lines[0] == "version 1"
    fields = lines[1].split("\t")
    assert fields[1] == "warehouse-10-20-10-2-1.map" and fields[2:4] == ["161", "63"]
    assert len(fields[8].split(".")[1]) == 8  # %.8f
    back = load_scenario(path)
    for attr in ("buckets", "starts", "goals", "optimal_lengths"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(scenario, attr))
    assert write_scenario(back, tmp_path / "again.scen").read_bytes() == path.read_bytes()
    # the written scenario fits the MovingAI file of the same map
    back.instance(load_map(data_file("maps", "warehouse-10-20-10-2-1.map")))


def test_generate_accepts_a_generator_and_none():
    grid = empty(5, 5)
    a = generate(grid, 5, seed=np.random.default_rng(3))
    b = generate(grid, 5, seed=np.random.default_rng(3))
    np.testing.assert_array_equal(a.starts, b.starts)
    assert a.name == "empty-5-5-random"
    assert generate(grid, 5).num_agents == 5
