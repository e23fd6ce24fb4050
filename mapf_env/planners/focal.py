"""Focal space-time A* for one agent under CBS constraints: a bounded-suboptimal low level that
prefers paths with fewer collisions (the low level of ECBS / EECBS, Barer et al. 2014; Li, Ruml
and Koenig 2021).

States, moves, constraints, the goal rules and the merge horizon are those of
:mod:`mapf_env.planners.astar`. Two lists: OPEN holds every generated, unexpanded node ordered by
``f = t + h``; FOCAL holds the open nodes with ``f <= floor(w * max(f_min, lower))``, ordered by
collisions with the other agents' paths (the conflict-avoidance table), then ``f``, then deeper.
A path's collisions are those of its steps up to its arrival: other agents' later visits to
the goal are not charged (as in the authors' EECBS; the high level resolves them as target
conflicts). Charging them made the search sweep the bounded region for an arrival after every
such visit: on even-1..3 of warehouse-10-20-10-2-1 at N = 200, 0.74-1.25 M low-level
expansions in all against 0.27-0.30 M without, for 44-45 CT splits against 34-41.
``f_min`` is the smallest ``f`` in OPEN and ``lower`` a lower bound the caller already knows (the
agent's bound at the parent CT node: its constraints are a subset, so its optimum is no larger).
The search expands the top of FOCAL; a goal popped from FOCAL is returned with the lower bound
``max(f_min, lower)``.

Guarantee: ``h`` is consistent, so ``f_min`` never exceeds the optimal cost ``c*`` under the
constraints while OPEN is not empty; hence the returned path costs at most
``floor(w * lb) <= w * c*`` and ``lb <= c*``.

FOCAL is the package's ``(key, item)`` heap (:mod:`mapf_env.core.heap`) with lazy deletion: a
node has a state (open, open and in FOCAL, closed), and entries of closed nodes are skipped when
popped. A state reached again on an earlier time or with fewer collisions gets a new node and
the old one is closed, so each node enters FOCAL at most once. OPEN needs no heap: ``f`` values
are small integers, so it is a count of open nodes per ``f`` (``f_min`` only rises, by the
consistency of ``h``, and is found by stepping up to the next non-empty count) plus a chain per
``f`` of the open nodes outside FOCAL, which move into FOCAL when ``f_min`` rises and the bound
admits them: one step per node.

Like the optimal kernel it is resumable: a call expands at most ``budget`` nodes, and the driver
checks the deadline and grows the arrays between calls.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from mapf_env.core.heap import heap_pop, heap_push
from mapf_env.core.instance import Instance
from mapf_env.planners.astar import LowLevelResult, OccupancyTable, SpaceTimeAStar
from mapf_env.planners.base import Deadline
from mapf_env.planners.constraints import EDGE, INF_TIME, VERTEX
from mapf_env.planners.kernels.constraint_index import blocked, index_constraints
from mapf_env.planners.kernels.nodes import hash_find
from mapf_env.planners.kernels.occupancy import cat_cost
from mapf_env.planners.kernels.spacetime import FOUND, NEED_HASH, NEED_NODES, NO_PATH, PAUSED
from mapf_env.types import UNREACHABLE

__all__ = ["FocalSpaceTimeAStar", "focal_run"]

# node record columns
_CELL, _T, _PAR, _CONF, _F, _STATE = 0, 1, 2, 3, 4, 5
_FIELDS = 6
_OPEN, _IN_FOCAL, _CLOSED = 0, 1, 2

# meta slots
(_NUM_NODES, _NUM_OPEN, _FOCAL_SIZE, _GENERATED, _EXPANDED, _RESULT, _HASH_COUNT, _STAMP,
 _FMIN, _BOUND, _BY_F) = range(11)
_META = 11

_SHIFT = 21  # bits per field of a packed heap key
_MASK = (1 << _SHIFT) - 1


@nb.njit(cache=True, nogil=True, inline="always")
def _bound(w: float, fmin: int, lower: int) -> int:
    base = fmin if fmin > lower else lower
    return int(math.floor(w * base + 1e-9))


@nb.njit(cache=True, nogil=True, inline="always")
def _focal_key(nodes, meta, j: int) -> np.int64:
    """FOCAL's order: fewer collisions, then smaller ``f``, then deeper; once the search runs
    past its collision budget, smaller ``f``, then fewer collisions, then deeper."""
    deep = np.int64(_MASK - min(nodes[j, _T], _MASK))
    conf = np.int64(min(nodes[j, _CONF], _MASK))
    f = np.int64(nodes[j, _F])
    if meta[_BY_F]:
        return (f << (2 * _SHIFT)) | (conf << _SHIFT) | deep
    return (conf << (2 * _SHIFT)) | (f << _SHIFT) | deep


@nb.njit(cache=True, nogil=True)
def _order_by_f(nodes, meta, focal_keys, focal_items) -> None:
    """Switch FOCAL to the ``f``-first order (its live entries are pushed again)."""
    meta[_BY_F] = 1
    size = meta[_FOCAL_SIZE]
    items = focal_items[:size].copy()
    meta[_FOCAL_SIZE] = 0
    for k in range(size):
        j = items[k]
        if nodes[j, _STATE] == _IN_FOCAL:
            meta[_FOCAL_SIZE] = heap_push(focal_keys, focal_items, meta[_FOCAL_SIZE],
                                          _focal_key(nodes, meta, j), np.int32(j))


@nb.njit(cache=True, nogil=True)
def _add(nodes, meta, focal_keys, focal_items, count, bucket, chain, hkeys, hvals, hstamp,
         slot: int, key: int, cell: int, t: int, parent: int, conf: int, f: int) -> None:
    """A new open node: into the pool, the hash slot, OPEN, and FOCAL if the bound admits it."""
    j = meta[_NUM_NODES]
    meta[_NUM_NODES] = j + 1
    nodes[j, _CELL] = cell
    nodes[j, _T] = t
    nodes[j, _PAR] = parent
    nodes[j, _CONF] = conf
    nodes[j, _F] = f
    if slot >= 0:
        if hstamp[slot] != meta[_STAMP]:
            meta[_HASH_COUNT] += 1
        hkeys[slot] = key
        hvals[slot] = j
        hstamp[slot] = meta[_STAMP]
    b = min(f, bucket.shape[0] - 1)
    count[b] += 1
    meta[_NUM_OPEN] += 1
    if f <= meta[_BOUND]:
        nodes[j, _STATE] = _IN_FOCAL
        meta[_FOCAL_SIZE] = heap_push(focal_keys, focal_items, meta[_FOCAL_SIZE],
                                      _focal_key(nodes, meta, j), np.int32(j))
    else:
        nodes[j, _STATE] = _OPEN
        chain[j] = bucket[b]
        bucket[b] = j
    meta[_GENERATED] += 1


@nb.njit(cache=True, nogil=True, inline="always")
def _close(nodes, meta, count, j: int) -> None:
    nodes[j, _STATE] = _CLOSED
    count[min(nodes[j, _F], count.shape[0] - 1)] -= 1
    meta[_NUM_OPEN] -= 1


@nb.njit(cache=True, nogil=True)
def _raise_bound(nodes, meta, focal_keys, focal_items, bucket, chain, w: float, fmin: int,
                 lower: int) -> None:
    """``f_min`` rose to ``fmin``: the open nodes the new bound admits join FOCAL."""
    meta[_FMIN] = fmin
    old = meta[_BOUND]
    bound = _bound(w, fmin, lower)
    if bound <= old:
        return
    meta[_BOUND] = bound
    last = bucket.shape[0] - 1
    for b in range(old + 1, min(bound, last) + 1):
        j = bucket[b]
        keep = -1  # the overflow bucket may hold nodes beyond the bound
        while j >= 0:
            nxt_j = chain[j]
            if nodes[j, _STATE] == _OPEN:
                if nodes[j, _F] <= bound:
                    nodes[j, _STATE] = _IN_FOCAL
                    meta[_FOCAL_SIZE] = heap_push(focal_keys, focal_items, meta[_FOCAL_SIZE],
                                                  _focal_key(nodes, meta, j), np.int32(j))
                else:
                    chain[j] = keep
                    keep = j
            j = nxt_j
        bucket[b] = keep


@nb.njit(cache=True, nogil=True)
def focal_run(neighbors, h, start: int, goal: int, me: int, w: float, lower: int,
              cons, slot_cell, slot_first, nxt, earliest: int, length_max: int, horizon: int,
              pos_cell, cat_start, cat_data, goal_time, goal_agent,
              nodes, focal_keys, focal_items, count, bucket, chain, hkeys, hvals, hstamp, meta,
              budget: int, conflict_budget: int) -> int:
    """Run (or resume) one focal search; returns a status code of
    :mod:`mapf_env.planners.kernels.spacetime`. On ``FOUND``, ``meta[RESULT]`` is the goal node
    and ``max(meta[FMIN], lower)`` the lower bound."""
    num_cells = neighbors.shape[0]
    stamp = meta[_STAMP]
    if meta[_NUM_NODES] == 0:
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
        meta[_FMIN] = f0
        meta[_BOUND] = _bound(w, f0, lower)
        key0 = 2 * (min(0, horizon) * num_cells + start)
        slot0 = -hash_find(hkeys, hstamp, stamp, key0) - 1
        _add(nodes, meta, focal_keys, focal_items, count, bucket, chain, hkeys, hvals, hstamp,
             slot0, key0, start, 0, -1, conf0, f0)
    steps = 0
    while True:
        if meta[_NUM_OPEN] == 0:
            return NO_PATH
        if meta[_NUM_NODES] + 8 > nodes.shape[0]:
            return NEED_NODES
        if 2 * (meta[_HASH_COUNT] + 8) > hkeys.shape[0]:
            return NEED_HASH
        if steps >= budget:
            return PAUSED
        if meta[_BY_F] == 0 and meta[_EXPANDED] >= conflict_budget:
            _order_by_f(nodes, meta, focal_keys, focal_items)
        fmin = meta[_FMIN]  # the smallest f among open nodes
        while count[min(fmin, count.shape[0] - 1)] == 0:
            fmin += 1
        if fmin > meta[_FMIN]:
            _raise_bound(nodes, meta, focal_keys, focal_items, bucket, chain, w, fmin, lower)
        # FOCAL is never empty here: it holds every open node with f <= bound, f_min's included
        i = -1
        while meta[_FOCAL_SIZE] > 0:
            i, size = heap_pop(focal_keys, focal_items, meta[_FOCAL_SIZE])
            meta[_FOCAL_SIZE] = size
            if nodes[i, _STATE] == _IN_FOCAL:
                break
            i = -1
        if i < 0:
            return NO_PATH  # unreachable: see above
        _close(nodes, meta, count, i)
        cell = nodes[i, _CELL]
        t = nodes[i, _T]
        if cell == goal and t >= earliest and (t == 0 or nodes[nodes[i, _PAR], _CELL] != goal):
            meta[_RESULT] = i
            return FOUND
        meta[_EXPANDED] += 1
        steps += 1
        nt = t + 1
        if nt > length_max:
            continue
        required = pos_cell[nt] if nt < pos_cell.shape[0] else -1
        base_conf = nodes[i, _CONF]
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
            # steps only: later visits of others to the goal are not charged (module docstring)
            conf = base_conf + cat_cost(cat_start, cat_data, goal_time, goal_agent, me, cell, v, nt)
            key = 2 * ((nt if nt < horizon else horizon) * num_cells + v) + (v == goal and cell == goal)
            s = hash_find(hkeys, hstamp, stamp, key)
            if s >= 0:
                j = hvals[s]
                tj = nodes[j, _T]
                if not (nt < tj or (nt == tj and conf < nodes[j, _CONF])):
                    continue
                if nodes[j, _STATE] != _CLOSED:
                    _close(nodes, meta, count, j)  # superseded
                slot = s  # (or reopened, if it was expanded)
            else:
                slot = -s - 1
            _add(nodes, meta, focal_keys, focal_items, count, bucket, chain, hkeys, hvals,
                 hstamp, slot, key, v, nt, i, conf, f)


@nb.njit(cache=True, nogil=True)
def _extract(nodes, node: int) -> np.ndarray:
    n = 0
    j = node
    while j >= 0:
        n += 1
        j = nodes[j, _PAR]
    out = np.empty(n, dtype=np.int32)
    j = node
    for k in range(n - 1, -1, -1):
        out[k] = nodes[j, _CELL]
        j = nodes[j, _PAR]
    return out


class FocalSpaceTimeAStar(SpaceTimeAStar):
    """Reusable focal space-time A* for the agents of one instance.

    Args:
        instance: the instance.
        suboptimality: ``w >= 1``; every returned path costs at most ``w`` times its lower bound.
        conflict_budget: expansions during which FOCAL prefers fewer collisions; after that it
            prefers smaller ``f`` (then fewer collisions, then deeper nodes); None (the
            default): always collisions first, as in the authors' EECBS. Where a collision
            cannot be avoided within the bound, the collision-first order sweeps the whole
            collision-free part of the bounded space-time region first (measured on the
            warehouse map, 200 agents planned in turn: 681k expansions in all, the worst agent
            69k, the median 192; with a budget of 4096, 206k and the worst 5k; both measured
            while later visits to the goal were still charged, see above). But children
            with more collisions cost EECBS more CT nodes than the sweeps cost it: on even-1 and
            even-5 at N = 200 and 300 no budget was faster in three of four runs and solved
            even-5 N = 300 (12 s), which a budget of 4096 did not in 60 s. The bound holds in
            either order.
        chunk, max_nodes: as for :class:`~mapf_env.planners.astar.SpaceTimeAStar`.
    """

    def __init__(self, instance: Instance, suboptimality: float, *,
                 conflict_budget: int | None = None, chunk: int = 1 << 12,
                 max_nodes: int = 1 << 23) -> None:
        super().__init__(instance, chunk=chunk, max_nodes=max_nodes)
        self.w = float(suboptimality)
        self.conflict_budget = (1 << 62) if conflict_budget is None else int(conflict_budget)
        self._fnodes = np.empty((1 << 12, _FIELDS), dtype=np.int32)
        # FOCAL's keys and items, the chain through the f buckets: one entry per node
        self._heaps: list[np.ndarray] = [np.empty(1 << 12, dtype=np.int64),
                                         np.empty(1 << 12, dtype=np.int32),
                                         np.empty(1 << 12, dtype=np.int32)]
        self._bucket = np.empty(0, dtype=np.int32)
        self._count = np.empty(0, dtype=np.int32)
        h_all = np.asarray(self.heuristics)
        self._max_h = int(h_all[h_all < UNREACHABLE].max(initial=0))
        self._fmeta = np.zeros(_META, dtype=np.int64)

    def plan_focal(self, agent: int, rows: np.ndarray, table: OccupancyTable | None = None,
                   deadline: Deadline | None = None,
                   lower: int = 0) -> tuple[LowLevelResult, int]:
        """A path of ``agent`` under ``rows`` that costs at most ``w`` times the returned lower
        bound on its optimal cost (``lower`` is a bound the caller knows already); among those
        the search prefers fewer collisions with ``table``'s paths."""
        table = self.empty_table if table is None else table
        goal = int(self.goals[agent])
        src = int(self.starts[agent])
        rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
        slot_cell, slot_first, nxt, earliest, length_max, horizon, pos_cell = \
            index_constraints(rows, goal)
        horizon = max(int(horizon), table.max_time + 2)
        if (self._cut_off(src, goal, rows, (slot_cell, slot_first, nxt))):
            return LowLevelResult("no_path", None, 0, 0), int(lower)
        # f <= t + max(h, earliest - t), and t exceeds the horizon only along new cells
        size = int(horizon) + self.neighbors.shape[0] + self._max_h + 2
        if self._bucket.shape[0] < size:
            self._bucket = np.empty(size, dtype=np.int32)
            self._count = np.empty(size, dtype=np.int32)
        bucket, count = self._bucket[:size], self._count[:size]
        bucket[:] = -1
        count[:] = 0
        self._next_stamp()
        meta = self._fmeta
        meta[:] = 0
        meta[_STAMP] = self._stamp
        h = self.heuristics[agent]
        while True:
            status = focal_run(self.neighbors, h, src, goal, int(agent), self.w, int(lower), rows,
                               slot_cell, slot_first, nxt, int(earliest), int(length_max),
                               int(horizon), pos_cell, table.start, table.data, table.goal_time,
                               table.goal_agent, self._fnodes, self._heaps[0], self._heaps[1],
                               count, bucket, self._heaps[2], self._hkeys, self._hvals,
                               self._hstamp, meta, self.chunk, self.conflict_budget)
            if status == FOUND:
                path = _extract(self._fnodes, int(meta[_RESULT]))
                lb = max(int(meta[_FMIN]), int(lower))
                return self._result("found", path), lb
            if status == NO_PATH:
                return self._result("no_path", None), int(lower)
            if status == NEED_NODES:
                if self._fnodes.shape[0] >= self.max_nodes:
                    return self._result("node_limit", None), int(lower)
                self._grow_focal()
            elif status == NEED_HASH:
                self._grow_hash()
            if deadline is not None and deadline.expired():
                return self._result("timeout", None), int(lower)

    def _cut_off(self, src: int, goal: int, rows: np.ndarray, index) -> bool:
        # as the optimal search: cells closed forever may cut the agent off from its goal
        return bool(np.any((rows[:, 4] >= INF_TIME) & ((rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE)))) and \
            not self._connected_without_closed(src, goal, rows) and \
            not self.reachable(src, goal, rows, index)

    def _result(self, status: str, path: np.ndarray | None) -> LowLevelResult:
        return LowLevelResult(status, path, int(self._fmeta[_GENERATED]),
                              int(self._fmeta[_EXPANDED]))

    def _grow_focal(self) -> None:
        size = self._fnodes.shape[0] * 2
        nodes = np.empty((size, _FIELDS), dtype=np.int32)
        nodes[: self._fnodes.shape[0]] = self._fnodes
        self._fnodes = nodes
        grown: list[np.ndarray] = []
        for arr in self._heaps:
            new = np.empty(size, dtype=arr.dtype)
            new[: arr.shape[0]] = arr
            grown.append(new)
        self._heaps = grown

