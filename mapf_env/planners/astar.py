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

Modules: the kernels live in :mod:`mapf_env.planners.kernels` (``constraint_index``: the
constraint rows compiled per cell; ``arrivals``: earliest arrivals; ``occupancy``: the
conflict-avoidance table; ``nodes``: node pool, open list, hash table; ``spacetime``: the search).
This module is the Python driver and re-exports the names other modules use.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mapf_env.core.distance import component_labels
from mapf_env.core.instance import Instance
from mapf_env.planners.base import Deadline
from mapf_env.planners.constraints import EDGE, INF_TIME, VERTEX
from mapf_env.planners.kernels.arrivals import earliest_arrivals
from mapf_env.planners.kernels.constraint_index import blocked, index_constraints
from mapf_env.planners.kernels.nodes import (
    EXPANDED,
    GENERATED,
    META,
    NODE_FIELDS,
    RESULT,
    STAMP,
    rehash,
)
from mapf_env.planners.kernels.occupancy import OccupancyTable
from mapf_env.planners.kernels.spacetime import (
    FOUND,
    NEED_HASH,
    NEED_NODES,
    NO_PATH,
    astar_run,
    extract_path,
)

__all__ = ["LowLevelResult", "OccupancyTable", "SpaceTimeAStar", "component_labels",
           "earliest_arrivals", "index_constraints"]

_blocked = blocked  # the name mdd.py imports

_STAMP_MAX = int(np.iinfo(np.int32).max)  # hash-slot stamps are int32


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
        self._nodes = np.empty((1 << 12, NODE_FIELDS), dtype=np.int32)
        self._heap = np.empty(1 << 12, dtype=np.int32)
        self._hkeys = np.empty(1 << 13, dtype=np.int64)
        self._hvals = np.empty(1 << 13, dtype=np.int32)
        self._hstamp = np.zeros(1 << 13, dtype=np.int32)
        self._meta = np.zeros(META, dtype=np.int64)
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
        return LowLevelResult(status, path, int(self._meta[GENERATED]),
                              int(self._meta[EXPANDED]))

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

    def _run(self, h, src, goal, me, rows, index, earliest, length_max, horizon, pos_cell,
             table, deadline) -> tuple[str, int]:
        slot_cell, slot_first, nxt = index
        self._next_stamp()
        meta = self._meta
        meta[:] = 0
        meta[STAMP] = self._stamp
        while True:
            status = astar_run(self.neighbors, h, src, goal, me, rows, slot_cell, slot_first,
                               nxt, earliest, length_max, horizon, pos_cell, table.start,
                               table.data, table.goal_time, table.goal_agent, self._nodes,
                               self._heap, self._hkeys, self._hvals, self._hstamp, meta,
                               self.chunk, self.tie_budget)
            if status == FOUND:
                return "found", int(meta[RESULT])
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
        if self._stamp >= _STAMP_MAX:
            self._hstamp[:] = 0
            self._stamp = 1

    def _grow_nodes(self) -> None:
        size = self._nodes.shape[0] * 2
        nodes = np.empty((size, NODE_FIELDS), dtype=np.int32)
        nodes[: self._nodes.shape[0]] = self._nodes
        heap = np.empty(size, dtype=np.int32)
        heap[: self._heap.shape[0]] = self._heap
        self._nodes, self._heap = nodes, heap

    def _grow_hash(self) -> None:
        size = self._hkeys.shape[0] * 2
        keys = np.empty(size, dtype=np.int64)
        vals = np.empty(size, dtype=np.int32)
        stamps = np.zeros(size, dtype=np.int32)
        rehash(self._hkeys, self._hvals, self._hstamp, self._stamp, keys, vals, stamps)
        self._hkeys, self._hvals, self._hstamp = keys, vals, stamps
