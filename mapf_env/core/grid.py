"""The world model: an immutable 4-connected grid with flat cell ids and a neighbour table.

Coordinates are ``(row, col)`` with ``(0, 0)`` at the top left; the flat id of a cell is
``row * width + col``. Every part of the package (env, planners, renderer, GUI) uses this class
for cells and moves; MovingAI's ``(x, y)`` is converted in :mod:`mapf_env.maps.movingai` only.

Terrain characters follow the MovingAI format. Passable: ``.`` ``G`` ``S`` (ground, ground,
swamp: swamp is treated as ordinary ground since MAPF has unit move costs). Blocked: ``@`` ``O``
``T`` ``W`` (out of bounds, out of bounds, trees, water: robots do not swim).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from mapf_env.core.distance import (
    DistanceRows,
    bfs_fill,
    bfs_fill_rows,
    component_labels,
)
from mapf_env.errors import MapFormatError
from mapf_env.types import MOVES, NUM_ACTIONS, UNREACHABLE

PASSABLE_CHARS = frozenset(".GS")
BLOCKED_CHARS = frozenset("@OTW")
TERRAIN_CHARS = PASSABLE_CHARS | BLOCKED_CHARS

_PASSABLE_LOOKUP = np.zeros(256, dtype=np.bool_)
for _ch in PASSABLE_CHARS:
    _PASSABLE_LOOKUP[ord(_ch)] = True


def _build_neighbors(passable: np.ndarray) -> np.ndarray:
    """Table ``(cells, 5)``: column ``a`` is the cell reached by action ``a``, -1 if not allowed.

    Blocked cells get -1 in every column, wait included.
    """
    height, width = passable.shape
    rows, cols = np.divmod(np.arange(height * width, dtype=np.int64), width)
    flat_passable = passable.reshape(-1)
    table = np.full((height * width, NUM_ACTIONS), -1, dtype=np.int32)
    for action, (d_row, d_col) in enumerate(MOVES):
        n_rows = rows + d_row
        n_cols = cols + d_col
        inside = (n_rows >= 0) & (n_rows < height) & (n_cols >= 0) & (n_cols < width)
        target = np.where(inside, n_rows * width + n_cols, 0)
        ok = inside & flat_passable & flat_passable[target]
        table[ok, action] = target[ok]
    return table


@dataclass(frozen=True, eq=False, repr=False, slots=True)
class GridMap:
    """An immutable grid map.

    Args:
        terrain: ``(height, width)`` array of MovingAI terrain characters as uint8 codes, or any
            array-like of single-character strings.
        name: a label (the map's file stem or generator spec).

    Attributes:
        name: the label.
        terrain: ``(height, width)`` uint8 character codes (read-only).
        passable: ``(height, width)`` bool (read-only).
        neighbors: ``(cells, 5)`` int32, action order of :class:`~mapf_env.types.Action`.

    Equality and hashing are by terrain (not name); a pickle holds terrain and name only.
    """

    terrain: np.ndarray
    name: str = ""
    passable: np.ndarray = field(init=False)
    neighbors: np.ndarray = field(init=False)
    _dist_cache: OrderedDict[int, np.ndarray] = field(init=False)
    _lock: threading.Lock = field(init=False)
    _labels: list[np.ndarray] = field(init=False)

    #: Upper bound on the memory of cached distance tables per grid (least recently used
    #: tables are dropped first). Env resets with random goals would otherwise grow the cache
    #: to one table per free cell (about 230 MB on warehouse-10-20-10-2-1).
    distance_cache_bytes: ClassVar[int] = 128 * 2**20

    def __post_init__(self) -> None:
        codes = _as_codes(self.terrain)
        if codes.ndim != 2 or codes.shape[0] == 0 or codes.shape[1] == 0:
            raise MapFormatError(f"expected a non-empty 2-D terrain array, found shape {codes.shape}")
        bad = ~np.isin(codes, np.frombuffer("".join(sorted(TERRAIN_CHARS)).encode(), np.uint8))
        if bad.any():
            row, col = map(int, np.argwhere(bad)[0])
            raise MapFormatError(
                f"expected terrain characters {''.join(sorted(TERRAIN_CHARS))!r}, "
                f"found {chr(codes[row, col])!r} at (row {row}, col {col})"
            )
        codes = codes.copy()
        codes.setflags(write=False)
        passable = _PASSABLE_LOOKUP[codes]
        passable.setflags(write=False)
        neighbors = _build_neighbors(passable)
        neighbors.setflags(write=False)
        # the derived fields of a frozen dataclass are set once, here (dataclasses' own way)
        object.__setattr__(self, "terrain", codes)
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "passable", passable)
        object.__setattr__(self, "neighbors", neighbors)
        object.__setattr__(self, "_dist_cache", OrderedDict())
        object.__setattr__(self, "_lock", threading.Lock())
        object.__setattr__(self, "_labels", [])

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_passable(cls, passable: np.ndarray, name: str = "", blocked_char: str = "@") -> GridMap:
        """A map from a bool array: True cells become ``.``, False cells ``blocked_char``."""
        passable = np.asarray(passable, dtype=bool)
        terrain = np.where(passable, ord("."), ord(blocked_char)).astype(np.uint8)
        return cls(terrain, name)

    @classmethod
    def from_ascii(cls, text: str, name: str = "ascii") -> GridMap:
        """A map from rows of terrain characters (blank lines and surrounding spaces ignored)."""
        rows = [line.strip() for line in text.strip("\n").splitlines() if line.strip()]
        if not rows or len({len(r) for r in rows}) != 1:
            raise MapFormatError("expected rows of equal length in the ASCII map")
        return cls(np.array([list(r) for r in rows]), name)

    # -- equality, pickling --------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GridMap):
            return NotImplemented
        return self.terrain.shape == other.terrain.shape and bool(
            np.array_equal(self.terrain, other.terrain)
        )

    def __hash__(self) -> int:
        return hash((self.terrain.shape, self.terrain.tobytes()))

    def __getstate__(self) -> dict[str, Any]:
        return {"terrain": np.asarray(self.terrain), "name": self.name}

    def __setstate__(self, state: dict[str, Any]) -> None:
        GridMap.__init__(self, state["terrain"], state["name"])

    def __repr__(self) -> str:
        return (
            f"GridMap(name={self.name!r}, height={self.height}, width={self.width}, "
            f"free_cells={self.num_free_cells})"
        )

    # -- shape and ids ------------------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.passable.shape[0])

    @property
    def width(self) -> int:
        return int(self.passable.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def num_cells(self) -> int:
        return self.height * self.width

    @property
    def num_free_cells(self) -> int:
        return int(self.passable.sum())

    def cell_id(self, row: int, col: int) -> int:
        """Flat id of ``(row, col)``."""
        return int(row) * self.width + int(col)

    def coord(self, cell: int) -> tuple[int, int]:
        """``(row, col)`` of a flat id."""
        row, col = divmod(int(cell), self.width)
        return row, col

    def cell_ids(self, coords: np.ndarray) -> np.ndarray:
        """Flat ids (int32) of an ``(n, 2)`` array of ``(row, col)``."""
        coords = np.asarray(coords, dtype=np.int64).reshape(-1, 2)
        return (coords[:, 0] * self.width + coords[:, 1]).astype(np.int32)

    def coords(self, cells: np.ndarray) -> np.ndarray:
        """``(n, 2)`` int32 array of ``(row, col)`` for flat ids."""
        cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        return np.stack(np.divmod(cells, self.width), axis=1).astype(np.int32)

    def in_bounds(self, row: int, col: int) -> bool:
        return 0 <= row < self.height and 0 <= col < self.width

    def is_passable(self, cell: int) -> bool:
        return bool(self.passable.reshape(-1)[int(cell)])

    def free_cells(self) -> np.ndarray:
        """Flat ids of all passable cells, ascending (int32)."""
        return np.flatnonzero(self.passable.reshape(-1)).astype(np.int32)

    # -- distances -----------------------------------------------------------------------------
    def distances(self, source: int) -> np.ndarray:
        """BFS distance table from ``source`` (read-only int32, cached per grid and cell)."""
        source = int(source)
        with self._lock:
            table = self._dist_cache.get(source)
            if table is not None:
                self._dist_cache.move_to_end(source)
                return table
        table = np.empty(self.num_cells, dtype=np.int32)
        bfs_fill(self.neighbors, source, table)
        table.setflags(write=False)
        return self._remember(source, table)

    def distance_matrix(self, sources: Iterable[int]) -> np.ndarray:
        """``(len(sources), cells)`` int32 stack of distance tables (a fresh, writable array).

        Rows found in the cache are copied; the others are computed straight into the result.
        They enter the cache only when the batch is small against the cache (a batch of
        thousands of rows would only evict the cache while copying rows it cannot keep).
        """
        sources = np.asarray(
            sources if isinstance(sources, np.ndarray) else list(sources), dtype=np.int32
        ).reshape(-1)
        out = np.empty((sources.shape[0], self.num_cells), dtype=np.int32)
        missing: list[int] = []
        with self._lock:
            for k, s in enumerate(sources.tolist()):
                table = self._dist_cache.get(s)
                if table is None:
                    missing.append(k)
                else:
                    self._dist_cache.move_to_end(s)
                    out[k] = table
        if missing:
            rows = np.asarray(missing, dtype=np.int64)
            bfs_fill_rows(self.neighbors, sources[rows], rows, out, int(UNREACHABLE),
                          np.empty(self.num_cells, dtype=np.int32))
            limit = max(1, self.distance_cache_bytes // max(1, 4 * self.num_cells))
            if len(missing) <= max(1, limit // 4):
                for k in missing:
                    table = out[k].copy()  # a view would pin the whole block in the cache
                    table.setflags(write=False)
                    self._remember(int(sources[k]), table)
        return out

    def distance_rows(self, sources: Iterable[int], *, dtype: Any = None) -> DistanceRows:
        """A compact :class:`~mapf_env.core.distance.DistanceRows` store with one row per
        source (uint16 rows on grids of at most 65,535 cells), filled at once; not cached."""
        sources = np.asarray(
            sources if isinstance(sources, np.ndarray) else list(sources), dtype=np.int32
        ).reshape(-1)
        return DistanceRows(self.neighbors, sources.shape[0], sources, dtype=dtype)

    @property
    def num_cached_distance_tables(self) -> int:
        """How many distance tables the grid holds (bounded by :attr:`distance_cache_bytes`)."""
        return len(self._dist_cache)

    def _remember(self, source: int, table: np.ndarray) -> np.ndarray:
        with self._lock:
            table = self._dist_cache.setdefault(source, table)
            self._dist_cache.move_to_end(source)
            limit = max(1, self.distance_cache_bytes // max(1, table.nbytes))
            while len(self._dist_cache) > limit:
                self._dist_cache.popitem(last=False)
        return table

    def components(self) -> np.ndarray:
        """Connected-component label per flat cell (-1 for blocked cells), labels from 0 in order
        of each component's lowest cell (:func:`~mapf_env.core.distance.component_labels`)."""
        if not self._labels:  # computed once per grid (instance validation asks every time)
            labels = component_labels(self.neighbors, np.zeros(self.num_cells, dtype=np.bool_))
            labels.setflags(write=False)
            self._labels.append(labels)
        return self._labels[0].copy()

    def to_ascii(self) -> str:
        """Rows of terrain characters joined by newlines."""
        return "\n".join(row.tobytes().decode("ascii") for row in self.terrain)


def _as_codes(terrain: np.ndarray) -> np.ndarray:
    arr = np.asarray(terrain)
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype.kind in "US":
        if arr.ndim == 1:  # rows given as strings
            rows = [str(r) for r in arr]
            if len({len(r) for r in rows}) > 1:
                raise MapFormatError("expected rows of equal length")
            return np.frombuffer("".join(rows).encode("latin-1"), np.uint8).reshape(len(rows), -1)
        flat = "".join(str(c) for c in arr.reshape(-1))
        if len(flat) != arr.size:
            raise MapFormatError("expected one character per terrain cell")
        return np.frombuffer(flat.encode("latin-1"), np.uint8).reshape(arr.shape).copy()
    raise MapFormatError(f"expected uint8 codes or characters for terrain, found dtype {arr.dtype}")
