"""Breadth-first distance tables over the 4-connected grid (numba kernels).

A distance table holds, for every flat cell id, the number of unit moves to a source cell
(:data:`~mapf_env.types.UNREACHABLE` where there is no path, and for blocked cells). Moves are
symmetric on a 4-connected grid, so the table from a goal is also the table *to* that goal: the
exact single-agent cost-to-go that the env's observations, the planners' heuristics and the
instance validation all share.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.types import UNREACHABLE


@nb.njit(cache=True, nogil=True)
def bfs_fill(neighbors: np.ndarray, source: int, out: np.ndarray) -> None:
    """Write BFS distances from ``source`` into ``out`` (int32, one entry per cell)."""
    num_cells = neighbors.shape[0]
    for i in range(num_cells):
        out[i] = UNREACHABLE
    if neighbors[source, 0] < 0:
        return
    queue = np.empty(num_cells, dtype=np.int32)
    head = 0
    tail = 0
    out[source] = 0
    queue[tail] = source
    tail += 1
    while head < tail:
        cell = queue[head]
        head += 1
        next_dist = out[cell] + 1
        for action in range(1, neighbors.shape[1]):
            nxt = neighbors[cell, action]
            if nxt >= 0 and out[nxt] == UNREACHABLE:
                out[nxt] = next_dist
                queue[tail] = nxt
                tail += 1


@nb.njit(cache=True, nogil=True)
def bfs_fill_many(neighbors: np.ndarray, sources: np.ndarray, out: np.ndarray) -> None:
    """Row ``k`` of ``out`` (shape ``(len(sources), cells)``) gets the distances from ``sources[k]``."""
    for k in range(sources.shape[0]):
        bfs_fill(neighbors, sources[k], out[k])


@nb.njit(cache=True, nogil=True)
def component_labels(neighbors: np.ndarray, removed: np.ndarray) -> np.ndarray:
    """Connected-component label of every cell of the map without the ``removed`` cells
    (bool mask), numbered from 0 in order of each component's lowest cell; -1 for blocked and
    removed cells. The package's one labeller (:meth:`GridMap.components`, the low level's
    "cut off for ever" test)."""
    num_cells = neighbors.shape[0]
    labels = np.full(num_cells, -1, dtype=np.int32)
    queue = np.empty(num_cells, dtype=np.int64)
    label = 0
    for seed in range(num_cells):
        if labels[seed] >= 0 or removed[seed] or neighbors[seed, 0] < 0:
            continue
        labels[seed] = label
        head, tail = 0, 1
        queue[0] = seed
        while head < tail:
            u = queue[head]
            head += 1
            for a in range(1, neighbors.shape[1]):
                v = neighbors[u, a]
                if v >= 0 and labels[v] < 0 and not removed[v]:
                    labels[v] = label
                    queue[tail] = v
                    tail += 1
        label += 1
    return labels
