"""The space-time A* kernel: one resumable numba search (see :mod:`mapf_env.planners.astar`
for the rules it implements and :class:`~mapf_env.planners.astar.SpaceTimeAStar` for its driver).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.planners.constraints import INF_TIME
from mapf_env.planners.kernels.constraint_index import blocked
from mapf_env.planners.kernels.nodes import (
    CELL,
    CONF,
    DEEP,
    EXPANDED,
    GENERATED,
    HASH_COUNT,
    HEAP_SIZE,
    HPOS,
    NUM_NODES,
    PAR,
    RESULT,
    STAMP,
    F,
    T,
    hash_find,
    node_pop,
    node_push,
    reorder_deep_first,
    sift_up,
)
from mapf_env.planners.kernels.occupancy import cat_cost, cat_future
from mapf_env.types import UNREACHABLE

__all__ = ["FOUND", "NEED_HASH", "NEED_NODES", "NO_PATH", "PAUSED", "astar_run", "extract_path"]

# kernel status codes
FOUND = 0
NO_PATH = 1
PAUSED = 2
NEED_NODES = 3
NEED_HASH = 4


@nb.njit(cache=True, nogil=True)
def _new_node(nodes, meta, hkeys, hvals, hstamp, slot: int, key: int, cell: int, t: int,
              parent: int, conf: int, f: int) -> int:
    j = meta[NUM_NODES]
    meta[NUM_NODES] = j + 1
    nodes[j, CELL] = cell
    nodes[j, T] = t
    nodes[j, PAR] = parent
    nodes[j, CONF] = conf
    nodes[j, HPOS] = -1
    nodes[j, F] = f
    if slot >= 0:
        if hstamp[slot] != meta[STAMP]:
            meta[HASH_COUNT] += 1
        hkeys[slot] = key
        hvals[slot] = j
        hstamp[slot] = meta[STAMP]
    meta[GENERATED] += 1
    return j


@nb.njit(cache=True, nogil=True)
def astar_run(neighbors, h, start: int, goal: int, me: int,
              cons, slot_cell, slot_first, nxt, earliest: int, length_max: int, horizon: int,
              pos_cell, cat_start, cat_data, goal_time, goal_agent,
              nodes, heap, hkeys, hvals, hstamp, meta, budget: int, tie_budget: int) -> int:
    """Run (or resume) one space-time A* search; returns a status code (module constants).

    The search state lives in ``nodes``/``heap``/``hkeys``/``hvals``/``hstamp``/``meta``; a fresh
    search starts with ``meta[NUM_NODES] == 0`` and a ``meta[STAMP]`` value that no slot of
    ``hstamp`` holds. On ``FOUND``, ``meta[RESULT]`` is the goal node (see :func:`extract_path`).
    """
    num_cells = neighbors.shape[0]
    stamp = meta[STAMP]
    if meta[NUM_NODES] == 0:
        if earliest >= INF_TIME or earliest > length_max or h[start] >= UNREACHABLE:
            return NO_PATH
        if pos_cell.shape[0] > 0 and pos_cell[0] >= 0 and pos_cell[0] != start:
            return NO_PATH
        if blocked(cons, slot_cell, slot_first, nxt, start, start, np.int64(0)):
            return NO_PATH
        f0 = max(h[start], earliest)
        if f0 > length_max:
            return NO_PATH
        conf0 = 0
        if start == goal and earliest == 0:
            conf0 = cat_future(cat_start, cat_data, me, goal, np.int64(0))
        key0 = 2 * (min(0, horizon) * num_cells + start)
        slot0 = -hash_find(hkeys, hstamp, stamp, key0) - 1
        j = _new_node(nodes, meta, hkeys, hvals, hstamp, slot0, key0, start, np.int64(0),
                      np.int64(-1), conf0, f0)
        node_push(heap, nodes, meta, j)
    steps = 0
    while meta[HEAP_SIZE] > 0:
        if meta[NUM_NODES] + 8 > nodes.shape[0]:
            return NEED_NODES
        if 2 * (meta[HASH_COUNT] + 8) > hkeys.shape[0]:
            return NEED_HASH
        if steps >= budget:
            return PAUSED
        if meta[DEEP] == 0 and meta[EXPANDED] >= tie_budget:
            reorder_deep_first(heap, nodes, meta)
        i = node_pop(heap, nodes, meta)
        cell = nodes[i, CELL]
        t = nodes[i, T]
        # a final arrival must come from another cell: waiting at the goal is not an arrival
        if cell == goal and t >= earliest and (t == 0 or nodes[nodes[i, PAR], CELL] != goal):
            meta[RESULT] = i
            return FOUND
        meta[EXPANDED] += 1
        steps += 1
        nt = t + 1
        if nt > length_max:
            continue
        required = pos_cell[nt] if nt < pos_cell.shape[0] else -1
        base_conf = nodes[i, CONF]
        for a in range(neighbors.shape[1]):
            v = neighbors[cell, a]
            if v < 0 or (required >= 0 and v != required):
                continue
            hv = h[v]
            if hv >= UNREACHABLE:
                continue
            rest = earliest - nt
            f = nt + (hv if hv > rest else rest)
            if f > length_max:
                continue
            if blocked(cons, slot_cell, slot_first, nxt, np.int64(cell), np.int64(v), nt):
                continue
            conf = base_conf + cat_cost(cat_start, cat_data, goal_time, goal_agent, me, cell, v, nt)
            if v == goal and nt >= earliest:
                conf += cat_future(cat_start, cat_data, me, goal, nt)
            # goal states reached by waiting there are kept apart from fresh arrivals
            key = 2 * ((nt if nt < horizon else horizon) * num_cells + v) + (v == goal and cell == goal)
            s = hash_find(hkeys, hstamp, stamp, key)
            if s >= 0:
                j = hvals[s]
                tj = nodes[j, T]
                if nt < tj or (nt == tj and conf < nodes[j, CONF]):
                    if nodes[j, HPOS] >= 0:  # still open, no children yet: update in place
                        nodes[j, T] = nt
                        nodes[j, CONF] = conf
                        nodes[j, PAR] = i
                        nodes[j, F] = f
                        meta[GENERATED] += 1
                        sift_up(heap, nodes, np.int64(nodes[j, HPOS]), meta[DEEP] != 0)
                    else:  # closed: a new node, so that the old one's descendants stay consistent
                        j = _new_node(nodes, meta, hkeys, hvals, hstamp, s, key, np.int64(v), nt,
                                      np.int64(i), conf, f)
                        node_push(heap, nodes, meta, j)
                continue
            j = _new_node(nodes, meta, hkeys, hvals, hstamp, -s - 1, key, np.int64(v), nt, np.int64(i),
                          conf, f)
            node_push(heap, nodes, meta, j)
    return NO_PATH


@nb.njit(cache=True, nogil=True)
def extract_path(nodes, node: int) -> np.ndarray:
    """The cells from the start to ``node`` (int32)."""
    t = nodes[node, T]
    path = np.empty(t + 1, dtype=np.int32)
    i = node
    while i >= 0:
        path[nodes[i, T]] = nodes[i, CELL]
        i = nodes[i, PAR]
    return path
