"""MovingAI .map/.scen I/O: byte-exact round trips, strict errors naming file and line, selection."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, data_file

from mapf_env.errors import (
    InstanceError,
    MapfEnvError,
    MapFormatError,
    MapMismatchWarning,
    MapNotFoundError,
    ScenarioError,
    ScenarioNotFoundError,
)
from mapf_env.maps import (
    format_map,
    format_scenario,
    load_map,
    load_scenario,
    movingai,
    write_map,
    write_scenario,
)

MAP_FILES = sorted(DATA.glob("maps/*.map")) if DATA.is_dir() else []
SCEN_FILES = sorted(DATA.glob("scen-*/*.scen")) if DATA.is_dir() else []


def _ids(paths: list[Path]) -> list[str]:
    return [p.name for p in paths]


# ---------------------------------------------------------------------------------------------
# round trips over every shipped file
# ---------------------------------------------------------------------------------------------
def test_every_shipped_file_is_covered():
    if not DATA.is_dir():
        pytest.skip(f"MovingAI data folder {DATA} not found")
    assert len(MAP_FILES) == 11
    assert len(SCEN_FILES) == 70


@pytest.mark.parametrize("path", MAP_FILES, ids=_ids(MAP_FILES))
def test_map_round_trips_byte_for_byte(path: Path, tmp_path: Path):
    grid = load_map(path)
    assert grid.name == path.stem
    written = write_map(grid, tmp_path / path.name)
    assert written.read_bytes() == path.read_bytes()


@pytest.mark.parametrize("path", SCEN_FILES, ids=_ids(SCEN_FILES))
def test_scenario_round_trips_byte_for_byte(path: Path, tmp_path: Path):
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert scenario.has_version_header
    written = write_scenario(scenario, tmp_path / path.name)
    assert written.read_bytes() == path.read_bytes()


def test_terrain_characters_of_the_benchmark():
    """Warehouse maps block with T; random-32-32-20 mixes 204 @ with a single T."""
    warehouse = load_map(data_file("maps", "warehouse-10-20-10-2-1.map"))
    assert warehouse.shape == (63, 161)
    assert warehouse.num_free_cells == 5699
    assert set(warehouse.terrain.reshape(-1).tobytes().decode()) == {".", "T"}
    mixed = load_map(data_file("maps", "random-32-32-20.map"))
    counts = {chr(c): int(n) for c, n in zip(*np.unique(mixed.terrain, return_counts=True), strict=True)}
    assert counts == {".": 819, "@": 204, "T": 1}
    assert mixed.num_free_cells == 819


def test_scenario_coordinates_are_swapped_to_row_col(warehouse_even1):
    # first row of the file: start (x=69, y=39), goal (x=139, y=11)
    assert tuple(warehouse_even1.starts[0]) == (39, 69)
    assert tuple(warehouse_even1.goals[0]) == (11, 139)
    assert warehouse_even1.buckets[0] == 23
    assert warehouse_even1.optimal_lengths[0] == pytest.approx(95.65685425)
    assert (warehouse_even1.map_name, warehouse_even1.width, warehouse_even1.height) == (
        "warehouse-10-20-10-2-1.map", 161, 63)


# ---------------------------------------------------------------------------------------------
# helpers for small bad files
# ---------------------------------------------------------------------------------------------
GOOD_MAP = "type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n"


def _write(tmp_path: Path, name: str, text: str, newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode("ascii"))
    return path


def _row(bucket, sx, sy, gx, gy, length="1.00000000", map_name="tiny.map", w=4, h=3) -> str:
    return f"{bucket}\t{map_name}\t{w}\t{h}\t{sx}\t{sy}\t{gx}\t{gy}\t{length}\n"


def _assert_names(exc: MapfEnvError, path: Path, line: int | None):
    message = str(exc)
    assert str(path) in message
    assert exc.path == str(path)
    if line is not None:
        assert exc.line == line
        assert f"line {line}:" in message


@pytest.fixture
def tiny_map(tmp_path: Path):
    return load_map(_write(tmp_path, "tiny.map", GOOD_MAP))


# ---------------------------------------------------------------------------------------------
# map errors
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        pytest.param("height 3\nwidth 4\nmap\n....\n", 1, "type octile", id="missing-header"),
        pytest.param("type hex\nheight 1\nwidth 4\nmap\n....\n", 1, "'type hex'", id="wrong-type"),
        pytest.param("type octile\nwidth 4\nmap\n....\n", 3, "height", id="missing-height"),
        pytest.param("type octile\nheight x\nwidth 4\nmap\n....\n", 2, "'x'", id="nonint-height"),
        pytest.param("type octile\nheight 0\nwidth 4\nmap\n", 2, "positive", id="zero-height"),
        pytest.param("type octile\nheight 1\nwidth 4\n....\n", 4, "'map'", id="missing-map-line"),
        pytest.param("type octile\nheight 3\nwidth 4\nmap\n....\n....\n", 7, "3 grid rows",
                     id="height-too-large"),
        pytest.param("type octile\nheight 1\nwidth 4\nmap\n....\n....\n", 6, "1 grid rows",
                     id="height-too-small"),
        pytest.param("type octile\nheight 2\nwidth 5\nmap\n....\n....\n", 5, "5 characters",
                     id="width-disagrees"),
        pytest.param("type octile\nheight 3\nwidth 4\nmap\n....\n...\n....\n", 6, "found 3",
                     id="ragged-row"),
        pytest.param("type octile\nheight 2\nwidth 4\nmap\n....\n..X.\n", 6, "'X' at column 2",
                     id="unknown-character"),
    ],
)
def test_bad_map_names_file_and_line(tmp_path: Path, text: str, line: int, fragment: str):
    path = _write(tmp_path, "bad.map", text)
    with pytest.raises(MapFormatError) as info:
        load_map(path)
    _assert_names(info.value, path, line)
    assert "expected" in str(info.value)
    assert fragment in str(info.value)


@pytest.mark.parametrize("text", ["", "\n\n  \n"], ids=["empty", "blank-lines"])
def test_empty_map_file(tmp_path: Path, text: str):
    path = _write(tmp_path, "empty.map", text)
    with pytest.raises(MapFormatError, match="empty file") as info:
        load_map(path)
    _assert_names(info.value, path, None)


def test_non_ascii_map_names_the_line(tmp_path: Path):
    path = tmp_path / "bin.map"
    path.write_bytes(b"type octile\nheight 1\nwidth 2\nmap\n.\xff\n")
    with pytest.raises(MapFormatError, match="ASCII") as info:
        load_map(path)
    _assert_names(info.value, path, 5)


def test_missing_map_file(tmp_path: Path):
    with pytest.raises(MapFormatError, match="existing file"):
        movingai.load_map(tmp_path / "nope.map")


@pytest.mark.parametrize("loader", [movingai.load_map, load_map])
def test_missing_map_is_a_no_such_file_error_of_its_own(tmp_path: Path, loader):
    with pytest.raises(MapNotFoundError, match="no such file") as info:
        loader(tmp_path / "nope.map")
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, MapfEnvError)
    assert info.value.filename == str(tmp_path / "nope.map")
    with pytest.raises(FileNotFoundError):
        load_map("no-such-map-anywhere")


def test_missing_scenario_is_a_no_such_file_error(tmp_path: Path):
    with pytest.raises(ScenarioNotFoundError, match="no such file"):
        load_scenario(tmp_path / "nope.scen")
    with pytest.raises(FileNotFoundError):
        movingai.load_scenario(tmp_path / "nope.scen")


def test_map_crlf_is_accepted(tmp_path: Path):
    lf = load_map(_write(tmp_path, "lf.map", GOOD_MAP))
    crlf = load_map(_write(tmp_path, "crlf.map", GOOD_MAP, newline="\r\n"))
    assert crlf == lf
    assert format_map(crlf) == GOOD_MAP  # written back with LF, like the benchmark


def test_map_dimension_lines_in_either_order(tmp_path: Path):
    swapped = GOOD_MAP.replace("height 3\nwidth 4", "width 4\nheight 3")
    assert load_map(_write(tmp_path, "w.map", swapped)) == load_map(_write(tmp_path, "h.map",
                                                                           GOOD_MAP))


# ---------------------------------------------------------------------------------------------
# scenario errors found while parsing
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("body", "line", "fragment"),
    [
        pytest.param(_row(0, "x", 0, 1, 0), 2, "integer start x in column 5", id="non-numeric-x"),
        pytest.param(_row("b", 0, 0, 1, 0), 2, "integer bucket", id="non-numeric-bucket"),
        pytest.param(_row(0, 0, 0, 1, 0, length="abc"), 2, "number for the optimal length",
                     id="non-numeric-length"),
        pytest.param(_row(0, 0, 0, 1, 0, length="inf"), 2, "finite", id="infinite-length"),
        pytest.param(_row(0, 0, 0, 1, 0, length="-1"), 2, "non-negative", id="negative-length"),
        pytest.param(_row(-1, 0, 0, 1, 0), 2, "non-negative bucket", id="negative-bucket"),
        pytest.param("0\ttiny.map\t4\t3\t0\t0\t1\t0\n", 2, "found 8", id="missing-column"),
        pytest.param(_row(0, 0, 0, 1, 0) + "0\ttiny.map\t4\t3\t0\t1\t1\n", 3, "found 7",
                     id="missing-columns-later-row"),
        pytest.param(_row(0, 0, 0, 1, 0) + "0\ttiny.map\t4\t3\t0\t1\t1\t1\t1.0\t9\n", 3,
                     "found 10", id="extra-column"),
        pytest.param(_row(0, 4, 0, 1, 0), 2, "start inside the declared 4x3", id="start-x-out"),
        pytest.param(_row(0, 0, 0, 1, 3), 2, "goal inside the declared 4x3", id="goal-y-out"),
        pytest.param(_row(0, -1, 0, 1, 0), 2, "found x=-1", id="negative-coordinate"),
        pytest.param(_row(0, 0, 0, 1, 0) + _row(0, 1, 1, 2, 2, map_name="other.map"), 3,
                     "other.map", id="inconsistent-map-name"),
        pytest.param(_row(0, 0, 0, 1, 0) + _row(0, 1, 1, 2, 2, w=5), 3, "width 5",
                     id="inconsistent-width"),
        pytest.param(_row(0, 0, 0, 1, 0, w=0), 2, "positive map width", id="zero-width"),
    ],
)
def test_bad_scenario_row_names_file_and_line(tmp_path: Path, body: str, line: int, fragment: str):
    path = _write(tmp_path, "bad.scen", "version 1\n" + body)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    _assert_names(info.value, path, line)
    assert fragment in str(info.value)


def test_bad_version_header(tmp_path: Path):
    path = _write(tmp_path, "v.scen", "version\n" + _row(0, 0, 0, 1, 0))
    with pytest.raises(ScenarioError, match="version <number>") as info:
        load_scenario(path)
    _assert_names(info.value, path, 1)


def test_header_only_scenario(tmp_path: Path):
    path = _write(tmp_path, "h.scen", "version 1\n")
    with pytest.raises(ScenarioError, match="at least one agent row") as info:
        load_scenario(path)
    _assert_names(info.value, path, 2)


@pytest.mark.parametrize("text", ["", "\n"], ids=["empty", "newline-only"])
def test_empty_scenario_file(tmp_path: Path, text: str):
    path = _write(tmp_path, "e.scen", text)
    with pytest.raises(ScenarioError, match="empty file") as info:
        load_scenario(path)
    _assert_names(info.value, path, None)


# ---------------------------------------------------------------------------------------------
# scenario errors found against the map and the selection
# ---------------------------------------------------------------------------------------------
def test_scenario_naming_another_map_warns_naming_both(tmp_path: Path, tiny_map):
    path = _write(tmp_path, "s.scen", "version 1\n" + _row(0, 0, 0, 2, 0, map_name="other.map"))
    with pytest.warns(MapMismatchWarning, match=r"'other\.map'.*'tiny'"):
        load_scenario(path).instance(tiny_map)
    same = _write(tmp_path, "t.scen", "version 1\n" + _row(0, 0, 0, 2, 0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_scenario(same).instance(tiny_map)


def test_scenario_map_size_disagrees_with_map(tmp_path: Path, tiny_map):
    path = _write(tmp_path, "s.scen", "version 1\n" + _row(0, 0, 0, 1, 0, w=5, h=3))
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError, match=r"width 4, height 3\), found width 5") as info:
        scenario.instance(tiny_map)
    _assert_names(info.value, path, 2)


@pytest.mark.parametrize(
    ("rows", "line", "fragment"),
    [
        pytest.param([(0, 1, 1, 0, 0)], 2, "start on a passable cell", id="start-blocked"),
        pytest.param([(0, 0, 0, 3, 0), (0, 3, 2, 2, 1)], 3, "goal on a passable cell",
                     id="goal-blocked"),
    ],
)
def test_start_or_goal_on_blocked_cell(tmp_path: Path, tiny_map, rows, line, fragment):
    path = _write(tmp_path, "s.scen", "version 1\n" + "".join(_row(*r) for r in rows))
    with pytest.raises(ScenarioError, match=fragment) as info:
        load_scenario(path).instance(tiny_map)
    _assert_names(info.value, path, line)
    assert "'@'" in str(info.value)


def test_start_outside_the_actual_map(tmp_path: Path, tiny_map):
    """A row inside the size it declares, checked against a map of that declared size only."""
    path = _write(tmp_path, "s.scen", "version 1\n" + _row(0, 0, 0, 1, 0) + _row(0, 3, 2, 0, 2))
    scenario = load_scenario(path)
    assert scenario.instance(tiny_map).num_agents == 2
    small = load_map(_write(tmp_path, "tiny.map", "type octile\nheight 3\nwidth 3\nmap\n...\n"
                                                  "...\n...\n"))
    with pytest.raises(ScenarioError, match="map size"):
        scenario.instance(small)


@pytest.mark.parametrize("label", ["start", "goal"])
def test_duplicates_among_selected_agents(tmp_path: Path, tiny_map, label: str):
    rows = [(0, 0, 0, 3, 0), (0, 1, 0, 3, 2), (0, 0, 0, 0, 2)] if label == "start" else \
           [(0, 0, 0, 3, 0), (0, 1, 0, 3, 2), (0, 2, 0, 3, 0)]
    path = _write(tmp_path, "d.scen", "version 1\n" + "".join(_row(*r) for r in rows))
    scenario = load_scenario(path)
    assert scenario.instance(tiny_map, num_agents=2).num_agents == 2  # duplicate not selected
    with pytest.raises(ScenarioError, match=f"distinct {label}s") as info:
        scenario.instance(tiny_map)
    _assert_names(info.value, path, 4)
    assert "also on line 2" in str(info.value)


def test_more_agents_than_the_file_has(tmp_path: Path, tiny_map):
    path = _write(tmp_path, "m.scen", "version 1\n" + _row(0, 0, 0, 3, 0) + _row(0, 0, 2, 3, 2))
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError, match="at most 2 agents .in the file., found a request "
                                            "for 3") as info:
        scenario.instance(tiny_map, num_agents=3)
    _assert_names(info.value, path, None)
    with pytest.raises(ScenarioError, match="num_agents >= 1"):
        scenario.select(num_agents=0)


def test_unknown_buckets(tmp_path: Path, tiny_map):
    path = _write(tmp_path, "b.scen", "version 1\n" + _row(0, 0, 0, 3, 0) + _row(1, 0, 2, 3, 2))
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError, match=r"unknown bucket\(s\) \[7\]") as info:
        scenario.instance(tiny_map, buckets=[1, 7])
    _assert_names(info.value, path, None)
    with pytest.raises(ScenarioError, match="empty bucket list"):
        scenario.select(buckets=[])


def test_unreachable_goal_is_an_instance_error(tmp_path: Path):
    walled = load_map(_write(tmp_path, "walled.map",
                             "type octile\nheight 3\nwidth 3\nmap\n.@.\n.@.\n.@.\n"))
    path = _write(tmp_path, "u.scen", "version 1\n" + _row(0, 0, 0, 0, 2, map_name="walled.map",
                                                          w=3, h=3)
                  + _row(0, 0, 1, 2, 1, map_name="walled.map", w=3, h=3))
    scenario = load_scenario(path)
    assert scenario.instance(walled, num_agents=1).num_agents == 1
    with pytest.raises(InstanceError, match="agent 1's goal .1, 2. to be reachable"):
        scenario.instance(walled)


# ---------------------------------------------------------------------------------------------
# accepted leniencies
# ---------------------------------------------------------------------------------------------
def test_scenario_crlf_is_accepted(tmp_path: Path, tiny_map):
    text = "version 1\n" + _row(0, 0, 0, 3, 0) + _row(1, 0, 2, 3, 2, length="4.41421356")
    lf = load_scenario(_write(tmp_path, "lf.scen", text))
    crlf = load_scenario(_write(tmp_path, "crlf.scen", text, newline="\r\n"))
    for attr in ("buckets", "starts", "goals", "optimal_lengths"):
        np.testing.assert_array_equal(getattr(crlf, attr), getattr(lf, attr))
    assert format_scenario(crlf) == text
    assert crlf.instance(tiny_map).num_agents == 2


def test_scenario_without_version_line_is_accepted(tmp_path: Path, tiny_map):
    text = _row(0, 0, 0, 3, 0) + _row(0, 0, 2, 3, 2)
    path = _write(tmp_path, "nov.scen", text)
    scenario = load_scenario(path)
    assert not scenario.has_version_header
    assert scenario.num_agents == 2
    assert scenario.lines.tolist() == [1, 2]  # error messages point at the right lines
    assert format_scenario(scenario) == text  # written back as it was read
    assert scenario.instance(tiny_map).num_agents == 2


def test_header_stripped_copy_of_a_benchmark_file(tmp_path: Path, warehouse_map, warehouse_even1):
    """The Matewl copies of even-1 lack the version line but have identical rows."""
    original = data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen").read_text()
    path = _write(tmp_path, "stripped.scen", original.split("\n", 1)[1])
    stripped = load_scenario(path)
    np.testing.assert_array_equal(stripped.starts, warehouse_even1.starts)
    inst = stripped.instance(warehouse_map, num_agents=450)
    np.testing.assert_array_equal(inst.goals, warehouse_even1.instance(warehouse_map).goals)


def test_start_equal_goal_rows_are_accepted(tmp_path: Path, tiny_map):
    path = _write(tmp_path, "sg.scen", "version 1\n" + _row(0, 3, 0, 3, 0, length="0.00000000")
                  + _row(0, 0, 0, 0, 2, length="2.00000000"))
    inst = load_scenario(path).instance(tiny_map)
    assert inst.starts[0] == inst.goals[0]
    assert inst.shortest_path_lengths().tolist() == [0, 2]


def test_benchmark_start_equal_goal_row():
    """Agent 42 (line 43) of warehouse even-5 starts on its goal at (x 117, y 1)."""
    scenario = load_scenario(data_file("scen-even", "warehouse-10-20-10-2-1-even-5.scen"))
    assert int(scenario.lines[41]) == 43
    assert tuple(scenario.starts[41]) == tuple(scenario.goals[41]) == (1, 117)
    assert scenario.optimal_lengths[41] == 0.0
    grid = load_map(data_file("maps", "warehouse-10-20-10-2-1.map"))
    assert scenario.instance(grid).shortest_path_lengths()[41] == 0


# ---------------------------------------------------------------------------------------------
# selection
# ---------------------------------------------------------------------------------------------
def test_select_first_k_rows(warehouse_map, warehouse_even1):
    inst = warehouse_even1.instance(warehouse_map, num_agents=10)
    assert inst.num_agents == 10
    np.testing.assert_array_equal(inst.starts, warehouse_map.cell_ids(warehouse_even1.starts[:10]))
    assert inst.shortest_path_lengths().tolist() == [98, 120, 69, 159, 10, 27, 85, 174, 29, 98]


def test_select_by_buckets_golden(warehouse_map, warehouse_even1):
    inst = warehouse_even1.instance(warehouse_map, buckets=range(10))
    assert inst.num_agents == 100
    assert inst.shortest_path_lengths().max() <= 50
    rows = warehouse_even1.select(buckets=range(10))
    assert np.all(np.diff(rows) > 0)  # file order kept
    assert np.all(warehouse_even1.buckets[rows] < 10)
    assert np.all(warehouse_even1.optimal_lengths[rows] < 40)
    assert np.bincount(warehouse_even1.buckets[rows]).tolist() == [10] * 10


def test_select_by_buckets_and_count(warehouse_map, warehouse_even1):
    rows_all = warehouse_even1.select(buckets=[3, 5])
    rows = warehouse_even1.select(num_agents=7, buckets=[5, 3])
    np.testing.assert_array_equal(rows, rows_all[:7])
    assert set(warehouse_even1.buckets[rows].tolist()) <= {3, 5}
    inst = warehouse_even1.instance(warehouse_map, num_agents=7, buckets=[3, 5])
    assert inst.num_agents == 7
    assert "buckets=3,5" in inst.name and "n=7" in inst.name
    with pytest.raises(ScenarioError, match="at most 20 agents .in the selected buckets."):
        warehouse_even1.select(num_agents=21, buckets=[3, 5])


def test_every_shipped_scenario_fits_its_map():
    """Every row of every file is in bounds, on a free cell, with distinct starts and goals; the
    maps are single components, so each prefix is a valid instance."""
    if not SCEN_FILES:
        pytest.skip("MovingAI data not found")
    grids = {p.name: load_map(p) for p in MAP_FILES}
    for grid in grids.values():
        assert grid.components().max() == 0
    for path in SCEN_FILES:
        scenario = load_scenario(path)
        scenario.check_fits(grids[scenario.map_name])
        assert np.all(scenario.buckets == np.floor(scenario.optimal_lengths / 4))
    small = load_scenario(data_file("scen-random", "room-32-32-4-random-1.scen"))
    assert small.instance(grids["room-32-32-4.map"]).num_agents == 341
