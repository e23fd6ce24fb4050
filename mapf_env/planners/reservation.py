"""A reservation table of fixed paths, for SIPP (prioritized planning and PBS).

The table stores every agent's current path as per-cell entries in intrusive linked lists (numba
arrays, no typed containers), so replacing one agent's path costs O(its length) and a search only
reads the cells it visits:

* a *stay* entry ``(cell, t0, t1)``: the agent occupies ``cell`` at every step ``t0 <= t < t1``.
  A path ends at its owner's goal and the owner rests there forever, so the last stay of a path
  has ``t1 = INF_TIME``;
* a *move* entry ``(cell, t, source)``: the agent enters ``cell`` at step ``t`` from ``source``
  (for swap conflicts: moving from ``cell`` to ``source`` arriving at ``t`` exchanges cells).

Which paths a search must avoid is decided per call by a *role* per agent:

* :data:`ROLE_IGNORE` - invisible (the planned agent itself, or agents to disregard);
* :data:`ROLE_HARD` - higher priority: its cells and moves are forbidden;
* :data:`ROLE_SOFT` - conflict avoidance: allowed, but collisions with it are counted and the
  search prefers, among paths of equal length, one with few of them.

The same table answers "which agents does this path collide with" (:meth:`PathTable.colliding`),
the conflict detection of PBS, in O(path length x entries per visited cell).

A *windowed* table (``window=w``, RHCR) keeps only steps ``0 .. w`` of every path: a path
shorter than that rests at its last cell until ``w``, and nothing is stored after ``w`` (the
last stay ends at ``w + 1``), so a search against it avoids the others only within the window
and collisions are reported only at steps ``t <= w``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

INF_TIME = np.int32(1 << 30)

ROLE_IGNORE = np.int8(0)
ROLE_HARD = np.int8(1)
ROLE_SOFT = np.int8(2)

KIND_STAY = 0
KIND_MOVE = 1

# entry columns
E_CELL, E_KIND, E_A, E_B, E_AGENT, E_PREV, E_NEXT, E_OWNER_NEXT = range(8)
ENTRY_FIELDS = 8


@nb.njit(cache=True, nogil=True)
def _remove_agent(ent, head, agent_head, free_stack, meta, agent):
    e = agent_head[agent]
    while e >= 0:
        owner_next = ent[e, E_OWNER_NEXT]
        prev = ent[e, E_PREV]
        nxt = ent[e, E_NEXT]
        if prev >= 0:
            ent[prev, E_NEXT] = nxt
        else:
            head[ent[e, E_CELL]] = nxt
        if nxt >= 0:
            ent[nxt, E_PREV] = prev
        free_stack[meta[0]] = e
        meta[0] += 1
        e = owner_next
    agent_head[agent] = -1


@nb.njit(cache=True, nogil=True)
def _push_entry(ent, head, agent_head, free_stack, meta, agent, cell, kind, a, b):
    meta[0] -= 1
    e = free_stack[meta[0]]
    ent[e, E_CELL] = cell
    ent[e, E_KIND] = kind
    ent[e, E_A] = a
    ent[e, E_B] = b
    ent[e, E_AGENT] = agent
    ent[e, E_PREV] = -1
    first = head[cell]
    ent[e, E_NEXT] = first
    if first >= 0:
        ent[first, E_PREV] = e
    head[cell] = e
    ent[e, E_OWNER_NEXT] = agent_head[agent]
    agent_head[agent] = e


@nb.njit(cache=True, nogil=True)
def _set_path(ent, head, agent_head, free_stack, meta, agent, path, end_time):
    """Replace ``agent``'s entries by those of ``path`` (the caller ensures free capacity); the
    last stay lasts until ``end_time`` (INF_TIME, or ``w + 1`` in a windowed table)."""
    _remove_agent(ent, head, agent_head, free_stack, meta, agent)
    length = path.shape[0]
    i = 0
    while i < length:
        cell = path[i]
        j = i
        while j + 1 < length and path[j + 1] == cell:
            j += 1
        end = j + 1 if j + 1 < length else end_time
        _push_entry(ent, head, agent_head, free_stack, meta, agent, np.int64(cell),
                    np.int64(KIND_STAY), np.int64(i), np.int64(end))
        if j + 1 < length:
            _push_entry(ent, head, agent_head, free_stack, meta, agent, np.int64(path[j + 1]),
                        np.int64(KIND_MOVE), np.int64(j + 1), np.int64(cell))
        i = j + 1


@nb.njit(cache=True, nogil=True)
def colliding_agents(path, ent, head, mask, out):
    """Set ``out[k] = True`` for every agent ``k`` with ``mask[k]`` whose path collides with
    ``path`` (vertex or swap; both agents rest at their last cells afterwards)."""
    last = path.shape[0] - 1
    for t in range(last + 1):
        cell = path[t]
        e = head[cell]
        while e >= 0:
            agent = ent[e, E_AGENT]
            if mask[agent] and not out[agent]:
                if ent[e, E_KIND] == KIND_STAY:
                    # at the last step the agent stays forever: any later stay collides
                    if ent[e, E_B] > t and (t == last or ent[e, E_A] <= t):
                        out[agent] = True
                elif t < last and ent[e, E_A] == t + 1 and ent[e, E_B] == path[t + 1]:
                    out[agent] = True
            e = ent[e, E_NEXT]


class PathTable:
    """The current path of every agent as a reservation table (see the module docstring).

    Args:
        num_cells: cells of the map (flat ids ``0 .. num_cells - 1``).
        num_agents: agents ``0 .. num_agents - 1``.
        capacity: initial number of entries (grows as needed).
        window: None, or ``w``: keep only steps ``0 .. w`` of every path (module docstring).
    """

    def __init__(self, num_cells: int, num_agents: int, capacity: int = 4096,
                 window: int | None = None) -> None:
        capacity = max(int(capacity), 16)
        self.window = None if window is None else int(window)
        self._end = INF_TIME if window is None else np.int32(int(window) + 1)
        self.num_cells = int(num_cells)
        self.num_agents = int(num_agents)
        self.ent = np.zeros((capacity, ENTRY_FIELDS), dtype=np.int32)
        self.head = np.full(self.num_cells, -1, dtype=np.int32)
        self.agent_head = np.full(self.num_agents, -1, dtype=np.int32)
        self.free_stack = np.arange(capacity - 1, -1, -1, dtype=np.int32)
        self.meta = np.array([capacity], dtype=np.int64)  # [number of free entries]
        self.paths: list[np.ndarray | None] = [None] * self.num_agents

    @property
    def capacity(self) -> int:
        return int(self.ent.shape[0])

    @property
    def num_entries(self) -> int:
        """Entries in use."""
        return self.capacity - int(self.meta[0])

    def _reserve(self, extra: int) -> None:
        if int(self.meta[0]) >= extra:
            return
        old = self.capacity
        new = max(2 * old, old + extra - int(self.meta[0]) + 16)
        ent = np.zeros((new, ENTRY_FIELDS), dtype=np.int32)
        ent[:old] = self.ent
        free = np.empty(new, dtype=np.int32)
        num_free = int(self.meta[0])
        free[:num_free] = self.free_stack[:num_free]
        free[num_free:num_free + new - old] = np.arange(new - 1, old - 1, -1, dtype=np.int32)
        self.ent, self.free_stack = ent, free
        self.meta[0] = num_free + new - old

    def set_path(self, agent: int, path: np.ndarray | None) -> None:
        """Make ``path`` (int32 cells, or None to remove) the path of ``agent``."""
        if path is self.paths[agent]:
            return
        if path is None:
            _remove_agent(self.ent, self.head, self.agent_head, self.free_stack, self.meta,
                          agent)
            self.paths[agent] = None
            return
        cells = np.ascontiguousarray(self._windowed(path), dtype=np.int32)
        self._reserve(2 * len(cells))
        _set_path(self.ent, self.head, self.agent_head, self.free_stack, self.meta, agent, cells,
                  self._end)
        self.paths[agent] = path  # the caller's object: sync() compares identities

    def _windowed(self, path: np.ndarray) -> np.ndarray:
        """Steps ``0 .. w`` of ``path`` in a windowed table (a path's cell at step ``w`` then
        "rests" there, which within the window is where it is), else all of it."""
        w = self.window
        return path if w is None or len(path) <= w + 1 else path[:w + 1]

    def sync(self, paths: Sequence[np.ndarray | None]) -> None:
        """Load ``paths`` (one per agent), rewriting only agents whose path object changed."""
        current = self.paths
        for agent, path in enumerate(paths):
            if path is not current[agent]:
                self.set_path(agent, path)

    def colliding(self, path: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Agents (ascending ids, among ``mask``) whose stored paths collide with ``path``."""
        out = np.zeros(self.num_agents, dtype=np.bool_)
        colliding_agents(np.ascontiguousarray(self._windowed(path), dtype=np.int32), self.ent,
                         self.head, mask, out)
        return np.flatnonzero(out)

    def colliding_pairs(self) -> list[tuple[int, int]]:
        """All colliding pairs ``(a, b)``, ``a < b``, in lexicographic order."""
        pairs: list[tuple[int, int]] = []
        mask = np.ones(self.num_agents, dtype=np.bool_)
        for a, path in enumerate(self.paths):
            mask[a] = False
            if path is not None:
                pairs.extend((a, int(b)) for b in self.colliding(path, mask))
        return pairs
