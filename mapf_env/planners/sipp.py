"""Safe-interval path planning (SIPP, Phillips & Likhachev 2011) against fixed paths.

The single-agent search behind prioritized planning and PBS. The other agents' paths are fixed
(:mod:`mapf_env.planners.reservation`): *hard* paths (higher priority) must be avoided, *soft*
paths are allowed but collisions with them are counted and minimised as a tie-breaker.

A search state is a cell together with one of its *safe intervals*: a maximal time range in which
no hard path occupies the cell. The search keeps, per state, the earliest arrival time found
(ties: fewer soft collisions) - arriving earlier is never worse, since the agent may wait in the
cell until the interval ends. Moves are unit-time 4-connected steps; a move that would swap cells
with a hard agent is forbidden (the arrival is delayed within the interval instead).

Goal handling: a hard agent that has finished sits on its goal forever, so its last cell is
blocked to infinity. The planned agent may only *finish* at its goal at a time ``t`` at or after
the goal's *holding time* - the end of the last hard reservation of the goal - so no hard agent
enters the goal after the agent has stopped there; if a hard agent finishes on the goal, there is
no path. The heuristic is ``f = max(t + dist(cell, goal), holding time)``, which is consistent.

Order of expansion: smallest ``f``, then fewest soft collisions, then smallest distance to goal,
then the most recently generated node. The path returned is therefore shortest (finishes at the
earliest possible time) and, among the ones the search distinguishes, has fewest collisions with
the soft paths. It has no trailing waits.

Time limit: the package's one deadline scheme (:class:`~mapf_env.planners.base.Deadline`, as the
space-time A*): the kernel is resumable, its state lives in the workspace, and it pauses after
every :data:`CHUNK` expansions so that the driver can look at the deadline (and its cancel scope);
a node budget bounds memory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np

from mapf_env.core.heap import heap_pop, heap_push
from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline
from mapf_env.planners.kernels.intervals import (
    C_IV_FIRST,
    C_IV_NUM,
    C_STAMP,
    CELL_FIELDS,
    load_cell,
    moves_into,
    soft_stays,
)
from mapf_env.planners.reservation import (
    E_AGENT,
    E_B,
    E_KIND,
    E_NEXT,
    INF_TIME,
    KIND_STAY,
    ROLE_HARD,
    ROLE_SOFT,
    PathTable,
)

__all__ = ["SIPP", "SippResult", "SippWorkspace", "sipp_search", "SIPP_FOUND", "SIPP_NO_PATH",
           "SIPP_TIMEOUT", "SIPP_NODE_LIMIT"]

SIPP_FOUND = 0
SIPP_NO_PATH = 1
SIPP_TIMEOUT = 2   # decided by the driver between kernel calls
SIPP_NODE_LIMIT = 3
_PAUSED = 4
_STATUS_NAMES = ("found", "no_path", "timeout", "node_limit")

_FIELD_BITS = 21
_FIELD_MAX = (1 << _FIELD_BITS) - 1
#: Expansions per kernel call between deadline checks (the kernel is resumable, as A*'s).
CHUNK = 1024

# node pool columns
_CELL, _IV, _T, _CONF, _PARENT = 0, 1, 2, 3, 4


@nb.njit(cache=True, nogil=True)
def _key(f, conflicts, h):
    """Heap key ordering by ``f``, then soft collisions, then ``h`` (21 bits each, saturated).

    The explicit int64 keeps the shifts exact for int32 inputs, also with the JIT disabled.
    """
    return ((np.int64(min(f, _FIELD_MAX)) << (2 * _FIELD_BITS))
            | (np.int64(min(conflicts, _FIELD_MAX)) << _FIELD_BITS)
            | np.int64(min(h, _FIELD_MAX)))


@nb.njit(cache=True, nogil=True)
def _reconstruct(pool, goal_node):
    length = pool[goal_node, _T] + 1
    path = np.empty(length, dtype=np.int32)
    cur = goal_node
    while True:
        t = pool[cur, _T]
        path[t] = pool[cur, _CELL]
        parent = pool[cur, _PARENT]
        if parent < 0:
            break
        for k in range(pool[parent, _T] + 1, t):
            path[k] = pool[parent, _CELL]
        cur = parent
    return path


# meta slots of a (resumable) search: what must survive between kernel calls
_M_STARTED, _M_SIZE, _M_GENERATED, _M_EXPANDED, _M_NUM_IV, _M_NUM_COMPACT, _M_HOLDING, \
    _M_RESULT = range(8)
META_FIELDS = 8


@nb.njit(cache=True, nogil=True)
def sipp_search(neighbors, h, start, goal, ent, head, role, cells, stamp, iv_lo, iv_hi, iv_best,
                compact, scratch, pool, heap_keys, heap_nodes, meta, budget, max_nodes):
    """Run (or resume) SIPP from ``start`` to ``goal`` against the hard and soft paths of a
    reservation table, for at most ``budget`` expansions.

    Args:
        neighbors: ``(cells, 5)`` int32 neighbour table (column 0 = wait, ignored here).
        h: ``(cells,)`` int32 BFS distance to ``goal``.
        ent, head, role: the :class:`~.reservation.PathTable` arrays and a role per agent.
        cells .. scratch, stamp: a :class:`SippWorkspace`'s arrays and a fresh stamp.
        pool, heap_keys, heap_nodes: the node pool ``(n, 5)`` int32 and the open list (grown
            here when full, so the arrays to keep are the ones returned).
        meta: int64 ``(META_FIELDS,)``, zero for a fresh search; the search's counters and
            state between calls.
        budget: expansions in this call; max_nodes: generated-node budget of the search.

    Returns:
        ``(status, pool, heap_keys, heap_nodes)``: status ``SIPP_FOUND`` (the goal node in
        ``meta[_M_RESULT]``), ``SIPP_NO_PATH``, ``SIPP_NODE_LIMIT`` or ``_PAUSED`` (call again
        with the returned arrays to resume). The caller checks its deadline between calls.
    """
    if meta[_M_STARTED] == 0:
        meta[_M_STARTED] = 1
        holding = 0
        e = head[goal]
        while e >= 0:
            if ent[e, E_KIND] == KIND_STAY and role[ent[e, E_AGENT]] == ROLE_HARD:
                if ent[e, E_B] >= INF_TIME:  # a higher-priority agent ends on this goal
                    return SIPP_NO_PATH, pool, heap_keys, heap_nodes
                holding = max(holding, ent[e, E_B])
            e = ent[e, E_NEXT]
        num_iv, num_compact = load_cell(start, ent, head, role, cells, stamp, iv_lo, iv_hi,
                                         iv_best, np.int64(0), compact, np.int64(0), scratch)
        if num_iv == 0 or iv_lo[0] > 0:
            return SIPP_NO_PATH, pool, heap_keys, heap_nodes
        pool[0, _CELL] = start
        pool[0, _IV] = 0
        pool[0, _T] = 0
        pool[0, _CONF] = 0
        pool[0, _PARENT] = -1
        iv_best[0] = 0
        meta[_M_SIZE] = heap_push(heap_keys, heap_nodes, np.int64(0),
                                  _key(max(h[start], holding), np.int64(0), h[start]),
                                  np.int64(0))
        meta[_M_GENERATED] = 1
        meta[_M_NUM_IV] = num_iv
        meta[_M_NUM_COMPACT] = num_compact
        meta[_M_HOLDING] = holding
    size = meta[_M_SIZE]
    generated = meta[_M_GENERATED]
    expanded = meta[_M_EXPANDED]
    num_iv = meta[_M_NUM_IV]
    num_compact = meta[_M_NUM_COMPACT]
    holding = meta[_M_HOLDING]
    cap = pool.shape[0]
    steps = 0

    while size > 0:
        if steps >= budget:
            meta[_M_SIZE] = size
            meta[_M_GENERATED] = generated
            meta[_M_EXPANDED] = expanded
            meta[_M_NUM_IV] = num_iv
            meta[_M_NUM_COMPACT] = num_compact
            return _PAUSED, pool, heap_keys, heap_nodes
        node, size = heap_pop(heap_keys, heap_nodes, size)
        iv = pool[node, _IV]
        if iv_best[iv] != node:
            continue  # superseded by an earlier arrival in the same safe interval
        expanded += 1
        steps += 1
        x = pool[node, _CELL]
        t = pool[node, _T]
        conf = pool[node, _CONF]
        if x == goal and t >= holding:
            meta[_M_GENERATED] = generated
            meta[_M_EXPANDED] = expanded
            meta[_M_RESULT] = node
            return SIPP_FOUND, pool, heap_keys, heap_nodes
        x_end = iv_hi[iv]  # the agent may stay in x up to step x_end - 1
        for action in range(1, neighbors.shape[1]):
            y = neighbors[x, action]
            if y < 0:
                continue
            if cells[y, C_STAMP] != stamp:
                num_iv, num_compact = load_cell(np.int64(y), ent, head, role, cells, stamp,
                                                 iv_lo, iv_hi,
                                                 iv_best, num_iv, compact, num_compact,
                                                 scratch)
            first_iv = cells[y, C_IV_FIRST]
            for j in range(first_iv, first_iv + cells[y, C_IV_NUM]):
                y_lo = iv_lo[j]
                y_hi = iv_hi[j]
                if y_hi <= t + 1:
                    continue
                if y_lo > x_end:
                    break
                arrive = max(t + 1, y_lo)
                latest = min(x_end, y_hi - 1)
                while arrive <= latest and moves_into(cells, compact, x, np.bool_(True), arrive, y) > 0:
                    arrive += 1  # a hard agent comes the other way: wait a step
                if arrive > latest:
                    continue
                new_conf = (conf + soft_stays(cells, compact, x, t + 1, arrive - 1)
                            + soft_stays(cells, compact, y, arrive, arrive)
                            + moves_into(cells, compact, x, np.bool_(False), arrive, y))
                best = iv_best[j]
                if best >= 0 and (pool[best, _T] < arrive
                                  or (pool[best, _T] == arrive and pool[best, _CONF] <= new_conf)):
                    continue
                if generated >= max_nodes:
                    meta[_M_GENERATED] = generated
                    meta[_M_EXPANDED] = expanded
                    return SIPP_NODE_LIMIT, pool, heap_keys, heap_nodes
                if generated == cap:
                    # element loops, not slice assignments: numba would compile the shape
                    # check's error message (string formatting) into the kernel, seconds of a
                    # fresh install's first run
                    cap *= 2
                    grown = np.empty((cap, 5), dtype=np.int32)
                    for k in range(generated):
                        for c in range(5):
                            grown[k, c] = pool[k, c]
                    pool = grown
                    grown_keys = np.empty(cap, dtype=np.int64)
                    grown_nodes = np.empty(cap, dtype=np.int32)
                    for k in range(size):
                        grown_keys[k] = heap_keys[k]
                        grown_nodes[k] = heap_nodes[k]
                    heap_keys = grown_keys
                    heap_nodes = grown_nodes
                new = generated
                generated += 1
                pool[new, _CELL] = y
                pool[new, _IV] = j
                pool[new, _T] = arrive
                pool[new, _CONF] = new_conf
                pool[new, _PARENT] = node
                iv_best[j] = new
                f = max(arrive + h[y], holding)
                size = heap_push(heap_keys, heap_nodes, size, _key(f, new_conf, h[y]), new)
    meta[_M_GENERATED] = generated
    meta[_M_EXPANDED] = expanded
    return SIPP_NO_PATH, pool, heap_keys, heap_nodes


@dataclass(frozen=True)
class SippResult:
    """Outcome of one SIPP call.

    Attributes:
        status: ``"found"``, ``"no_path"`` (no path avoids the hard paths), ``"timeout"`` or
            ``"node_limit"``.
        path: int32 cells start .. goal (no trailing waits), or None.
        generated, expanded: low-level node counts.
        conflicts: soft collisions along the path (0 unless found).
    """

    status: str
    path: np.ndarray | None
    generated: int
    expanded: int
    conflicts: int

    @property
    def found(self) -> bool:
        return self.status == "found"


class SippWorkspace:
    """Scratch arrays of SIPP, reused across calls.

    ``cells`` holds per-cell bookkeeping, valid for the call whose stamp it carries (so nothing
    is cleared between calls); the interval pool and the compact reservation pool are sized
    for the table being searched.
    """

    __slots__ = ("stamp", "cells", "iv_lo", "iv_hi", "iv_best", "compact", "scratch", "pool",
                 "heap_keys", "heap_nodes", "meta")

    def __init__(self, num_cells: int) -> None:
        self.stamp = 0
        # the node pool and open list of a search (grown by the kernel, kept between calls)
        self.pool = np.empty((1024, 5), dtype=np.int32)
        self.heap_keys = np.empty(1024, dtype=np.int64)
        self.heap_nodes = np.empty(1024, dtype=np.int32)
        self.meta = np.zeros(META_FIELDS, dtype=np.int64)
        self.cells = np.zeros((num_cells, CELL_FIELDS), dtype=np.int32)
        self.iv_lo = self.iv_hi = self.iv_best = np.zeros(0, dtype=np.int32)
        self.compact = np.zeros((0, 2), dtype=np.int32)
        self.scratch = np.zeros((4, 0), dtype=np.int32)
        self._reserve(0)

    def _reserve(self, entries: int) -> None:
        # every cell has at most one safe interval more than it has hard stays
        intervals = entries + self.cells.shape[0] + 1
        if self.iv_lo.shape[0] < intervals:
            size = max(intervals, 2 * self.iv_lo.shape[0])
            self.iv_lo = np.empty(size, dtype=np.int32)
            self.iv_hi = np.empty(size, dtype=np.int32)
            self.iv_best = np.empty(size, dtype=np.int32)
        if self.compact.shape[0] < entries + 1:
            size = max(entries + 1, 2 * self.compact.shape[0])
            self.compact = np.empty((size, 2), dtype=np.int32)
            self.scratch = np.empty((4, size), dtype=np.int32)

    def prepare(self, table: PathTable) -> int:
        """Size the pools for ``table`` and return a fresh stamp."""
        self._reserve(table.num_entries)
        if self.stamp >= np.iinfo(np.int32).max - 1:
            self.cells[:, C_STAMP] = 0
            self.stamp = 0
        self.stamp += 1
        return self.stamp


class SIPP:
    """SIPP for the agents of one :class:`~mapf_env.core.instance.Instance`.

    Holds the instance's neighbour table, its distance tables and a scratch workspace, so calls
    allocate little. Not thread-safe (one workspace).

    Args:
        instance: the MAPF instance; agent ``k`` plans from ``starts[k]`` to ``goals[k]``.
        max_nodes: default generated-node budget per call.
    """

    def __init__(self, instance: Instance, *, max_nodes: int = 10_000_000) -> None:
        self.instance = instance
        self.neighbors = instance.grid.neighbors
        self.heuristics = instance.heuristics()
        self.max_nodes = int(max_nodes)
        self.workspace = SippWorkspace(instance.grid.num_cells)

    def plan(self, agent: int, table: PathTable, role: np.ndarray, *,
             deadline: Deadline | float | None = None,
             max_nodes: int | None = None) -> SippResult:
        """Plan ``agent`` against the paths in ``table``; ``role[k]`` (int8) says how agent
        ``k``'s path counts: 0 ignored, 1 hard (avoid), 2 soft (avoid if free).

        ``deadline``: a :class:`~mapf_env.planners.base.Deadline` (its cancel scope included),
        or an absolute ``time.perf_counter()`` value, or None. It is looked at before the search
        and after every :data:`CHUNK` expansions (the kernel pauses and resumes, as A*'s does).
        """
        if role.dtype != np.int8 or role.shape != (table.num_agents,):
            raise PlannerError(f"expected an int8 role per table agent, shape ({table.num_agents},),"
                               f" found {role.dtype} {role.shape}")
        if isinstance(deadline, (int, float)):
            deadline = None if deadline == math.inf else Deadline.until(float(deadline))
        ws = self.workspace
        stamp = ws.prepare(table)
        meta = ws.meta
        meta[:] = 0
        limit = np.int64(self.max_nodes if max_nodes is None else max_nodes)
        status = _PAUSED
        while status == _PAUSED:
            if deadline is not None and deadline.expired():
                status = SIPP_TIMEOUT
                break
            status, ws.pool, ws.heap_keys, ws.heap_nodes = sipp_search(
                self.neighbors, self.heuristics[agent], np.int64(self.instance.starts[agent]),
                np.int64(self.instance.goals[agent]), table.ent, table.head, role, ws.cells,
                np.int32(stamp), ws.iv_lo, ws.iv_hi, ws.iv_best, ws.compact, ws.scratch,
                ws.pool, ws.heap_keys, ws.heap_nodes, meta, np.int64(CHUNK), limit)
        path = None
        conflicts = 0
        if status == SIPP_FOUND:
            node = int(meta[_M_RESULT])
            path = _reconstruct(ws.pool, node)
            conflicts = int(ws.pool[node, _CONF])
        return SippResult(_STATUS_NAMES[status], path, int(meta[_M_GENERATED]),
                          int(meta[_M_EXPANDED]), conflicts)

    def plan_against(self, agent: int, hard: Sequence[np.ndarray] = (),
                     soft: Sequence[np.ndarray] = (), *,
                     deadline: Deadline | float | None = None,
                     max_nodes: int | None = None) -> SippResult:
        """Plan ``agent`` avoiding the ``hard`` paths, preferring to avoid the ``soft`` ones.

        The paths go into a one-off table (planners keep a :class:`~.reservation.PathTable`
        instead); ``agent`` only selects the start, goal and heuristic from the instance.
        """
        paths = list(hard) + list(soft)
        table = PathTable(self.instance.grid.num_cells, len(paths),
                          capacity=2 * sum(len(p) for p in paths) + 16)
        for k, path in enumerate(paths):
            table.set_path(k, np.asarray(path, dtype=np.int32))
        role = np.full(len(paths), ROLE_SOFT, dtype=np.int8)
        role[: len(hard)] = ROLE_HARD
        return self.plan(agent, table, role, deadline=deadline, max_nodes=max_nodes)

