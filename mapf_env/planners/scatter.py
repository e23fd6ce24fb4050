"""Space utilisation optimisation (SUO; Han and Yu, ICRA 2022), as lacam3 uses it ("scatter").

Before the search, every agent gets a guide path: a simple path (no waits, no cell twice) from
its start to its goal at most ``margin`` moves longer than its shortest path, chosen to collide
as little as possible with the other agents' guide paths, read as if all agents moved along them
in lockstep (vertex collisions at the same time step, edge swaps, and passing a cell after the
agent whose goal it is has arrived there). Agents are planned one after another in a random
order, and the passes repeat while the total collision count falls by at least ``min_gain``
(5 %; lacam3 goes on while it falls at all), at least two passes. PIBT then prefers, for an
agent standing on its guide path, the next cell of that path over its distance-greedy choice
(:meth:`Scatter.apply`); off the path the preferences are unchanged. This spreads agents over
parallel aisles instead of sending them all down the same shortest corridor, which is where
most of LaCAM's first-solution cost goes on warehouse maps.

Each single-agent search is a best-first search over cells ordered by (collisions, g + h, cell
id, larger first), as lacam3, or with ``deeper_first=True`` by (collisions, g + h, -g): about 40 %
fewer expansions at 4,000 agents, but a higher first-solution SOC at 400-450 agents,
with ``g + 1 + h(next) <= shortest + margin`` as the bound. With ``collision_weight = w > 0``
the order is (g + h + w x collisions, collisions, the same ties): a detour of up to ``w`` moves
is worth one avoided collision, where lacam3's order takes any detour within the margin to
avoid one (LaCAM uses w = 12 with margin 30; docs/planners.md has the measurements). With
``keep_best=True`` the paths of the best full pass (fewest collisions, then shortest) are kept,
not the last pass's, passes go on while they beat that best by ``min_gain``, and once a pass is
collision-free they go on while they shorten the paths. Collisions are counted against a
``(horizon, cells)`` table of occupant counts (an edge swap is recognised when the two cells hold
one agent each and it is the same one). The result is only guidance: correctness never depends
on it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.planners.base import Deadline

__all__ = ["Scatter"]

_SHIFT_C = 40   # heap key: collisions << 40 | f << 20 | (2**20 - 1 - g): deeper first on ties
_SHIFT_F = 20
_LOW = (1 << 20) - 1


@nb.njit(cache=True, nogil=True)
def _heap_push(heap, load, size, key, item):
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if heap[parent] <= key:
            break
        heap[pos] = heap[parent]
        load[pos] = load[parent]
        pos = parent
    heap[pos] = key
    load[pos] = item
    return size + 1


@nb.njit(cache=True, nogil=True)
def _heap_pop(heap, load, size):
    top, item = heap[0], load[0]
    size -= 1
    if size > 0:
        key, last = heap[size], load[size]
        pos = 0
        while True:
            child = 2 * pos + 1
            if child >= size:
                break
            if child + 1 < size and heap[child + 1] < heap[child]:
                child += 1
            if heap[child] >= key:
                break
            heap[pos] = heap[child]
            load[pos] = load[child]
            pos = child
        heap[pos] = key
        load[pos] = last
    return top, item, size


@nb.njit(cache=True, nogil=True)
def _slot(base, t, horizon):
    """Column of relative time ``t`` in a table whose column ``base`` holds time 0 (a ring:
    the rolling planner's table, :mod:`mapf_env.planners.rolling_scatter`; ``base`` = 0 here)."""
    s = base + t
    return s - horizon if s >= horizon else s


@nb.njit(cache=True, nogil=True)
def _collisions(count, idsum, goal_time, src, dst, t, base, clock):
    """Collisions of moving ``src -> dst`` between ``t`` and ``t + 1`` against the table
    (``t`` relative to the search's start at absolute time ``clock``, held in column ``base``;
    ``goal_time`` holds absolute arrival times)."""
    horizon = count.shape[0]
    c = 0
    if t + 1 < horizon:
        nxt = _slot(base, t + 1, horizon)
        now = _slot(base, t, horizon)
        c += count[nxt, dst]
        if (count[nxt, src] == 1 and count[now, dst] == 1
                and idsum[nxt, src] == idsum[now, dst]):
            c += 1
    if goal_time[dst] >= 0 and clock + t + 1 > goal_time[dst]:
        c += 1
    return c


@nb.njit(cache=True, nogil=True)
def _path_collisions(count, idsum, goal_time, flat, lo, hi, base, clock):
    """Collisions of the path ``flat[lo:hi]`` (starting at ``clock``, column ``base``) against
    the table (the path itself not in it)."""
    horizon = count.shape[0]
    c = 0
    for t in range(hi - lo - 1):
        c += _collisions(count, idsum, goal_time, flat[lo + t], flat[lo + t + 1], t, base, clock)
    last = hi - lo - 1
    goal = flat[hi - 1]
    for t in range(last + 1, horizon):
        c += count[_slot(base, t, horizon), goal]
    return c


@nb.njit(cache=True, nogil=True)
def _enroll(count, idsum, goal_time, flat, lo, hi, agent, sign, first, base, clock):
    """Add (``sign`` 1) or remove (-1) the path ``flat[lo:hi]`` from its ``first`` cell on; it
    starts at absolute time ``clock``, held in column ``base``."""
    horizon = count.shape[0]
    for t in range(first, min(hi - lo, horizon)):
        v = flat[lo + t]
        s = _slot(base, t, horizon)
        count[s, v] += sign
        idsum[s, v] += sign * (agent + 1)
    goal_time[flat[hi - 1]] = (clock + hi - lo - 1) if sign > 0 else -1


@nb.njit(cache=True, nogil=True)
def _search(neighbors, dist, drow, start, goal, bound, count, idsum, goal_time, closed_parent,
            closed_g, used, heap, load, node_v, node_g, node_parent, out, deeper_first, weight,
            node_c, base, clock, stats):
    """Best-first search of the module docstring from ``start`` at absolute time ``clock``
    (column ``base`` of the table), distances ``dist[drow]``; writes the path into ``out`` and
    returns its length in cells (0 when no path within the bound); ``stats[0]`` counts the
    cells expanded."""
    size = 0
    pool = 0
    node_v[0] = start
    node_g[0] = 0
    node_parent[0] = -1
    node_c[0] = 0
    pool = 1
    first = np.int64(dist[drow, start])
    size = _heap_push(heap, load, size, ((first << _SHIFT_C) if weight > 0 else
                                         (first << _SHIFT_F)) | _LOW, 0)
    nused = 0
    found = -1
    while size > 0:
        key, node, size = _heap_pop(heap, load, size)
        v = node_v[node]
        if closed_g[v] >= 0:
            continue
        closed_g[v] = node_g[node]
        closed_parent[v] = node_parent[node]
        used[nused] = v
        nused += 1
        if v == goal:
            found = v
            break
        g = node_g[node]
        coll = node_c[node]
        for a in range(1, neighbors.shape[1]):
            u = neighbors[v, a]
            if u < 0 or u == start or closed_g[u] >= 0:
                continue
            d = np.int64(dist[drow, u])
            if d + g + 1 > bound or pool >= node_v.shape[0] or size >= heap.shape[0]:
                continue
            c = coll + _collisions(count, idsum, goal_time, v, u, g, base, clock)
            node_v[pool] = u
            node_g[pool] = g + 1
            node_parent[pool] = v
            node_c[pool] = c
            tie = _LOW - (g + 1) if deeper_first else _LOW - u
            if weight > 0:  # cost g + weight * collisions first, then fewer collisions
                key = ((np.int64(min(c * weight + g + 1 + d, (1 << 23) - 1)) << _SHIFT_C)
                       | (np.int64(min(c, _LOW)) << _SHIFT_F) | tie)
            else:  # fewer collisions first, then g + h (lacam3)
                key = ((np.int64(min(c, (1 << 22) - 1)) << _SHIFT_C)
                       | (np.int64(g + 1 + d) << _SHIFT_F) | tie)
            size = _heap_push(heap, load, size, key, pool)
            pool += 1
    length = 0
    if found >= 0:
        length = closed_g[goal] + 1
        v = goal
        for k in range(length - 1, -1, -1):
            out[k] = v
            v = closed_parent[v]
    for k in range(nused):
        closed_g[used[k]] = -1
    stats[0] += nused
    return length


@nb.njit(cache=True, nogil=True)
def _pass(neighbors, dist, starts, goals, order, lo_agent, hi_agent, margin, flat, offsets,
          lengths, count, idsum, goal_time, closed_parent, closed_g, used, heap, load, node_v,
          node_g, node_parent, buf, deeper_first, weight, node_c, stats):
    """Replan agents ``order[lo_agent:hi_agent]``; returns the change of the collision total."""
    delta = 0
    for k in range(lo_agent, hi_agent):
        i = order[k]
        lo = offsets[i]
        if lengths[i] > 0:
            _enroll(count, idsum, goal_time, flat, lo, lo + lengths[i], i, -1, 0, 0, 0)
            delta -= _path_collisions(count, idsum, goal_time, flat, lo, lo + lengths[i], 0, 0)
        bound = dist[i, starts[i]] + margin
        n = _search(neighbors, dist, i, starts[i], goals[i], bound, count, idsum, goal_time,
                    closed_parent, closed_g, used, heap, load, node_v, node_g, node_parent, buf,
                    deeper_first, weight, node_c, 0, 0, stats)
        if n > 0:
            for t in range(n):
                flat[lo + t] = buf[t]
            lengths[i] = n
        if lengths[i] > 0:
            delta += _path_collisions(count, idsum, goal_time, flat, lo, lo + lengths[i], 0, 0)
            _enroll(count, idsum, goal_time, flat, lo, lo + lengths[i], i, 1, 0, 0, 0)
    return delta


@nb.njit(cache=True, nogil=True)
def _build_table(flat, offsets, lengths, num_cells, keys, vals):
    """Open-addressing table (agent * cells + cell) -> next cell on the agent's guide path."""
    mask = keys.shape[0] - 1
    for i in range(lengths.shape[0]):
        lo = offsets[i]
        for t in range(lengths[i] - 1):
            key = np.int64(i) * num_cells + flat[lo + t]
            h = (key * 0x9E3779B97F4A7C15) & mask
            while keys[h] >= 0 and keys[h] != key:
                h = (h + 1) & mask
            keys[h] = key
            vals[h] = flat[lo + t + 1]


@nb.njit(cache=True, nogil=True)
def _apply(cells, neighbors, keys, vals, num_cells, bonus, prefs):
    mask = keys.shape[0] - 1
    for i in range(cells.shape[0]):
        key = np.int64(i) * num_cells + cells[i]
        h = (key * 0x9E3779B97F4A7C15) & mask
        while keys[h] >= 0:
            if keys[h] == key:
                nxt = vals[h]
                for a in range(1, neighbors.shape[1]):
                    if neighbors[cells[i], a] == nxt and prefs[i, a] > -np.inf:
                        prefs[i, a] = bonus
                break
            h = (h + 1) & mask


class Scatter:
    """Guide paths for every agent (module docstring) and the preference boost PIBT applies.

    Args:
        neighbors: the grid's neighbour table.
        dist: ``(N, cells)`` distances to the goals.
        starts, goals: the instance's cells.
        margin: allowed extra length over the shortest path (lacam3: 10).
        rng: planning-order randomness.
        deadline: stop between chunks of agents when it expires (the paths so far are kept;
            with ``keep_best``, the best pass's when those are better).
        max_passes: at most this many passes (None: until the count stops falling).
        min_gain: after two passes, stop when a pass lowers the collision count by less than
            this fraction (0: lacam3's rule, repeat while it falls at all).
        deeper_first: break search ties by depth instead of cell id (module docstring).
        keep_best: keep the best full pass, not the last (module docstring; default False,
            lacam3's rule, which the learned policies' guide paths use).
        collision_weight: 0 (default): fewest collisions first, as lacam3; ``w > 0``: length
            + ``w`` x collisions first (module docstring).
    """

    def __init__(self, neighbors: np.ndarray, dist: np.ndarray, starts: np.ndarray,
                 goals: np.ndarray, *, margin: int = 10, rng: np.random.Generator,
                 deadline: Deadline | None = None, max_passes: int | None = None,
                 min_gain: float = 0.05, chunk: int = 64, deeper_first: bool = False,
                 keep_best: bool = False, collision_weight: int = 0) -> None:
        n = starts.shape[0]
        num_cells = neighbors.shape[0]
        self.num_cells = num_cells
        shortest = dist[np.arange(n), starts].astype(np.int64)
        self.lengths = np.zeros(n, dtype=np.int64)
        self.offsets = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(shortest + margin + 1, out=self.offsets[1:])
        self.flat = np.empty(int(self.offsets[-1]), dtype=np.int32)
        horizon = int(shortest.max(initial=0)) + margin + 2
        # compact occupancy tables: at most n agents share a (cell, time), and their id sum
        # stays below n * (n + 1) / 2 (4,000 agents on 55,760 cells x 490 steps: 164 MB, not 328)
        count = np.zeros((horizon, num_cells), dtype=np.uint16 if n < 2**16 else np.int32)
        idsum = np.zeros((horizon, num_cells), dtype=np.int32 if n < 2**15 else np.int64)
        goal_time = np.full(num_cells, -1, dtype=np.int64)
        closed_parent = np.full(num_cells, -1, dtype=np.int32)
        closed_g = np.full(num_cells, -1, dtype=np.int64)
        used = np.empty(num_cells, dtype=np.int32)
        cap = 4 * num_cells + 8
        heap = np.empty(cap, dtype=np.int64)
        load = np.empty(cap, dtype=np.int32)
        node_v = np.empty(cap, dtype=np.int32)
        node_g = np.empty(cap, dtype=np.int64)
        node_parent = np.empty(cap, dtype=np.int32)
        node_c = np.empty(cap, dtype=np.int64)
        weight = np.int64(collision_weight)
        buf = np.empty(horizon + 1, dtype=np.int32)
        stats = np.zeros(1, dtype=np.int64)   # cells expanded (self.expanded)
        total = 0
        best = None
        self.passes = 0
        starts64 = starts.astype(np.int64)
        goals64 = goals.astype(np.int64)
        kept = None  # keep_best: (collisions, length, flat, lengths) of the best full pass
        while True:
            order = rng.permutation(n)
            last = max(total, 0)
            expired = False
            for lo in range(0, n, chunk):
                if deadline is not None and deadline.expired():
                    expired = True
                    break
                total += _pass(neighbors, dist, starts64, goals64, order, lo, min(n, lo + chunk),
                               margin, self.flat, self.offsets, self.lengths, count, idsum,
                               goal_time, closed_parent, closed_g, used, heap, load, node_v,
                               node_g, node_parent, buf, deeper_first, weight, node_c, stats)
            self.passes += 1
            if expired:
                break
            # the running total is kept by differences, and the swap test above is approximate
            # (it needs one agent on each cell), so the total can drift, even below zero: it is
            # read as at least 0, which also keeps every stop rule finite
            count_now = max(total, 0)
            best = count_now
            if not keep_best:
                # lacam3 repeats while the count falls; we also stop once a pass gains < 5 %
                # (late passes at high density cost a full pass each and change the SOC little)
                if count_now == 0 or (self.passes >= 2 and count_now >= (1.0 - min_gain) * last):
                    break
            else:
                # the best pass so far is kept; passes go on while they beat it by min_gain,
                # and once collision-free while they shorten the paths
                length = int(self.lengths.sum())
                gain = kept is None or count_now < (1.0 - min_gain) * kept[0] or (
                    count_now == 0 and length < kept[1])
                if kept is None or (count_now, length) < (kept[0], kept[1]):
                    kept = (count_now, length, self.flat.copy(), self.lengths.copy())
                if self.passes >= 2 and not gain:
                    break
            if max_passes is not None and self.passes >= max_passes:
                break
        # keep_best: back to the best pass unless the paths now are better (after a pass cut
        # by the deadline they are a mix, whose collision total is still kept)
        if kept is not None and (max(total, 0), int(self.lengths.sum())) > (kept[0], kept[1]):
            best = kept[0]
            self.flat[:] = kept[2]
            self.lengths[:] = kept[3]
        elif kept is not None:
            best = max(total, 0)
        self.collisions = int(max(total, 0) if best is None else best)
        self.expanded = int(stats[0])
        size = 1
        while size < 2 * max(1, int(self.lengths.sum())):
            size *= 2
        self.keys = np.full(size, -1, dtype=np.int64)
        self.vals = np.empty(size, dtype=np.int32)
        _build_table(self.flat, self.offsets, self.lengths, np.int64(num_cells), self.keys,
                     self.vals)

    def apply(self, cells: np.ndarray, neighbors: np.ndarray, prefs: np.ndarray,
              bonus: float = 1.0) -> None:
        """Give the next guide-path cell the preference ``bonus`` (above every greedy value,
        which are <= 0) for each agent standing on its guide path."""
        _apply(cells, neighbors, self.keys, self.vals, np.int64(self.num_cells), bonus, prefs)
