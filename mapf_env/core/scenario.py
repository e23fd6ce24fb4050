"""A parsed MovingAI scenario: one row per agent, kept in file order.

Coordinates are already ``(row, col)`` here (the parser swaps MovingAI's ``(x, y)``). The usual
MAPF convention "an instance with k agents" means the first k rows; the source thesis selected
agents by bucket instead. :meth:`Scenario.select` supports both and their combination: first the
rows whose bucket is in ``buckets`` (file order kept), then the first ``num_agents`` of those.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import PurePath

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import MapMismatchWarning, ScenarioError


@dataclass(frozen=True, eq=False)
class Scenario:
    """Agents of a ``.scen`` file (or a generated scenario).

    Attributes:
        buckets: ``(n,)`` int32 bucket per row.
        starts: ``(n, 2)`` int32 ``(row, col)``.
        goals: ``(n, 2)`` int32 ``(row, col)``.
        optimal_lengths: ``(n,)`` float64, the file's column 9 (octile distance in MovingAI files;
            *not* a lower bound for 4-connected MAPF).
        map_name: the map file named in the rows (e.g. ``warehouse-10-20-10-2-1.map``).
        width, height: the map size the rows declare.
        name: label (the file stem).
        source: the file path, if read from one.
        lines: ``(n,)`` 1-based file line of each row (for error messages).
        has_version_header: whether the file started with a ``version`` line.
        version: the version text (``"1"``).
    """

    buckets: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    optimal_lengths: np.ndarray
    map_name: str
    width: int
    height: int
    name: str = ""
    source: str | None = None
    lines: np.ndarray | None = None
    has_version_header: bool = True
    version: str = "1"
    _unused: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        for attr, shape in (("buckets", (-1,)), ("starts", (-1, 2)), ("goals", (-1, 2))):
            arr = np.asarray(getattr(self, attr), dtype=np.int32).reshape(shape).copy()
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)
        lengths = np.asarray(self.optimal_lengths, dtype=np.float64).reshape(-1).copy()
        lengths.setflags(write=False)
        object.__setattr__(self, "optimal_lengths", lengths)
        lines = self.lines
        if lines is None:
            lines = np.arange(2 if self.has_version_header else 1,
                              (2 if self.has_version_header else 1) + len(self.buckets))
        lines = np.asarray(lines, dtype=np.int64).copy()
        lines.setflags(write=False)
        object.__setattr__(self, "lines", lines)
        n = self.buckets.shape[0]
        if not (self.starts.shape[0] == self.goals.shape[0] == lengths.shape[0] == n):
            raise ScenarioError("expected one bucket, start, goal and length per agent row",
                                path=self.source)

    @property
    def num_agents(self) -> int:
        """Number of rows (agents) in the scenario."""
        return int(self.buckets.shape[0])

    def __len__(self) -> int:
        return self.num_agents

    def bucket_ids(self) -> np.ndarray:
        """The distinct buckets present, ascending."""
        return np.unique(self.buckets)

    # -- selection ------------------------------------------------------------------------------
    def select(self, num_agents: int | None = None, buckets: Iterable[int] | None = None) -> np.ndarray:
        """Row indices (int64, file order) of the selected agents.

        Args:
            num_agents: keep the first this many (after bucket filtering); None keeps all.
            buckets: keep only rows of these buckets; None keeps all buckets.

        Raises:
            ScenarioError: unknown bucket, non-positive count, or more agents than available.
        """
        rows = np.arange(self.num_agents)
        if buckets is not None:
            wanted = np.asarray(sorted({int(b) for b in buckets}), dtype=np.int32)
            if wanted.size == 0:
                raise ScenarioError("expected at least one bucket, found an empty bucket list",
                                    path=self.source)
            present = set(self.bucket_ids().tolist())
            unknown = [int(b) for b in wanted if int(b) not in present]
            if unknown:
                raise ScenarioError(
                    f"expected buckets among {min(present)}..{max(present)} "
                    f"(present: {len(present)}), found unknown bucket(s) {unknown}",
                    path=self.source,
                )
            rows = rows[np.isin(self.buckets, wanted)]
        if num_agents is not None:
            num_agents = int(num_agents)
            if num_agents < 1:
                raise ScenarioError(f"expected num_agents >= 1, found {num_agents}", path=self.source)
            if num_agents > rows.shape[0]:
                scope = "in the selected buckets" if buckets is not None else "in the file"
                raise ScenarioError(
                    f"expected at most {rows.shape[0]} agents ({scope}), "
                    f"found a request for {num_agents}",
                    path=self.source,
                )
            rows = rows[:num_agents]
        return rows

    @property
    def _line_numbers(self) -> np.ndarray:
        assert self.lines is not None  # __post_init__ fills it
        return self.lines

    def subset(self, rows: np.ndarray) -> Scenario:
        """A scenario with only the given rows (in that order)."""
        rows = np.asarray(rows, dtype=np.int64)
        return Scenario(
            self.buckets[rows], self.starts[rows], self.goals[rows], self.optimal_lengths[rows],
            self.map_name, self.width, self.height, self.name, self.source, self._line_numbers[rows],
            self.has_version_header, self.version,
        )

    def instance(self, grid: GridMap, num_agents: int | None = None,
                 buckets: Iterable[int] | None = None) -> Instance:
        """The MAPF instance of the selected agents on ``grid``.

        Raises:
            ScenarioError: the map size disagrees, or a selected start/goal is out of bounds, on a
                blocked cell, or shared by two selected agents (the message names the file line).
            InstanceError: a goal is unreachable from its start.
        """
        rows = self.select(num_agents=num_agents, buckets=buckets)
        self.check_fits(grid, rows)
        starts = grid.cell_ids(self.starts[rows])
        goals = grid.cell_ids(self.goals[rows])
        label = self.name or "scenario"
        if buckets is not None:
            label += f"[buckets={format_buckets(buckets)}]"
        label += f"[n={len(rows)}]"
        return Instance(grid, starts, goals, name=label)

    def _warn_other_map(self, grid: GridMap) -> None:
        named = PurePath(self.map_name).stem if self.map_name else ""
        if named and grid.name and named != grid.name:
            warnings.warn(MapMismatchWarning(
                f"{self.source or self.name or 'scenario'}: its rows name map {self.map_name!r}, "
                f"used with map {grid.name!r}"), stacklevel=3)

    def check_fits(self, grid: GridMap, rows: np.ndarray | None = None) -> None:
        """Raise :class:`ScenarioError` unless the (selected) rows fit ``grid``.

        Rows that name another map than ``grid`` (by file stem, when both names are known) but
        fit it are accepted with a :class:`~mapf_env.errors.MapMismatchWarning` naming both.
        """
        self._warn_other_map(grid)
        if (self.width, self.height) != (grid.width, grid.height):
            raise ScenarioError(
                f"expected the map size of {grid.name or 'the map'} "
                f"(width {grid.width}, height {grid.height}), found width {self.width}, "
                f"height {self.height}",
                path=self.source, line=int(self._line_numbers[0]) if self.num_agents else None,
            )
        rows = np.arange(self.num_agents) if rows is None else np.asarray(rows)
        for label, coords in (("start", self.starts), ("goal", self.goals)):
            seen: dict[tuple[int, int], int] = {}
            for r in rows:
                row, col = int(coords[r, 0]), int(coords[r, 1])
                line = int(self._line_numbers[r])
                if not grid.in_bounds(row, col):
                    raise ScenarioError(
                        f"expected the {label} inside the {grid.width}x{grid.height} map, found "
                        f"x={col}, y={row}", path=self.source, line=line)
                if not grid.passable[row, col]:
                    raise ScenarioError(
                        f"expected the {label} on a passable cell, found "
                        f"{chr(grid.terrain[row, col])!r} at x={col}, y={row}",
                        path=self.source, line=line)
                other = seen.setdefault((row, col), line)
                if other != line:
                    raise ScenarioError(
                        f"expected distinct {label}s among the selected agents, found x={col}, "
                        f"y={row} also on line {other}", path=self.source, line=line)


def format_buckets(buckets: Iterable[int]) -> str:
    """The inverse of :func:`parse_buckets`: ``[0, 1, 2, 5]`` -> ``"0-2,5"``."""
    values = sorted({int(b) for b in buckets})
    parts: list[str] = []
    i = 0
    while i < len(values):
        j = i
        while j + 1 < len(values) and values[j + 1] == values[j] + 1:
            j += 1
        parts.append(str(values[i]) if i == j else f"{values[i]}-{values[j]}")
        i = j + 1
    return ",".join(parts)


def parse_buckets(text: str) -> list[int]:
    """Parse a bucket selection such as ``"0-2,5"`` into ``[0, 1, 2, 5]``."""
    out: set[int] = set()
    for part in str(text).replace(" ", "").split(","):
        if not part:
            continue
        if "-" in part[1:]:
            lo, hi = part.split("-", 1) if not part.startswith("-") else (part, part)
            try:
                lo_i, hi_i = int(lo), int(hi)
            except ValueError:
                raise ScenarioError(f"expected a bucket range like '0-9', found {part!r}") from None
            if hi_i < lo_i:
                raise ScenarioError(f"expected an increasing bucket range, found {part!r}")
            out.update(range(lo_i, hi_i + 1))
        else:
            try:
                out.add(int(part))
            except ValueError:
                raise ScenarioError(f"expected a bucket number, found {part!r}") from None
    if not out:
        raise ScenarioError(f"expected at least one bucket, found {text!r}")
    return sorted(out)
