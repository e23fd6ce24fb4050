"""Earliest arrivals: a lower bound on when an agent can first be at each cell under its
constraints (the relaxation in :func:`earliest_arrivals`), for CBS's reasoning and the low level's
"cut off for ever" test."""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.core.heap import heap_pop, heap_push
from mapf_env.planners.constraints import INF_TIME
from mapf_env.planners.kernels.constraint_index import blocked, next_entry

__all__ = ["earliest_arrivals"]


@nb.njit(cache=True, nogil=True)
def earliest_arrivals(neighbors, start: int, cons, slot_cell, slot_first, nxt,
                      horizon: int, stop_cells) -> np.ndarray:
    """Lower bounds on the earliest time the agent can be at each cell, up to ``horizon``
    (:data:`INF_TIME` beyond it).

    Relaxation: the agent may enter a cell only when its vertex and edge rows allow it, but may
    always wait where it is. Waiting being free makes arrival times monotone, so a label-setting
    (Dijkstra) sweep over cells gives the exact earliest arrivals of the relaxation, and every
    real path is a path of the relaxation.

    ``stop_cells`` (int64, may be empty): the sweep ends once all of them are settled; every
    cell not settled by then gets the time of the last settled cell, still a lower bound (the
    sweep settles cells in order of time).
    """
    num_cells = neighbors.shape[0]
    first = np.full(num_cells, INF_TIME, dtype=np.int64)
    if blocked(cons, slot_cell, slot_first, nxt, start, start, np.int64(0)):
        return first
    is_stop = np.zeros(num_cells, dtype=np.bool_)
    remaining = 0
    for c in stop_cells:
        if not is_stop[c]:
            is_stop[c] = True
            remaining += 1
    done = np.zeros(num_cells, dtype=np.bool_)
    heap_t = np.empty(4 * num_cells + 4, dtype=np.int64)
    heap_c = np.empty(4 * num_cells + 4, dtype=np.int64)
    first[start] = 0
    size = heap_push(heap_t, heap_c, np.int64(0), np.int64(0), np.int64(start))
    while size > 0:
        t = heap_t[0]
        u, size = heap_pop(heap_t, heap_c, size)
        if done[u] or t > first[u]:
            continue
        done[u] = True
        if is_stop[u]:
            remaining -= 1
            if remaining == 0:
                for c in range(num_cells):
                    if not done[c]:
                        first[c] = min(first[c], t)
                return first
        if t >= horizon:
            continue
        for a in range(1, neighbors.shape[1]):
            v = neighbors[u, a]
            if v < 0 or done[v]:
                continue
            arrive = next_entry(cons, slot_cell, slot_first, nxt, u, np.int64(v), t + 1)
            if arrive <= horizon and arrive < first[v] and size < heap_t.shape[0]:
                first[v] = arrive
                size = heap_push(heap_t, heap_c, size, arrive, np.int64(v))
    for c in range(num_cells):
        if first[c] > horizon:
            first[c] = INF_TIME
    return first
