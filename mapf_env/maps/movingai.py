"""MovingAI ``.map`` and ``.scen`` reading and writing.

This is the only module that converts MovingAI's ``(x, y)`` (column, row) into the package's
``(row, col)``. Parsing is strict: any deviation from the format raises
:class:`~mapf_env.errors.MapFormatError` or :class:`~mapf_env.errors.ScenarioError` naming the
file, the 1-based line, what was expected and what was found. Accepted leniencies, both seen in
real copies of the benchmark: CRLF line endings, and scenarios without the ``version`` line.

Writers produce the benchmark's exact layout, so ``format_map(load_map(f))`` and
``format_scenario(load_scenario(f))`` reproduce the official files byte for byte.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mapf_env.core.grid import TERRAIN_CHARS, GridMap
from mapf_env.core.scenario import Scenario
from mapf_env.errors import (
    MapFormatError,
    MapNotFoundError,
    ScenarioError,
    ScenarioNotFoundError,
)

PathLike = str | os.PathLike


def _read_lines(path: PathLike, error: type) -> list[str]:
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        missing = MapNotFoundError if error is MapFormatError else ScenarioNotFoundError
        raise missing("expected an existing file, found no such file", path=path) from None
    except IsADirectoryError:
        raise error("expected a file, found a directory", path=path) from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise error(f"expected ASCII text, found byte 0x{raw[exc.start]:02x}", path=path,
                    line=line) from None
    if not text.strip():
        raise error("expected MovingAI content, found an empty file", path=path)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [line[:-1] if line.endswith("\r") else line for line in lines]


# ---------------------------------------------------------------------------------------------
# maps
# ---------------------------------------------------------------------------------------------
def parse_map(lines: list[str], path: PathLike | None = None, name: str = "") -> GridMap:
    """Parse the lines of a ``.map`` file (no trailing newlines)."""

    def fail(message: str, line: int | None) -> MapFormatError:
        return MapFormatError(message, path=path, line=line)

    if not lines:
        raise fail("expected MovingAI content, found an empty file", None)
    # Every MovingAI grid map is "type octile"; another type would mean another file format.
    if lines[0].split() != ["type", "octile"]:
        raise fail(f"expected the header 'type octile', found {lines[0]!r}", 1)
    dims: dict[str, int] = {}
    cursor = 1
    while cursor < len(lines) and cursor <= 2:
        parts = lines[cursor].split()
        if len(parts) != 2 or parts[0] not in ("height", "width") or parts[0] in dims:
            break
        try:
            value = int(parts[1])
        except ValueError:
            raise fail(f"expected an integer {parts[0]}, found {parts[1]!r}", cursor + 1) from None
        if value <= 0:
            raise fail(f"expected a positive {parts[0]}, found {value}", cursor + 1)
        dims[parts[0]] = value
        cursor += 1
    for key in ("height", "width"):
        if key not in dims:
            found = lines[cursor] if cursor < len(lines) else "end of file"
            raise fail(f"expected '{key} <number>', found {found!r}", cursor + 1)
    if cursor >= len(lines) or lines[cursor].strip() != "map":
        found = lines[cursor] if cursor < len(lines) else "end of file"
        raise fail(f"expected the line 'map', found {found!r}", cursor + 1)
    height, width = dims["height"], dims["width"]
    rows = lines[cursor + 1:]
    first_row_line = cursor + 2
    while rows and rows[-1] == "":
        rows.pop()
    if len(rows) != height:
        raise fail(f"expected {height} grid rows (the header's height), found {len(rows)}",
                   first_row_line + min(len(rows), height))
    allowed = set(TERRAIN_CHARS)
    for i, row in enumerate(rows):
        if len(row) != width:
            raise fail(f"expected {width} characters (the header's width), found {len(row)}",
                       first_row_line + i)
        unknown = set(row) - allowed
        if unknown:
            ch = min(unknown)
            raise fail(
                f"expected terrain characters {''.join(sorted(allowed))!r}, found {ch!r} "
                f"at column {row.index(ch)}", first_row_line + i)
    terrain = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8).reshape(height, width)
    return GridMap(terrain, name=name)


def load_map(path: PathLike) -> GridMap:
    """Read a MovingAI ``.map`` file. The map is named after the file stem."""
    lines = _read_lines(path, MapFormatError)
    return parse_map(lines, path=path, name=Path(path).stem)


def format_map(grid: GridMap) -> str:
    """The ``.map`` text of a grid (``type octile`` header, LF line endings)."""
    body = "\n".join(row.tobytes().decode("ascii") for row in grid.terrain)
    return f"type octile\nheight {grid.height}\nwidth {grid.width}\nmap\n{body}\n"


def write_map(grid: GridMap, path: PathLike) -> Path:
    """Write ``grid`` as a ``.map`` file; returns the path."""
    path = Path(path)
    path.write_bytes(format_map(grid).encode("ascii"))
    return path


# ---------------------------------------------------------------------------------------------
# scenarios
# ---------------------------------------------------------------------------------------------
_SCEN_COLUMNS = ("bucket", "map", "map width", "map height", "start x", "start y", "goal x",
                 "goal y", "optimal length")


def parse_scenario(lines: list[str], path: PathLike | None = None, name: str = "") -> Scenario:
    """Parse the lines of a ``.scen`` file (no trailing newlines)."""
    if not lines:
        raise ScenarioError("expected MovingAI content, found an empty file", path=path)
    has_version = lines[0].split()[:1] == ["version"]
    version = "1"
    if has_version:
        parts = lines[0].split()
        if len(parts) != 2:
            raise ScenarioError(f"expected 'version <number>', found {lines[0]!r}", path=path, line=1)
        version = parts[1]
    start_index = 1 if has_version else 0
    if start_index >= len(lines):
        raise ScenarioError("expected at least one agent row, found none", path=path,
                            line=start_index + 1)
    n = len(lines) - start_index
    buckets = np.empty(n, np.int32)
    starts = np.empty((n, 2), np.int32)
    goals = np.empty((n, 2), np.int32)
    lengths = np.empty(n, np.float64)
    line_numbers = np.arange(start_index + 1, len(lines) + 1)
    map_name: str | None = None
    width = height = 0
    for k in range(n):
        line_no = int(line_numbers[k])
        fields = _split_row(lines[start_index + k], path, line_no)
        values = _parse_row(fields, path, line_no)
        if map_name is None:
            map_name, width, height = fields[1], values[1], values[2]
        elif (fields[1], values[1], values[2]) != (map_name, width, height):
            raise ScenarioError(
                f"expected every row to name map {map_name} of width {width} and height "
                f"{height}, found {fields[1]} of width {values[1]} and height {values[2]}",
                path=path, line=line_no)
        sx, sy, gx, gy = values[3:7]
        for label, x, y in (("start", sx, sy), ("goal", gx, gy)):
            if not (0 <= x < width and 0 <= y < height):
                raise ScenarioError(
                    f"expected the {label} inside the declared {width}x{height} map, "
                    f"found x={x}, y={y}", path=path, line=line_no)
        buckets[k] = values[0]
        starts[k] = (sy, sx)  # MovingAI (x, y) -> (row, col)
        goals[k] = (gy, gx)
        lengths[k] = float(fields[8])
    return Scenario(buckets, starts, goals, lengths, str(map_name), int(width), int(height),
                    name=name, source=None if path is None else str(path), lines=line_numbers,
                    has_version_header=has_version, version=version)


def _split_row(text: str, path: PathLike | None, line: int) -> list[str]:
    fields = text.split("\t")
    if len(fields) != 9:
        fields = text.split()
    if len(fields) != 9:
        raise ScenarioError(
            f"expected 9 tab-separated columns ({', '.join(_SCEN_COLUMNS)}), found {len(fields)}",
            path=path, line=line)
    return fields


def _parse_row(fields: list[str], path: PathLike | None, line: int) -> list[int]:
    values: list[int] = []
    for i in (0, 2, 3, 4, 5, 6, 7):
        try:
            values.append(int(fields[i]))
        except ValueError:
            raise ScenarioError(
                f"expected an integer {_SCEN_COLUMNS[i]} in column {i + 1}, found {fields[i]!r}",
                path=path, line=line) from None
    try:
        length = float(fields[8])
    except ValueError:
        raise ScenarioError(
            f"expected a number for the optimal length in column 9, found {fields[8]!r}",
            path=path, line=line) from None
    if not np.isfinite(length) or length < 0:
        raise ScenarioError(f"expected a finite non-negative optimal length, found {fields[8]!r}",
                            path=path, line=line)
    if values[0] < 0:
        raise ScenarioError(f"expected a non-negative bucket, found {values[0]}", path=path, line=line)
    if values[1] <= 0 or values[2] <= 0:
        raise ScenarioError(f"expected a positive map width and height, found {values[1]} and "
                            f"{values[2]}", path=path, line=line)
    # values: bucket, width, height, sx, sy, gx, gy
    return [values[0], values[1], values[2], values[3], values[4], values[5], values[6]]


def load_scenario(path: PathLike) -> Scenario:
    """Read a MovingAI ``.scen`` file. The scenario is named after the file stem."""
    lines = _read_lines(path, ScenarioError)
    return parse_scenario(lines, path=path, name=Path(path).stem)


def format_scenario(scenario: Scenario) -> str:
    """The ``.scen`` text of a scenario, in the benchmark's layout (8-decimal lengths)."""
    out = [f"version {scenario.version}\n"] if scenario.has_version_header else []
    for k in range(scenario.num_agents):
        (sr, sc), (gr, gc) = scenario.starts[k], scenario.goals[k]
        out.append(
            f"{scenario.buckets[k]}\t{scenario.map_name}\t{scenario.width}\t{scenario.height}\t"
            f"{sc}\t{sr}\t{gc}\t{gr}\t{scenario.optimal_lengths[k]:.8f}\n"
        )
    return "".join(out)


def write_scenario(scenario: Scenario, path: PathLike) -> Path:
    """Write a ``.scen`` file; returns the path."""
    path = Path(path)
    path.write_bytes(format_scenario(scenario).encode("ascii"))
    return path
