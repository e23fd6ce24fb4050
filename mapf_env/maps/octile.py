"""Octile distances: the single-agent lengths printed in column 9 of MovingAI ``.scen`` files.

Octile distance is the shortest path length on the 8-connected grid where a straight move costs 1
and a diagonal move costs ``sqrt(2)``, **without corner cutting**: a diagonal step from ``(r, c)``
to ``(r + dr, c + dc)`` needs both orthogonal cells ``(r + dr, c)`` and ``(r, c + dc)`` passable.
It is the bucket key of the benchmark (``bucket = floor(length / 4)``), *not* a bound for
4-connected MAPF (use :meth:`GridMap.distances` for that).

Two numba kernels use the package's binary heap (:mod:`mapf_env.core.heap`): a full Dijkstra
table from one source, and point-to-point A* searches with the obstacle-free octile heuristic
(admissible and consistent, so the first time the goal leaves the heap its cost is optimal).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.heap import heap_pop, heap_push
from mapf_env.errors import InstanceError

SQRT2 = math.sqrt(2.0)

#: (d_row, d_col) of the 8 moves; the first 4 are straight, the last 4 diagonal.
OCTILE_MOVES = np.array(
    [[-1, 0], [1, 0], [0, -1], [0, 1], [-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=np.int64
)
OCTILE_COSTS = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])

_TIE = 1e-13

#: Distance of cells that cannot be reached (and of blocked cells) in octile tables.
OCTILE_UNREACHABLE = np.inf


def octile_neighbors(grid: GridMap) -> np.ndarray:
    """``(cells, 8)`` int32 table: column ``k`` is the cell reached by ``OCTILE_MOVES[k]``, or -1.

    A move is allowed when the target is passable and, for diagonals, both orthogonal cells it
    passes between are passable (no corner cutting). Blocked cells have -1 everywhere.
    """
    height, width = grid.shape
    passable = grid.passable
    table = np.full((height * width, 8), -1, dtype=np.int32)
    rows, cols = np.divmod(np.arange(height * width, dtype=np.int64), width)
    flat = passable.reshape(-1)

    def free(r: np.ndarray, c: np.ndarray) -> np.ndarray:
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        return inside & flat[np.where(inside, r * width + c, 0)]

    for k, (dr, dc) in enumerate(OCTILE_MOVES):
        ok = flat & free(rows + dr, cols + dc)
        if dr and dc:
            ok &= free(rows + dr, cols) & free(rows, cols + dc)
        table[ok, k] = (rows[ok] + dr) * width + cols[ok] + dc
    return table


@nb.njit(cache=True, nogil=True)
def octile_dijkstra(neighbors8: np.ndarray, costs: np.ndarray, source: int, out: np.ndarray) -> None:
    """Fill ``out`` (float64, one per cell) with octile distances from the free cell ``source``
    (inf where unreachable)."""
    num_cells = neighbors8.shape[0]
    for i in range(num_cells):
        out[i] = np.inf
    capacity = 8 * num_cells + 1
    keys = np.empty(capacity, np.float64)
    items = np.empty(capacity, np.int32)
    out[source] = 0.0
    size = heap_push(keys, items, np.int64(0), 0.0, source)
    while size > 0:
        dist = keys[0]
        cell, size = heap_pop(keys, items, size)
        if dist > out[cell]:
            continue
        for k in range(8):
            nxt = neighbors8[cell, k]
            if nxt >= 0:
                cand = dist + costs[k]
                if cand < out[nxt]:
                    out[nxt] = cand
                    size = heap_push(keys, items, size, cand, np.int64(nxt))


@nb.njit(cache=True, nogil=True)
def _octile_heuristic(a: int, b: int, width: int) -> float:
    dr = abs(a // width - b // width)
    dc = abs(a % width - b % width)
    lo = min(dr, dc)
    hi = max(dr, dc)
    return hi + (1.4142135623730951 - 1.0) * lo


class AStarBuffers:
    """Scratch arrays of the point-to-point search, reusable across queries on one map.

    Per-cell state is tagged with a query number instead of being cleared, so a query costs only
    the cells it touches; ``next_query`` hands out the numbers.
    """

    def __init__(self, num_cells: int) -> None:
        self.g = np.empty(num_cells, np.float64)
        self.tag = np.full(num_cells, -1, np.int64)
        self.keys = np.empty(8 * num_cells + 1, np.float64)
        self.items = np.empty(8 * num_cells + 1, np.int32)


@nb.njit(cache=True, nogil=True)
def astar_one(neighbors8: np.ndarray, costs: np.ndarray, width: int, s: int, t: int, query: int,
              g: np.ndarray, tag: np.ndarray, keys: np.ndarray, items: np.ndarray) -> float:
    """Octile distance from ``s`` to ``t`` (inf if unreachable); ``query`` must be fresh."""
    if s == t:
        return 0.0
    g[s] = 0.0
    tag[s] = query
    size = heap_push(keys, items, np.int64(0), _octile_heuristic(s, t, width), s)
    while size > 0:
        f = keys[0]
        cell, size = heap_pop(keys, items, size)
        dist = g[cell]
        if f > dist + _octile_heuristic(np.int64(cell), t, width) + 1e-9:
            continue  # stale entry: the cell was reached more cheaply since
        if cell == t:
            return dist
        for k in range(8):
            nxt = neighbors8[cell, k]
            if nxt >= 0:
                cand = dist + costs[k]
                if tag[nxt] != query or cand < g[nxt]:
                    tag[nxt] = query
                    g[nxt] = cand
                    hn = _octile_heuristic(np.int64(nxt), t, width)
                    # ties on f go to the node nearer the goal (a 1e-13 * h nudge, far below
                    # the 1e-9 stale tolerance and the smallest difference of two path costs)
                    size = heap_push(keys, items, size, cand + hn + _TIE * hn, np.int64(nxt))
    return np.inf


@nb.njit(cache=True, nogil=True)
def octile_astar_batch(neighbors8: np.ndarray, costs: np.ndarray, width: int, starts: np.ndarray,
                       goals: np.ndarray, out: np.ndarray, g: np.ndarray, tag: np.ndarray,
                       keys: np.ndarray, items: np.ndarray) -> None:
    """``out[k]`` = octile distance from ``starts[k]`` to ``goals[k]`` (inf when unreachable)."""
    base = tag.max() + 1
    for q in range(starts.shape[0]):
        out[q] = astar_one(neighbors8, costs, width, starts[q], goals[q], base + q, g, tag, keys,
                           items)


def octile_distances(grid: GridMap, source: int) -> np.ndarray:
    """Octile distance table (float64, ``inf`` where unreachable) from flat cell ``source``."""
    if not 0 <= int(source) < grid.num_cells:
        raise InstanceError(f"expected a cell id in [0, {grid.num_cells}), found {source}")
    out = np.full(grid.num_cells, np.inf)
    if grid.is_passable(int(source)):  # like the BFS tables: nothing is reachable from a wall
        octile_dijkstra(octile_neighbors(grid), OCTILE_COSTS, int(source), out)
    return out


def octile_lengths(grid: GridMap, starts: np.ndarray, goals: np.ndarray,
                   neighbors8: np.ndarray | None = None) -> np.ndarray:
    """Octile distance per ``(starts[k], goals[k])`` pair of flat cell ids (float64, inf if none)."""
    starts = np.ascontiguousarray(starts, dtype=np.int64).reshape(-1)
    goals = np.ascontiguousarray(goals, dtype=np.int64).reshape(-1)
    if starts.shape != goals.shape:
        raise InstanceError(f"expected as many goals as starts, found {goals.size} and {starts.size}")
    for label, cells in (("starts", starts), ("goals", goals)):
        if cells.size and (cells.min() < 0 or cells.max() >= grid.num_cells):
            raise InstanceError(f"expected {label} as cell ids in [0, {grid.num_cells}), found "
                             f"{int(cells.min())}..{int(cells.max())}")
    table = octile_neighbors(grid) if neighbors8 is None else neighbors8
    out = np.empty(starts.shape[0], np.float64)
    buf = AStarBuffers(grid.num_cells)
    octile_astar_batch(table, OCTILE_COSTS, grid.width, starts, goals, out, buf.g, buf.tag,
                       buf.keys, buf.items)
    return out
