"""Space-time A* for one agent under CBS constraints (numba kernels).

States are ``(cell, t)``; the moves are the grid's neighbour table (wait included), each of cost
1. The heuristic is the agent's BFS distance to its goal (:meth:`Instance.heuristics`), raised to
``earliest_finish - t`` where a constraint keeps the agent off its goal until later (both are
consistent, so is their maximum). Among nodes of equal ``f`` the search prefers fewer collisions
with the other agents' current paths (the *conflict-avoidance table*, ICBS), then deeper nodes;
after ``tie_budget`` expansions it prefers deeper nodes first (see :class:`SpaceTimeAStar`).

Goal handling (the package cost definition: an agent's cost is the time it reaches its goal for
the last time): the agent may finish at its goal at time ``t`` only if no constraint occupies the
goal later, i.e. ``t >= earliest_finish = (latest vertex constraint at the goal) + 1`` (or after a
``LENGTH_MIN`` time), and only by arriving from another cell (a wait at the goal is not an
arrival, so goal states reached by waiting are kept apart); a ``LENGTH_MAX`` row caps the
finishing time from above.

Termination: after the last time any constraint or the conflict-avoidance table mentions
(the *horizon* ``H``), nothing changes with time, so states ``(cell, t >= H)`` are merged into
``(cell, H)``. The state space is finite and a search without a path ends with "no path".

Time limit: numba code cannot read ``time.perf_counter`` cheaply, so the kernel is *resumable*:
its whole state (node pool, heap, hash table) lives in arrays owned by :class:`SpaceTimeAStar`,
and a call expands at most ``chunk`` nodes before it returns ``PAUSED``. The Python side checks the
deadline between chunks and resumes. A chunk of 2**12 expansions takes 1-10 ms (0.2-2 us per
expansion, more once the tables outgrow the CPU caches), so a time limit holds to within about
10 ms even inside one long low-level search. The same
return path grows the node pool and the hash table when they fill up.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.planners.base import Deadline
from mapf_env.planners.constraints import EDGE, INF_TIME, LENGTH_MAX, LENGTH_MIN, POSITIVE, VERTEX
from mapf_env.types import UNREACHABLE

# kernel status codes
FOUND = 0
NO_PATH = 1
PAUSED = 2
NEED_NODES = 3
NEED_HASH = 4

# node record columns
_CELL, _T, _PAR, _CONF, _HPOS, _F = 0, 1, 2, 3, 4, 5
_NODE_FIELDS = 6

# meta slots
_NUM_NODES, _HEAP_SIZE, _GENERATED, _EXPANDED, _RESULT, _HASH_COUNT, _STAMP, _DEEP = range(8)
_META = 8

_FIB = np.int64(-7046029254386353131)  # 0x9E3779B97F4A7C15 as a signed 64-bit integer


# ---------------------------------------------------------------------------------------------
# constraint index
# ---------------------------------------------------------------------------------------------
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
def _blocked(cons, slot_cell, slot_first, nxt, src: int, dst: int, t: int) -> bool:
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
def _next_entry(cons, slot_cell, slot_first, nxt, src: int, dst: int, t: int) -> int:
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
    if _blocked(cons, slot_cell, slot_first, nxt, start, start, 0):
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
    size = 0
    first[start] = 0
    heap_t[0] = 0
    heap_c[0] = start
    size = 1
    while size > 0:
        t, u = heap_t[0], heap_c[0]
        size -= 1
        if size > 0:  # move the last item to the top and sift it down
            lt, lc = heap_t[size], heap_c[size]
            pos = 0
            while True:
                child = 2 * pos + 1
                if child >= size:
                    break
                if child + 1 < size and (heap_t[child + 1] < heap_t[child]):
                    child += 1
                if heap_t[child] >= lt:
                    break
                heap_t[pos], heap_c[pos] = heap_t[child], heap_c[child]
                pos = child
            heap_t[pos], heap_c[pos] = lt, lc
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
            arrive = _next_entry(cons, slot_cell, slot_first, nxt, u, v, t + 1)
            if arrive <= horizon and arrive < first[v] and size < heap_t.shape[0]:
                first[v] = arrive
                pos = size
                size += 1
                while pos > 0 and heap_t[(pos - 1) >> 1] > arrive:
                    parent = (pos - 1) >> 1
                    heap_t[pos], heap_c[pos] = heap_t[parent], heap_c[parent]
                    pos = parent
                heap_t[pos], heap_c[pos] = arrive, v
    for c in range(num_cells):
        if first[c] > horizon:
            first[c] = INF_TIME
    return first


# ---------------------------------------------------------------------------------------------
# conflict-avoidance / occupancy table
# ---------------------------------------------------------------------------------------------
class OccupancyTable(NamedTuple):
    """Where the agents' paths are: a CSR over cells of ``(t, agent, next_cell)`` records for
    every step before an agent's final arrival, plus the goal occupied from ``goal_time[cell]``
    on by ``goal_agent[cell]`` (agents stay at their goals)."""

    start: np.ndarray  # (cells + 1,) int32
    data: np.ndarray  # (records, 3) int32: t, agent, next cell
    goal_time: np.ndarray  # (cells,) int32, INF_TIME where no agent finishes
    goal_agent: np.ndarray  # (cells,) int32, -1 where no agent finishes
    max_time: int = 0  # the longest path's last time step: nothing changes after it

    @classmethod
    def empty(cls, num_cells: int) -> OccupancyTable:
        return cls(np.zeros(num_cells + 1, dtype=np.int32), np.zeros((0, 3), dtype=np.int32),
                   np.full(num_cells, INF_TIME, dtype=np.int32),
                   np.full(num_cells, -1, dtype=np.int32), 0)

    @classmethod
    def from_paths(cls, paths: list[np.ndarray | None], num_cells: int) -> OccupancyTable:
        """The table of all given paths (``None`` entries are skipped)."""
        agents = np.array([i for i, p in enumerate(paths) if p is not None], dtype=np.int32)
        if agents.size == 0:
            return cls.empty(num_cells)
        chosen = [paths[i] for i in agents]
        lengths = np.array([len(p) for p in chosen], dtype=np.int64)
        offsets = np.zeros(len(chosen) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        flat = np.concatenate(chosen).astype(np.int32, copy=False)
        return cls(*_build_occupancy(flat, offsets, agents, num_cells), int(lengths.max()) - 1)


@nb.njit(cache=True, nogil=True)
def _build_occupancy(flat, offsets, agents, num_cells):
    start = np.zeros(num_cells + 1, dtype=np.int32)
    goal_time = np.full(num_cells, INF_TIME, dtype=np.int32)
    goal_agent = np.full(num_cells, -1, dtype=np.int32)
    n = agents.shape[0]
    for k in range(n):
        for p in range(offsets[k], offsets[k + 1] - 1):
            start[flat[p] + 1] += 1
    for c in range(num_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    data = np.empty((start[num_cells], 3), dtype=np.int32)
    for k in range(n):
        lo, hi = offsets[k], offsets[k + 1]
        for p in range(lo, hi - 1):
            cell = flat[p]
            e = fill[cell]
            fill[cell] += 1
            data[e, 0] = p - lo
            data[e, 1] = agents[k]
            data[e, 2] = flat[p + 1]
        goal = flat[hi - 1]
        goal_time[goal] = hi - 1 - lo
        goal_agent[goal] = agents[k]
    return start, data, goal_time, goal_agent


@nb.njit(cache=True, nogil=True)
def _cat_cost(cat_start, cat_data, goal_time, goal_agent, me: int, src: int, dst: int,
              t: int) -> int:
    """Collisions of the step ``src -> dst`` arriving at ``t`` with the other agents' paths."""
    c = 0
    for e in range(cat_start[dst], cat_start[dst + 1]):
        if cat_data[e, 1] == me:
            continue
        et = cat_data[e, 0]
        if et == t or (src != dst and et == t - 1 and cat_data[e, 2] == src):
            c += 1
    if goal_time[dst] <= t and goal_agent[dst] != me:
        c += 1
    return c


@nb.njit(cache=True, nogil=True)
def _cat_future(cat_start, cat_data, me: int, goal: int, t: int) -> int:
    """Visits of other agents to ``goal`` after ``t`` (collisions if the agent finishes at t)."""
    c = 0
    for e in range(cat_start[goal], cat_start[goal + 1]):
        if cat_data[e, 1] != me and cat_data[e, 0] > t:
            c += 1
    return c


# ---------------------------------------------------------------------------------------------
# heap and hash table on node indices
# ---------------------------------------------------------------------------------------------
@nb.njit(cache=True, nogil=True, inline="always")
def _less(nodes, a: int, b: int, deep_first: bool) -> bool:
    if nodes[a, _F] != nodes[b, _F]:
        return nodes[a, _F] < nodes[b, _F]
    if deep_first:
        if nodes[a, _T] != nodes[b, _T]:
            return nodes[a, _T] > nodes[b, _T]
        if nodes[a, _CONF] != nodes[b, _CONF]:
            return nodes[a, _CONF] < nodes[b, _CONF]
        return a < b
    if nodes[a, _CONF] != nodes[b, _CONF]:
        return nodes[a, _CONF] < nodes[b, _CONF]
    if nodes[a, _T] != nodes[b, _T]:
        return nodes[a, _T] > nodes[b, _T]
    return a < b


@nb.njit(cache=True, nogil=True)
def _sift_up(heap, nodes, pos: int, deep_first: bool) -> None:
    item = heap[pos]
    while pos > 0:
        parent = (pos - 1) >> 1
        other = heap[parent]
        if not _less(nodes, item, other, deep_first):
            break
        heap[pos] = other
        nodes[other, _HPOS] = pos
        pos = parent
    heap[pos] = item
    nodes[item, _HPOS] = pos


@nb.njit(cache=True, nogil=True)
def _sift_down(heap, nodes, size: int, pos: int, deep_first: bool) -> None:
    item = heap[pos]
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        if child + 1 < size and _less(nodes, heap[child + 1], heap[child], deep_first):
            child += 1
        if not _less(nodes, heap[child], item, deep_first):
            break
        heap[pos] = heap[child]
        nodes[heap[pos], _HPOS] = pos
        pos = child
    heap[pos] = item
    nodes[item, _HPOS] = pos


@nb.njit(cache=True, nogil=True)
def _push(heap, nodes, meta, i: int) -> None:
    size = meta[_HEAP_SIZE]
    heap[size] = i
    meta[_HEAP_SIZE] = size + 1
    _sift_up(heap, nodes, size, meta[_DEEP] != 0)


@nb.njit(cache=True, nogil=True)
def _pop(heap, nodes, meta) -> int:
    top = heap[0]
    size = meta[_HEAP_SIZE] - 1
    meta[_HEAP_SIZE] = size
    if size > 0:
        heap[0] = heap[size]
        _sift_down(heap, nodes, size, 0, meta[_DEEP] != 0)
    nodes[top, _HPOS] = -1
    return top


@nb.njit(cache=True, nogil=True)
def _reorder_deep_first(heap, nodes, meta) -> None:
    meta[_DEEP] = 1
    size = meta[_HEAP_SIZE]
    for pos in range(size // 2 - 1, -1, -1):
        _sift_down(heap, nodes, size, pos, True)


@nb.njit(cache=True, nogil=True, inline="always")
def _hash_home(key: int, mask: int) -> int:
    return ((key * _FIB) >> 32) & mask


@nb.njit(cache=True, nogil=True)
def _hash_find(hkeys, hstamp, stamp: int, key: int) -> int:
    """Slot of ``key`` (>= 0), or ``-(empty slot) - 1`` where it would go."""
    mask = hkeys.shape[0] - 1
    s = _hash_home(key, mask)
    while hstamp[s] == stamp:
        if hkeys[s] == key:
            return s
        s = (s + 1) & mask
    return -s - 1


@nb.njit(cache=True, nogil=True)
def _rehash(old_keys, old_vals, old_stamp, stamp: int, new_keys, new_vals, new_stamp) -> None:
    for s in range(old_keys.shape[0]):
        if old_stamp[s] == stamp:
            slot = -_hash_find(new_keys, new_stamp, stamp, old_keys[s]) - 1
            new_keys[slot] = old_keys[s]
            new_vals[slot] = old_vals[s]
            new_stamp[slot] = stamp


# ---------------------------------------------------------------------------------------------
# the search kernel
# ---------------------------------------------------------------------------------------------
@nb.njit(cache=True, nogil=True)
def _new_node(nodes, meta, hkeys, hvals, hstamp, slot: int, key: int, cell: int, t: int,
              parent: int, conf: int, f: int) -> int:
    j = meta[_NUM_NODES]
    meta[_NUM_NODES] = j + 1
    nodes[j, _CELL] = cell
    nodes[j, _T] = t
    nodes[j, _PAR] = parent
    nodes[j, _CONF] = conf
    nodes[j, _HPOS] = -1
    nodes[j, _F] = f
    if slot >= 0:
        if hstamp[slot] != meta[_STAMP]:
            meta[_HASH_COUNT] += 1
        hkeys[slot] = key
        hvals[slot] = j
        hstamp[slot] = meta[_STAMP]
    meta[_GENERATED] += 1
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
    stamp = meta[_STAMP]
    if meta[_NUM_NODES] == 0:
        if earliest >= INF_TIME or earliest > length_max or h[start] >= UNREACHABLE:
            return NO_PATH
        if pos_cell.shape[0] > 0 and pos_cell[0] >= 0 and pos_cell[0] != start:
            return NO_PATH
        if _blocked(cons, slot_cell, slot_first, nxt, start, start, 0):
            return NO_PATH
        f0 = max(h[start], earliest)
        if f0 > length_max:
            return NO_PATH
        conf0 = 0
        if start == goal and earliest == 0:
            conf0 = _cat_future(cat_start, cat_data, me, goal, 0)
        key0 = 2 * (min(0, horizon) * num_cells + start)
        slot0 = -_hash_find(hkeys, hstamp, stamp, key0) - 1
        j = _new_node(nodes, meta, hkeys, hvals, hstamp, slot0, key0, start, 0, -1, conf0, f0)
        _push(heap, nodes, meta, j)
    steps = 0
    while meta[_HEAP_SIZE] > 0:
        if meta[_NUM_NODES] + 8 > nodes.shape[0]:
            return NEED_NODES
        if 2 * (meta[_HASH_COUNT] + 8) > hkeys.shape[0]:
            return NEED_HASH
        if steps >= budget:
            return PAUSED
        if meta[_DEEP] == 0 and meta[_EXPANDED] >= tie_budget:
            _reorder_deep_first(heap, nodes, meta)
        i = _pop(heap, nodes, meta)
        cell = nodes[i, _CELL]
        t = nodes[i, _T]
        # a final arrival must come from another cell: waiting at the goal is not an arrival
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
            if _blocked(cons, slot_cell, slot_first, nxt, cell, v, nt):
                continue
            conf = base_conf + _cat_cost(cat_start, cat_data, goal_time, goal_agent, me, cell, v, nt)
            if v == goal and nt >= earliest:
                conf += _cat_future(cat_start, cat_data, me, goal, nt)
            # goal states reached by waiting there are kept apart from fresh arrivals
            key = 2 * ((nt if nt < horizon else horizon) * num_cells + v) + (v == goal and cell == goal)
            s = _hash_find(hkeys, hstamp, stamp, key)
            if s >= 0:
                j = hvals[s]
                tj = nodes[j, _T]
                if nt < tj or (nt == tj and conf < nodes[j, _CONF]):
                    if nodes[j, _HPOS] >= 0:  # still open, no children yet: update in place
                        nodes[j, _T] = nt
                        nodes[j, _CONF] = conf
                        nodes[j, _PAR] = i
                        nodes[j, _F] = f
                        meta[_GENERATED] += 1
                        _sift_up(heap, nodes, nodes[j, _HPOS], meta[_DEEP] != 0)
                    else:  # closed: a new node, so that the old one's descendants stay consistent
                        j = _new_node(nodes, meta, hkeys, hvals, hstamp, s, key, v, nt, i, conf, f)
                        _push(heap, nodes, meta, j)
                continue
            j = _new_node(nodes, meta, hkeys, hvals, hstamp, -s - 1, key, v, nt, i, conf, f)
            _push(heap, nodes, meta, j)
    return NO_PATH


@nb.njit(cache=True, nogil=True)
def extract_path(nodes, node: int) -> np.ndarray:
    """The cells from the start to ``node`` (int32)."""
    t = nodes[node, _T]
    path = np.empty(t + 1, dtype=np.int32)
    i = node
    while i >= 0:
        path[nodes[i, _T]] = nodes[i, _CELL]
        i = nodes[i, _PAR]
    return path


# ---------------------------------------------------------------------------------------------
# Python driver
# ---------------------------------------------------------------------------------------------
@nb.njit(cache=True, nogil=True)
def component_labels(neighbors, removed) -> np.ndarray:
    """Connected-component label of every cell of the map without the ``removed`` cells
    (bool mask); -1 for blocked and removed cells."""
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


def _has_permanent_block(rows: np.ndarray) -> bool:
    return bool(len(rows)) and bool(np.any((rows[:, 4] >= INF_TIME)
                                           & ((rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE))))


class LowLevelResult(NamedTuple):
    """Outcome of one low-level search: ``status`` is ``"found"``, ``"no_path"``, ``"timeout"`` or
    ``"node_limit"``; ``path`` (int32, start .. goal, no trailing waits) only when found."""

    status: str
    path: np.ndarray | None
    generated: int
    expanded: int


class SpaceTimeAStar:
    """Reusable space-time A* for the agents of one instance.

    Args:
        instance: the instance (its neighbour table and BFS heuristics are used).
        chunk: expansions per kernel call between deadline checks.
        max_nodes: node pool limit of one search (memory bound: 28 bytes per node in the pool
            and heap plus up to 64 bytes per node in the hash table, about 0.75 GB at the
            default 2**23); a search that needs more returns ``"node_limit"``.
        tie_budget: expansions during which ties on ``f`` go to the node with fewer collisions;
            after that, to the deeper node. Where a constraint keeps the agent off its goal until
            late, every state before that time ties on ``f``, and collision-first order would
            sweep the whole collision-free part of that space-time ball before accepting one
            unavoidable collision; depth-first order goes straight there. Optimality is not
            affected (``f`` stays the first key).

    The node pool, heap and hash table are kept between calls and grown on demand, so repeated
    searches allocate nothing.
    """

    def __init__(self, instance: Instance, *, chunk: int = 1 << 12,
                 max_nodes: int = 1 << 23, tie_budget: int = 2048) -> None:
        self.instance = instance
        self.neighbors = instance.grid.neighbors
        self.heuristics = instance.heuristics()
        self.starts = instance.starts
        self.goals = instance.goals
        self.chunk = int(chunk)
        self.max_nodes = int(max_nodes)
        self.tie_budget = int(tie_budget)
        self.empty_table = OccupancyTable.empty(instance.grid.num_cells)
        self._nodes = np.empty((1 << 12, _NODE_FIELDS), dtype=np.int32)
        self._heap = np.empty(1 << 12, dtype=np.int32)
        self._hkeys = np.empty(1 << 13, dtype=np.int64)
        self._hvals = np.empty(1 << 13, dtype=np.int32)
        self._hstamp = np.zeros(1 << 13, dtype=np.int32)
        self._meta = np.zeros(_META, dtype=np.int64)
        self._stamp = 0
        self._labels: dict[frozenset, np.ndarray] = {}

    def plan(self, agent: int, rows: np.ndarray, table: OccupancyTable | None = None,
             deadline: Deadline | None = None, start: int | None = None) -> LowLevelResult:
        """Shortest path of ``agent`` under its constraint ``rows`` ((k, 5) int64).

        Ties among shortest paths are broken towards fewer collisions with the paths in
        ``table`` (the agent's own records there are ignored).
        """
        table = self.empty_table if table is None else table
        goal = int(self.goals[agent])
        src = int(self.starts[agent]) if start is None else int(start)
        rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
        index = index_constraints(rows, goal)
        slot_cell, slot_first, nxt, earliest, length_max, horizon, pos_cell = index
        horizon = max(int(horizon), table.max_time + 2)
        if (_has_permanent_block(rows) and not self._connected_without_closed(src, goal, rows)
                and not self.reachable(src, goal, rows, (slot_cell, slot_first, nxt))):
            # cells closed forever cut the agent off: proving that by search would sweep the
            # whole space-time region up to the horizon
            self._meta[:] = 0
            return LowLevelResult("no_path", None, 0, 0)
        status, node = self._run(self.heuristics[agent], src, goal, int(agent), rows,
                                 (slot_cell, slot_first, nxt), int(earliest), int(length_max),
                                 horizon, pos_cell, table, deadline)
        path = extract_path(self._nodes, node) if status == "found" else None
        return LowLevelResult(status, path, int(self._meta[_GENERATED]),
                              int(self._meta[_EXPANDED]))

    def _connected_without_closed(self, start: int, goal: int, rows: np.ndarray) -> bool:
        """A sufficient condition for :meth:`reachable`: ``goal`` is connected to ``start`` in
        the map without the cells that vertex rows close forever (every other row ends, and
        can be waited out). Component labels are cached per set of closed cells."""
        closed = rows[rows[:, 4] >= INF_TIME]
        if np.any(closed[:, 0] == EDGE):
            return False
        cells = frozenset(closed[closed[:, 0] == VERTEX, 1].tolist())
        if start in cells or goal in cells:
            return False
        labels = self._labels.get(cells)
        if labels is None:
            if len(self._labels) >= 256:
                self._labels.clear()
            removed = np.zeros(self.neighbors.shape[0], dtype=np.bool_)
            removed[list(cells)] = True
            labels = component_labels(self.neighbors, removed)
            self._labels[cells] = labels
        return bool(labels[start] >= 0 and labels[start] == labels[goal])

    def reachable(self, start: int, goal: int, rows: np.ndarray, index=None) -> bool:
        """Whether ``goal`` can be reached at all under the vertex and edge rows (a necessary
        condition for a path, decided by :func:`earliest_arrivals`)."""
        rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
        if index is None:
            index = index_constraints(rows, int(goal))[:3]
        first = earliest_arrivals(self.neighbors, int(start), rows, *index, INF_TIME - 1,
                                  np.array([int(goal)], dtype=np.int64))
        return bool(first[int(goal)] < INF_TIME)

    def earliest_arrival(self, start: int, target: int, rows: np.ndarray, upper: int = INF_TIME,
                         deadline: Deadline | None = None) -> tuple[str, int, int, int]:
        """Earliest time an agent at ``start`` can be at ``target`` (not necessarily to stay)
        under the vertex and edge constraints among ``rows``; others are ignored (a relaxation,
        so the answer is a lower bound for the full constraint set).

        Returns ``(status, time, generated, expanded)``: status ``"found"``, ``"no_path"`` (time
        is ``upper``: not reachable before ``upper``), ``"timeout"`` or ``"node_limit"``.
        """
        rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
        rows = np.ascontiguousarray(rows[(rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE)])
        slot_cell, slot_first, nxt, _, _, horizon, pos_cell = index_constraints(rows, -1)
        length_max = upper - 1 if upper < INF_TIME else INF_TIME
        h = self.instance.grid.distances(int(target))
        status, node = self._run(h, int(start), int(target), -1, rows,
                                 (slot_cell, slot_first, nxt), 0, length_max, int(horizon),
                                 pos_cell, self.empty_table, deadline)
        gen, exp = int(self._meta[_GENERATED]), int(self._meta[_EXPANDED])
        if status == "found":
            return status, int(self._nodes[node, _T]), gen, exp
        return status, int(upper), gen, exp

    def _run(self, h, src, goal, me, rows, index, earliest, length_max, horizon, pos_cell,
             table, deadline) -> tuple[str, int]:
        slot_cell, slot_first, nxt = index
        self._next_stamp()
        meta = self._meta
        meta[:] = 0
        meta[_STAMP] = self._stamp
        while True:
            status = astar_run(self.neighbors, h, src, goal, me, rows, slot_cell, slot_first,
                               nxt, earliest, length_max, horizon, pos_cell, table.start,
                               table.data, table.goal_time, table.goal_agent, self._nodes,
                               self._heap, self._hkeys, self._hvals, self._hstamp, meta,
                               self.chunk, self.tie_budget)
            if status == FOUND:
                return "found", int(meta[_RESULT])
            if status == NO_PATH:
                return "no_path", -1
            if status == NEED_NODES:
                if self._nodes.shape[0] >= self.max_nodes:
                    return "node_limit", -1
                self._grow_nodes()
            elif status == NEED_HASH:
                self._grow_hash()
            if deadline is not None and deadline.expired():
                return "timeout", -1

    # -- workspace management -------------------------------------------------------------------
    def _next_stamp(self) -> None:
        self._stamp += 1
        if self._stamp >= np.iinfo(np.int32).max:
            self._hstamp[:] = 0
            self._stamp = 1

    def _grow_nodes(self) -> None:
        size = self._nodes.shape[0] * 2
        nodes = np.empty((size, _NODE_FIELDS), dtype=np.int32)
        nodes[: self._nodes.shape[0]] = self._nodes
        heap = np.empty(size, dtype=np.int32)
        heap[: self._heap.shape[0]] = self._heap
        self._nodes, self._heap = nodes, heap

    def _grow_hash(self) -> None:
        size = self._hkeys.shape[0] * 2
        keys = np.empty(size, dtype=np.int64)
        vals = np.empty(size, dtype=np.int32)
        stamps = np.zeros(size, dtype=np.int32)
        _rehash(self._hkeys, self._hvals, self._hstamp, self._stamp, keys, vals, stamps)
        self._hkeys, self._hvals, self._hstamp = keys, vals, stamps
