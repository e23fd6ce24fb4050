"""The constraint index: an agent's ``(k, 5)`` CBS constraint rows compiled for the kernels.

Rows are ``(kind, loc, loc2, t_lo, t_hi)`` (:mod:`mapf_env.planners.constraints`). Vertex and edge
rows go into an open-addressing table keyed by the cell they forbid entering (an edge row by its
destination), chained per cell, so a move is checked against only the rows of its target cell.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.planners.constraints import EDGE, INF_TIME, LENGTH_MAX, LENGTH_MIN, POSITIVE, VERTEX

__all__ = ["blocked", "index_constraints", "next_entry"]


@nb.njit(cache=True, nogil=True)
def _slot_of(slot_cell: np.ndarray, cell: int) -> int:
    mask = slot_cell.shape[0] - 1
    s = (cell * 40503) & mask
    while slot_cell[s] != -1:
        if slot_cell[s] == cell:
            return s
        s = (s + 1) & mask
    return -1


@nb.njit(cache=True, nogil=True)
def index_constraints(cons: np.ndarray, goal: int):
    """Compile an agent's ``(k, 5)`` constraint rows for the kernels.

    Returns ``(slot_cell, slot_first, nxt, earliest, length_max, horizon, pos_cell)``: an open
    addressing table from cell to a chain of its vertex/edge rows (edge rows are keyed by their
    destination), the earliest time the agent may finish (:data:`INF_TIME` if never), the latest
    allowed finishing time, the merge horizon, and the cell required at each time by positive
    constraints (-1 where free).
    """
    k = cons.shape[0]
    m = 8
    while m < 2 * k:
        m *= 2
    slot_cell = np.full(m, -1, dtype=np.int64)
    slot_first = np.full(m, -1, dtype=np.int64)
    nxt = np.full(max(k, 1), -1, dtype=np.int64)
    earliest = 0
    length_max = INF_TIME
    horizon = 0
    max_pos = -1
    for i in range(k):
        kind, loc, loc2, t_lo, t_hi = cons[i, 0], cons[i, 1], cons[i, 2], cons[i, 3], cons[i, 4]
        key = -1
        if kind == VERTEX:
            key = loc
            if t_hi >= INF_TIME:
                horizon = max(horizon, t_lo)
                if loc == goal:
                    earliest = INF_TIME
            else:
                horizon = max(horizon, t_hi)
                if loc == goal and earliest < INF_TIME:
                    earliest = max(earliest, t_hi + 1)
        elif kind == EDGE:
            key = loc2
            horizon = max(horizon, t_lo if t_hi >= INF_TIME else t_hi)
        elif kind == POSITIVE:
            max_pos = max(max_pos, t_lo)
            horizon = max(horizon, t_lo)
            if loc != goal and earliest < INF_TIME:
                earliest = max(earliest, t_lo + 1)
        elif kind == LENGTH_MAX:
            length_max = min(length_max, t_lo)
        elif kind == LENGTH_MIN:
            horizon = max(horizon, t_lo)
            if earliest < INF_TIME:
                earliest = max(earliest, t_lo + 1)
        if key >= 0:
            mask = m - 1
            s = (key * 40503) & mask
            while slot_cell[s] != -1 and slot_cell[s] != key:
                s = (s + 1) & mask
            slot_cell[s] = key
            nxt[i] = slot_first[s]
            slot_first[s] = i
    pos_cell = np.full(max_pos + 1, -1, dtype=np.int64)
    for i in range(k):
        if cons[i, 0] == POSITIVE and cons[i, 3] >= 0:
            t = cons[i, 3]
            if pos_cell[t] >= 0 and pos_cell[t] != cons[i, 1]:
                earliest = INF_TIME  # two places at once: no path
            pos_cell[t] = cons[i, 1]
    if earliest < INF_TIME:
        horizon = max(horizon, earliest)
    return slot_cell, slot_first, nxt, earliest, length_max, horizon + 1, pos_cell


@nb.njit(cache=True, nogil=True)
def blocked(cons, slot_cell, slot_first, nxt, src: int, dst: int, t: int) -> bool:
    """Whether arriving at ``dst`` at time ``t`` from ``src`` breaks a vertex or edge row."""
    s = _slot_of(slot_cell, dst)
    if s < 0:
        return False
    i = slot_first[s]
    while i >= 0:
        kind = cons[i, 0]
        if kind == VERTEX:
            if cons[i, 3] <= t <= cons[i, 4]:
                return True
        elif kind == EDGE and cons[i, 3] <= t <= cons[i, 4] and cons[i, 1] == src and src != dst:
            return True
        i = nxt[i]
    return False


@nb.njit(cache=True, nogil=True)
def next_entry(cons, slot_cell, slot_first, nxt, src: int, dst: int, t: int) -> int:
    """The earliest time >= ``t`` at which moving ``src -> dst`` is allowed (:data:`INF_TIME` if
    never), jumping over the blocking rows' time ranges."""
    s = _slot_of(slot_cell, dst)
    if s < 0:
        return t
    moved = True
    while moved:
        moved = False
        i = slot_first[s]
        while i >= 0:
            kind = cons[i, 0]
            if cons[i, 3] <= t <= cons[i, 4] and (
                    kind == VERTEX or (kind == EDGE and cons[i, 1] == src and src != dst)):
                if cons[i, 4] >= INF_TIME:
                    return INF_TIME
                t = cons[i, 4] + 1
                moved = True
            i = nxt[i]
    return t
