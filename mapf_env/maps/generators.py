"""Map generators: the MovingAI warehouse family, empty rooms, and connected random maps.

Warehouse layout
----------------
A MovingAI warehouse name ``warehouse-C-R-L-D-A`` (e.g. ``warehouse-10-20-10-2-1``) describes a
block of rectangular shelves inside a one-cell outer wall of ``T``:

====  ==================  ===========================================================
C     ``shelf_columns``   shelves side by side in each shelf row
R     ``shelf_rows``      rows of shelves, stacked top to bottom
L     ``shelf_length``    width of a shelf in cells (along a row)
D     ``shelf_depth``     height of a shelf in cells
A     ``aisle``           width of every corridor: between two shelves of a row, between
                          two shelf rows, and between the shelf block and the top and
                          bottom walls
====  ==================  ===========================================================

Left and right of the shelf block lies an open area ``side`` cells wide. Its width is not part
of the name: the four benchmark maps have 25 cells for C = 10 and 50 for C = 20 (all with
L = 10), which ``side = C * L // 4`` fits; that rule (at least 1) is the default here and can be
overridden. The map is therefore::

    width  = 2 + 2 * side + C * L + (C - 1) * A
    height = 2 + 2 * A    + R * D + (R - 1) * A

with shelf ``(i, j)`` (row ``i``, column ``j``) covering rows
``1 + A + i * (D + A) ..`` ``+ D - 1`` and columns ``1 + side + j * (L + A) ..`` ``+ L - 1``.
Shelves and the wall are ``T`` (blocked), everything else ``.``. With these rules
``warehouse("10-20-10-2-1")``, ``"10-20-10-2-2"``, ``"20-40-10-2-1"`` and ``"20-40-10-2-2"``
equal the MovingAI files cell for cell (``tests/test_generators.py``). The rules were read off
those four maps (we know of no published generator); any rule giving 25 and 50 there, such as
``5 * C // 2``, reproduces them too, and differs from the default only for other ``L``.

All free cells of a warehouse form one 4-connected component: the aisles between shelf rows
reach the side areas, and so do the top and bottom aisles. With ``side = 0`` the vertical
aisles between shelves must connect them instead, so ``side = 0`` needs ``C >= 2``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import MapFormatError

#: Flat cell ids are int32 and distances use 2**30 as "unreachable"; keep maps well below that.
MAX_CELLS = 2**28

_WALL = ord("T")
_FREE = ord(".")


@dataclass(frozen=True)
class WarehouseSpec:
    """The parameters of a warehouse layout (see the module docstring for the geometry).

    Attributes:
        shelf_columns: shelves per shelf row (C, >= 1).
        shelf_rows: number of shelf rows (R, >= 1).
        shelf_length: shelf width in cells along its row (L, >= 1).
        shelf_depth: shelf height in cells (D, >= 1).
        aisle: corridor width between shelves and to the top/bottom wall (A, >= 1).
        side: width of the open area left and right of the shelves (>= 0, and >= 1 when there
            is a single shelf column); None means the benchmark's rule
            ``max(1, shelf_columns * shelf_length // 4)``.
    """

    shelf_columns: int
    shelf_rows: int
    shelf_length: int
    shelf_depth: int
    aisle: int
    side: int | None = None

    def __post_init__(self) -> None:
        for field_name, minimum in (("shelf_columns", 1), ("shelf_rows", 1), ("shelf_length", 1),
                                    ("shelf_depth", 1), ("aisle", 1)):
            _check_int(field_name, getattr(self, field_name), minimum)
        if self.side is not None:
            _check_int("side", self.side, 0)
            if self.side == 0 and self.shelf_columns == 1:
                raise MapFormatError(
                    "expected warehouse side >= 1 with a single shelf column (each shelf row "
                    "would wall the map off), found side 0")
        height, width = self.shape
        if height * width > MAX_CELLS:
            raise MapFormatError(
                f"expected a warehouse of at most {MAX_CELLS} cells, found {height}x{width} = "
                f"{height * width} for {self.name}")

    @classmethod
    def parse(cls, spec: str | Sequence[int] | WarehouseSpec, side: int | None = None) -> WarehouseSpec:
        """A spec from ``"10-20-10-2-1"``, ``"warehouse-10-20-10-2-1"``, 5 integers, or a spec."""
        if isinstance(spec, WarehouseSpec):
            return spec if side is None else cls(*spec.numbers, side=side)
        if isinstance(spec, str):
            text = spec.strip().removesuffix(".map").removeprefix("warehouse-")
            if not re.fullmatch(r"\d+(-\d+){4}", text):
                raise MapFormatError(
                    "expected a warehouse spec of five positive integers 'C-R-L-D-A' "
                    "(shelf columns, shelf rows, shelf length, shelf depth, aisle width), e.g. "
                    f"'10-20-10-2-1', found {spec!r}")
            numbers = [int(part) for part in text.split("-")]
        else:
            numbers = list(spec)
            if len(numbers) != 5:
                raise MapFormatError(
                    f"expected five warehouse parameters (C, R, L, D, A), found {len(numbers)}: "
                    f"{numbers!r}")
        columns, rows, length, depth, aisle = numbers
        return cls(columns, rows, length, depth, aisle, side=side)

    @property
    def numbers(self) -> tuple[int, int, int, int, int]:
        return (self.shelf_columns, self.shelf_rows, self.shelf_length, self.shelf_depth,
                self.aisle)

    @property
    def side_width(self) -> int:
        """The open side area's width (the default rule applied when ``side`` is None)."""
        return self._default_side() if self.side is None else self.side

    def _default_side(self) -> int:
        return max(1, self.shelf_columns * self.shelf_length // 4)

    @property
    def name(self) -> str:
        """``warehouse-C-R-L-D-A`` (plus ``-sideN`` when ``side`` departs from the default)."""
        base = "warehouse-" + "-".join(str(n) for n in self.numbers)
        return base if self.side_width == self._default_side() else f"{base}-side{self.side_width}"

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the map, outer wall included."""
        c, r, length, depth, a = self.numbers
        width = 2 + 2 * self.side_width + c * length + (c - 1) * a
        height = 2 + 2 * a + r * depth + (r - 1) * a
        return height, width


def _check_int(name: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise MapFormatError(f"expected an integer warehouse {name}, found {value!r}")
    if value < minimum:
        raise MapFormatError(f"expected warehouse {name} >= {minimum}, found {value}")


def warehouse(spec: str | Sequence[int] | WarehouseSpec = "10-20-10-2-1", *,
              side: int | None = None, name: str | None = None) -> GridMap:
    """A MovingAI-style warehouse map.

    Args:
        spec: ``"C-R-L-D-A"`` (optionally prefixed ``warehouse-``), five integers, or a
            :class:`WarehouseSpec`: shelf columns, shelf rows, shelf length, shelf depth, aisle
            width. See the module docstring for the exact geometry.
        side: width of the open areas left and right of the shelves (default
            ``max(1, C * L // 4)``, the benchmark's value).
        name: the map's name; default ``warehouse-C-R-L-D-A`` like the MovingAI file stem.

    Raises:
        MapFormatError: a malformed spec or a parameter out of range.

    >>> warehouse("10-20-10-2-1").shape
    (63, 161)
    """
    spec = WarehouseSpec.parse(spec, side=side)
    height, width = spec.shape
    c, r, length, depth, a = spec.numbers
    terrain = np.full((height, width), _FREE, dtype=np.uint8)
    terrain[[0, -1], :] = _WALL
    terrain[:, [0, -1]] = _WALL
    row_starts = 1 + a + np.arange(r) * (depth + a)
    col_starts = 1 + spec.side_width + np.arange(c) * (length + a)
    shelf_rows = (row_starts[:, None] + np.arange(depth)).reshape(-1)
    shelf_cols = (col_starts[:, None] + np.arange(length)).reshape(-1)
    terrain[np.ix_(shelf_rows, shelf_cols)] = _WALL
    return GridMap(terrain, name=name or spec.name)


def empty(height: int, width: int, *, name: str | None = None) -> GridMap:
    """An obstacle-free ``height x width`` map, named ``empty-H-W`` (MovingAI's ``empty-8-8`` etc.)."""
    for label, value in (("height", height), ("width", width)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise MapFormatError(f"expected a positive integer map {label}, found {value!r}")
    if height * width > MAX_CELLS:
        raise MapFormatError(f"expected at most {MAX_CELLS} cells, found {height}x{width}")
    terrain = np.full((int(height), int(width)), _FREE, dtype=np.uint8)
    return GridMap(terrain, name=name or f"empty-{height}-{width}")


def random_map(height: int, width: int, obstacle_fraction: float = 0.2,
               seed: int | np.random.Generator | None = None, *, name: str | None = None) -> GridMap:
    """A random map whose free cells form exactly one 4-connected component.

    Exactly ``round(obstacle_fraction * cells)`` cells are blocked (``@``). Cells are visited in a
    random order and blocked when that cannot split the free cells: the free 4-neighbours of the
    cell must stay connected through its 8-neighbourhood (a local test, sufficient for global
    connectivity). This keeps obstacles spread uniformly. For fractions so high that one pass
    cannot place them all, the rest are blocked at random, the largest free component is kept,
    and blocked cells touching it are freed again until the count is exact. Deterministic per
    seed (``numpy.random.default_rng``).

    Raises:
        MapFormatError: bad size, or a fraction outside ``[0, 1)`` that leaves no free cell.
    """
    base = empty(height, width)
    fraction = float(obstacle_fraction)
    if not 0.0 <= fraction < 1.0:
        raise MapFormatError(f"expected an obstacle fraction in [0, 1), found {obstacle_fraction!r}")
    cells = base.num_cells
    num_blocked = int(round(fraction * cells))
    if num_blocked >= cells:
        raise MapFormatError(
            f"expected at least one free cell, found {num_blocked} obstacles on {cells} cells")
    rng = np.random.default_rng(seed)
    passable = np.ones((height, width), dtype=bool)
    placed = _block_keeping_connected(passable, rng.permutation(cells).astype(np.int64),
                                      num_blocked)
    if placed < num_blocked:
        passable = _force_block(passable.reshape(-1), num_blocked - placed, rng, height, width)
    label = name or f"random-{height}-{width}-{round(100 * fraction)}" + (
        "" if seed is None or isinstance(seed, np.random.Generator) else f"-s{seed}")
    return GridMap.from_passable(passable.reshape(height, width), name=label, blocked_char="@")


# ring of the 8 neighbours in cyclic order N, NE, E, SE, S, SW, W, NW; even entries are 4-neighbours
_RING = np.array([[-1, 0], [-1, 1], [0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1]],
                 dtype=np.int64)


@nb.njit(cache=True)
def _block_keeping_connected(passable: np.ndarray, order: np.ndarray, target: int) -> int:
    """Block cells of ``order`` (in place) whose removal keeps the free cells connected."""
    height, width = passable.shape
    ring = np.empty(8, np.bool_)
    placed = 0
    for cell in order:
        if placed == target:
            break
        r = cell // width
        c = cell % width
        for k in range(8):
            rr = r + _RING[k, 0]
            cc = c + _RING[k, 1]
            ring[k] = 0 <= rr < height and 0 <= cc < width and passable[rr, cc]
        # count the cyclic runs of free ring cells that contain a 4-neighbour
        runs = 0
        any_orthogonal = False
        for k in range(8):
            if ring[k] and not ring[k - 1]:
                j = k
                has_orth = False
                while ring[j % 8] and j < k + 8:
                    if j % 2 == 0:
                        has_orth = True
                    j += 1
                if has_orth:
                    runs += 1
            if ring[k] and k % 2 == 0:
                any_orthogonal = True
        if runs == 0 and any_orthogonal:
            runs = 1  # the whole ring is free
        if runs == 1:
            passable[r, c] = False
            placed += 1
    return placed


def _force_block(passable: np.ndarray, count: int, rng: np.random.Generator, height: int,
                 width: int) -> np.ndarray:
    """Block ``count`` more random free cells, keep the largest component, refill to the count."""
    target_free = int(passable.sum()) - count
    passable = passable.copy()
    passable[rng.choice(np.flatnonzero(passable), size=count, replace=False)] = False
    passable = _largest_component(passable, height, width)
    while int(passable.sum()) < target_free:
        frontier = np.flatnonzero(~passable & _touches(passable, height, width))
        need = target_free - int(passable.sum())
        passable[rng.choice(frontier, size=min(need, frontier.size), replace=False)] = True
    return passable


def _largest_component(passable: np.ndarray, height: int, width: int) -> np.ndarray:
    labels = GridMap.from_passable(passable.reshape(height, width)).components()
    counts = np.bincount(labels[labels >= 0])
    return labels == int(np.argmax(counts))


def _touches(passable: np.ndarray, height: int, width: int) -> np.ndarray:
    """Cells with a 4-neighbour in ``passable`` (flat bool)."""
    p = passable.reshape(height, width)
    out = np.zeros_like(p)
    out[1:, :] |= p[:-1, :]
    out[:-1, :] |= p[1:, :]
    out[:, 1:] |= p[:, :-1]
    out[:, :-1] |= p[:, 1:]
    return out.reshape(-1)


_EMPTY_NAME = re.compile(r"empty-(\d+)-(\d+)")
_WAREHOUSE_NAME = re.compile(r"warehouse-(\d+-\d+-\d+-\d+-\d+)")


def builtin_map(name: str) -> GridMap | None:
    """The generated map for a built-in name, or None if ``name`` is not one.

    Built-in names: ``warehouse-C-R-L-D-A`` (:func:`warehouse`) and ``empty-H-W``
    (:func:`empty`); a trailing ``.map`` is ignored. Names that match but carry invalid
    parameters (``warehouse-0-20-10-2-1``) raise :class:`MapFormatError`.
    """
    text = str(name).strip().removesuffix(".map")
    match = _WAREHOUSE_NAME.fullmatch(text)
    if match:
        return warehouse(match.group(1))
    match = _EMPTY_NAME.fullmatch(text)
    if match:
        return empty(int(match.group(1)), int(match.group(2)))
    return None


__all__ = ["MAX_CELLS", "WarehouseSpec", "builtin_map", "empty", "random_map", "warehouse"]
