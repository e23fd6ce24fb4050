"""Breadth-first distance tables over the 4-connected grid (numba kernels).

A distance table holds, for every flat cell id, the number of unit moves to a source cell
(:data:`~mapf_env.types.UNREACHABLE` where there is no path, and for blocked cells). Moves are
symmetric on a 4-connected grid, so the table from a goal is also the table *to* that goal: the
exact single-agent cost-to-go that the env's observations, the planners' heuristics and the
instance validation all share.

Three ways to hold many tables:

* :meth:`GridMap.distance_matrix <mapf_env.core.grid.GridMap.distance_matrix>` and
  :meth:`Instance.heuristics <mapf_env.core.instance.Instance.heuristics>`: int32 rows with
  :data:`~mapf_env.types.UNREACHABLE` (what CBS, SIPP and the observations read).
* :class:`DistanceRows`: a *compact* store for thousands of agents (PIBT, LaCAM, the PIBT
  policy): rows of the narrowest type that holds every distance of the grid (uint16 while the
  grid has at most 65,535 cells, int32 otherwise; the sentinel :attr:`DistanceRows.unreachable`
  is the type's largest value), filled in place by one numba call per batch, and refilled only
  for rows whose source changed. Numba kernels index ``table[row, cell]`` directly and compare
  with ``unreachable`` (passed as an argument), never with ``UNREACHABLE``.
* :class:`GoalRows`: a :class:`DistanceRows` whose slots are shared by the agents with the same
  goal and kept as a cache after release (what the PIBT policy holds), filled within an optional
  per-call budget.

Rows are filled by :func:`bfs_fill_rows_grid` (one move byte per cell) on the package's grids and
by the table-driven :func:`bfs_fill_rows` otherwise; a large batch is split over
:func:`fill_threads` threads. Every way gives the same distances (tests against a naive BFS).
"""

from __future__ import annotations

import os
import threading

import numba as nb
import numpy as np

from mapf_env.types import UNREACHABLE


@nb.njit(cache=True, nogil=True)
def _bfs_row(neighbors: np.ndarray, source, row: np.ndarray, unreachable, queue: np.ndarray) -> None:
    """The one BFS: ``row`` gets the distances from ``source``, ``unreachable`` elsewhere
    (``queue``: (cells,) int32 scratch)."""
    for i in range(neighbors.shape[0]):
        row[i] = unreachable
    if neighbors[source, 0] < 0:
        return
    head = 0
    tail = 1
    row[source] = 0
    queue[0] = source
    while head < tail:
        cell = queue[head]
        head += 1
        next_dist = row[cell] + 1
        for action in range(1, neighbors.shape[1]):
            nxt = neighbors[cell, action]
            if nxt >= 0 and row[nxt] == unreachable:
                row[nxt] = next_dist
                queue[tail] = nxt
                tail += 1


@nb.njit(cache=True, nogil=True)
def bfs_fill(neighbors: np.ndarray, source: int, out: np.ndarray) -> None:
    """Write BFS distances from ``source`` into ``out`` (int32, one entry per cell)."""
    queue = np.empty(neighbors.shape[0], dtype=np.int32)
    _bfs_row(neighbors, source, out, UNREACHABLE, queue)


@nb.njit(cache=True, nogil=True)
def bfs_fill_many(neighbors: np.ndarray, sources: np.ndarray, out: np.ndarray) -> None:
    """Row ``k`` of ``out`` (shape ``(len(sources), cells)``) gets the distances from ``sources[k]``."""
    for k in range(sources.shape[0]):
        bfs_fill(neighbors, np.int64(sources[k]), out[k])


@nb.njit(cache=True, nogil=True)
def bfs_fill_rows(neighbors: np.ndarray, sources: np.ndarray, rows: np.ndarray,
                  out: np.ndarray, unreachable: int, queue: np.ndarray) -> None:
    """Row ``rows[k]`` of ``out`` gets the BFS distances from ``sources[k]`` (any integer dtype;
    ``unreachable`` for blocked and unreachable cells; ``queue`` is (cells,) int32 scratch)."""
    for k in range(sources.shape[0]):
        _bfs_row(neighbors, sources[k], out[rows[k]], unreachable, queue)


@nb.njit(cache=True, nogil=True)
def bfs_fill_rows_grid(moves: np.ndarray, width: int, sources: np.ndarray, rows: np.ndarray,
                       out: np.ndarray, unreachable: int, queue: np.ndarray) -> None:
    """:func:`bfs_fill_rows` on a grid given by its move mask (:func:`grid_move_mask`): the
    neighbour of ``cell`` is ``cell -/+ width`` or ``cell -/+ 1``, read from one byte per cell
    instead of a 20-byte neighbour row (the same distances, about 30 % less time)."""
    for k in range(sources.shape[0]):
        row = out[rows[k]]
        for i in range(row.shape[0]):
            row[i] = unreachable
        source = sources[k]
        if (moves[source] & 16) == 0:   # a blocked source
            continue
        head = 0
        tail = 1
        row[source] = 0
        queue[0] = source
        while head < tail:
            cell = queue[head]
            head += 1
            next_dist = row[cell] + 1
            m = moves[cell]
            if m & 1:
                nxt = cell - width
                if row[nxt] == unreachable:
                    row[nxt] = next_dist
                    queue[tail] = nxt
                    tail += 1
            if m & 2:
                nxt = cell + width
                if row[nxt] == unreachable:
                    row[nxt] = next_dist
                    queue[tail] = nxt
                    tail += 1
            if m & 4:
                nxt = cell - 1
                if row[nxt] == unreachable:
                    row[nxt] = next_dist
                    queue[tail] = nxt
                    tail += 1
            if m & 8:
                nxt = cell + 1
                if row[nxt] == unreachable:
                    row[nxt] = next_dist
                    queue[tail] = nxt
                    tail += 1


def grid_move_mask(neighbors: np.ndarray) -> tuple[np.ndarray, int] | None:
    """``(moves, width)`` of a neighbour table in the grid layout (:data:`~mapf_env.types.MOVES`:
    up = ``cell - width``, down = ``cell + width``, left/right = ``cell -/+ 1``): ``moves[cell]``
    has bit ``a - 1`` set when move ``a`` (1-4) is allowed and bit 4 when the cell is free.
    None when the table does not follow that layout (then the table-driven BFS is used)."""
    nbr = np.asarray(neighbors)
    if nbr.ndim != 2 or nbr.shape[1] != 5 or nbr.shape[0] >= np.iinfo(np.int32).max:
        return None
    cells = np.arange(nbr.shape[0], dtype=np.int64)
    up = nbr[:, 1] >= 0
    widths = np.unique(cells[up] - nbr[up, 1])
    if widths.size > 1:
        return None
    width = int(widths[0]) if widths.size else nbr.shape[0] + 1
    for a, delta in ((1, -width), (2, width), (3, -1), (4, 1)):
        ok = nbr[:, a] >= 0
        if not np.array_equal(nbr[ok, a], cells[ok] + delta):
            return None
    moves = (nbr[:, 0] >= 0).astype(np.uint8) << 4
    for a in range(1, 5):
        moves |= (nbr[:, a] >= 0).astype(np.uint8) << (a - 1)
    return moves, width


def fill_threads() -> int:
    """Threads :class:`DistanceRows` fills a large batch of rows on: the CPUs this process may
    run on, at most ``numba.config.NUMBA_NUM_THREADS`` (``NUMBA_NUM_THREADS=1``: one)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, int(nb.config.NUMBA_NUM_THREADS)))


#: Rows below which one batch is filled on one thread (a thread costs more than a few rows).
THREAD_MIN_ROWS = 64


def compact_distance_dtype(num_cells: int) -> np.dtype:
    """The narrowest row type of :class:`DistanceRows` for a grid of ``num_cells`` cells: every
    distance is below the number of cells, and the type's largest value is the sentinel."""
    return np.dtype(np.uint16) if num_cells <= np.iinfo(np.uint16).max else np.dtype(np.int32)


class DistanceRows:
    """A store of BFS distance rows, one per slot (an agent), each to the slot's current source
    (its goal): ``table[r, cell]`` is the number of moves from ``cell`` to ``sources[r]``, or
    :attr:`unreachable` (blocked cell, other component). A slot with no source yet
    (``sources[r] == -1``) holds unspecified values: the table is allocated without being
    written, so its memory is touched once, by the BFS that fills it.

    Args:
        neighbors: ``GridMap.neighbors`` (the store keeps a reference).
        num_rows: number of slots.
        sources: optional initial sources (one per slot), filled at once.
        dtype: row type (default :func:`compact_distance_dtype`; ``np.int32`` gives rows whose
            sentinel equals :data:`~mapf_env.types.UNREACHABLE`).

    :meth:`assign` fills only the slots whose source changed, in one numba call. Memory:
    ``num_rows x cells x itemsize`` (4,000 agents on a 55,760-cell map: 446 MB in uint16 against
    892 MB as int32), allocated once.
    """

    __slots__ = ("neighbors", "table", "sources", "unreachable", "_queue", "_grid", "_queues")

    def __init__(self, neighbors: np.ndarray, num_rows: int, sources: np.ndarray | None = None,
                 *, dtype: np.dtype | type | None = None) -> None:
        num_cells = int(neighbors.shape[0])
        dt = compact_distance_dtype(num_cells) if dtype is None else np.dtype(dtype)
        if dt == np.int32:
            self.unreachable = int(UNREACHABLE)
        elif dt.kind in "iu" and np.iinfo(dt).max >= num_cells:
            self.unreachable = int(np.iinfo(dt).max)
        else:
            raise ValueError(f"expected an integer row type that holds {num_cells} cells, "
                             f"found {dt}")
        self.neighbors = neighbors
        self.table = np.empty((int(num_rows), num_cells), dtype=dt)
        self.sources = np.full(int(num_rows), -1, dtype=np.int32)
        self._queue = np.empty(num_cells, dtype=np.int32)
        self._grid = grid_move_mask(neighbors)
        self._queues: list[np.ndarray] = [self._queue]
        if sources is not None:
            self.assign(sources)

    @property
    def num_rows(self) -> int:
        return int(self.sources.shape[0])

    @property
    def nbytes(self) -> int:
        return int(self.table.nbytes)

    def assign(self, sources: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Set slot ``rows[k]``'s source to ``sources[k]`` (``rows`` default: all slots in
        order; distinct) and refill, in one numba call, the slots whose source changed.
        Returns the positions ``k`` (int64, ascending) whose slot was refilled."""
        sources = np.asarray(sources, dtype=np.int32).reshape(-1)
        if rows is None:
            if sources.shape[0] != self.num_rows:
                raise ValueError(f"expected {self.num_rows} sources, found {sources.shape[0]}")
            rows_arr = np.arange(self.num_rows, dtype=np.int64)
        else:
            rows_arr = np.asarray(rows, dtype=np.int64).reshape(-1)
        changed = np.flatnonzero(self.sources[rows_arr] != sources)
        if changed.size:
            slots = rows_arr[changed]
            self._fill(sources[changed], slots)
            self.sources[slots] = sources[changed]
        return changed

    def _fill(self, sources: np.ndarray, slots: np.ndarray) -> None:
        """BFS rows ``slots[k]`` from ``sources[k]``: the grid kernel when the table has the grid
        layout; a batch of :data:`THREAD_MIN_ROWS` or more split over :func:`fill_threads`
        threads (the kernels release the GIL; each row is one BFS, so the result does not
        depend on the split)."""
        sources = np.ascontiguousarray(sources, dtype=np.int32)
        slots = np.ascontiguousarray(slots, dtype=np.int64)
        threads = min(fill_threads(), max(1, slots.shape[0] // (THREAD_MIN_ROWS // 2)))
        if threads <= 1 or slots.shape[0] < THREAD_MIN_ROWS:
            self._fill_part(sources, slots, self._queue)
            return
        while len(self._queues) < threads:
            self._queues.append(np.empty_like(self._queue))
        workers = [threading.Thread(target=self._fill_part,
                                    args=(sources[t::threads], slots[t::threads], self._queues[t]))
                   for t in range(1, threads)]
        for w in workers:
            w.start()
        self._fill_part(sources[0::threads], slots[0::threads], self._queue)
        for w in workers:
            w.join()

    def _fill_part(self, sources: np.ndarray, slots: np.ndarray, queue: np.ndarray) -> None:
        if self._grid is not None:
            bfs_fill_rows_grid(self._grid[0], self._grid[1], sources, slots, self.table,
                               self.unreachable, queue)
        else:
            bfs_fill_rows(self.neighbors, sources, slots, self.table, self.unreachable, queue)

    def lookup(self, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """``table[rows, cells]`` as int64 with the sentinel mapped to ``UNREACHABLE``."""
        d = self.table[np.asarray(rows, dtype=np.int64), np.asarray(cells, dtype=np.int64)]
        d = d.astype(np.int64)
        d[d == self.unreachable] = UNREACHABLE
        return d

    def as_int32(self) -> np.ndarray:
        """The rows as a fresh int32 matrix with ``UNREACHABLE`` (the ``heuristics()`` form)."""
        if self.table.dtype == np.int32:
            return self.table.copy()
        out = self.table.astype(np.int32)
        out[self.table == self.unreachable] = UNREACHABLE
        return out


class GoalRows(DistanceRows):
    """Distance rows shared by goal, for many agents whose goals keep changing (the PIBT policy).

    The table has ``num_agents + 1`` slots; the last one (:attr:`zero_row`) is all zeros. Rules:

    * **Sharing.** Agents with the same goal read the same slot: one BFS per distinct goal.
    * **Caching.** A slot that no agent reads any more keeps its distances; a later agent with
      that goal takes it back without a BFS. Slots are recycled least recently released first
      (never-used slots count as released at the start, in slot order), so the cache holds the
      goals released most recently (a warehouse's few drop stations stay filled).
    * **Budget.** :meth:`update` fills at most ``max_fills`` slots (agents in the order given);
      an agent whose goal needs a slot beyond that gets slot -1 (no row yet) and asks again on
      the next call.

    There are never more distinct goals than agents, so a slot is always free when one is
    needed. Memory: at most ``(num_agents + 1) x cells`` (the table is allocated unwritten; a
    slot's pages are touched by its first BFS).
    """

    __slots__ = ("agent_row", "refs", "filled", "_row_of", "_released")

    def __init__(self, neighbors: np.ndarray, num_agents: int, *,
                 dtype: np.dtype | type | None = None) -> None:
        super().__init__(neighbors, int(num_agents) + 1, dtype=dtype)
        self.table[self.zero_row] = 0
        self.agent_row = np.full(int(num_agents), -1, dtype=np.int32)
        self.refs = np.zeros(self.num_rows, dtype=np.int32)
        self.filled = 0   # slots filled by the last update
        self._row_of = np.full(int(neighbors.shape[0]), -1, dtype=np.int32)  # source -> slot
        self._released: dict[int, None] = dict.fromkeys(range(int(num_agents)))  # LRU order

    @property
    def zero_row(self) -> int:
        return self.num_rows - 1

    def update(self, agents: np.ndarray, goals: np.ndarray,
               max_fills: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Point each agent ``agents[k]`` at a slot holding the distances to ``goals[k]``
        (filling at most ``max_fills`` slots, None: all, in one numba call). Returns
        ``(slots, got)``: the slot of each agent (int32, -1: no row yet) and the positions ``k``
        (int64, ascending) whose agent got a slot in this call."""
        agents = np.asarray(agents, dtype=np.int64).reshape(-1)
        goals = np.asarray(goals, dtype=np.int32).reshape(-1)
        current = self.agent_row[agents]
        stale = np.flatnonzero((current < 0) | (self.sources[current] != goals))
        budget = self.num_rows if max_fills is None else int(max_fills)
        fill_slots: list[int] = []
        got: list[int] = []
        for k in stale.tolist():
            agent = int(agents[k])
            goal = int(goals[k])
            old = int(self.agent_row[agent])
            if old >= 0:
                self._release(old)
            slot = int(self._row_of[goal])
            if slot < 0 and len(fill_slots) < budget:
                slot = self._recycle(goal)
                fill_slots.append(slot)
            if slot >= 0:
                if self.refs[slot] == 0:
                    self._released.pop(slot, None)
                self.refs[slot] += 1
                got.append(k)
            self.agent_row[agent] = slot
        self.filled = len(fill_slots)
        if fill_slots:
            slots = np.asarray(fill_slots, dtype=np.int64)
            self._fill(self.sources[slots], slots)
        return self.agent_row[agents].copy(), np.asarray(got, dtype=np.int64)

    def assign(self, sources: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Not for a shared store: slots are given out by :meth:`update` (TypeError)."""
        raise TypeError("expected GoalRows.update(agents, goals): its slots are shared and "
                        "counted, so they cannot be assigned directly")

    def _release(self, slot: int) -> None:
        self.refs[slot] -= 1
        if self.refs[slot] == 0:
            self._released[slot] = None   # most recently released last

    def _recycle(self, goal: int) -> int:
        """The least recently released slot, now assigned to ``goal`` (filled by the caller)."""
        slot = next(iter(self._released))
        del self._released[slot]
        old = int(self.sources[slot])
        if old >= 0:
            self._row_of[old] = -1
        self.sources[slot] = goal
        self._row_of[goal] = slot
        return slot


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
