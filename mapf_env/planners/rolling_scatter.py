"""Rolling guide paths: :class:`~mapf_env.planners.scatter.Scatter`'s passes spread over steps.

:class:`Scatter` plans every agent's guide path before anything moves: on
warehouse-10-20-10-2-1 that is 3-6 passes of one best-first search per agent, about 50 ms at 100
agents and 0.4 s at 450 on one core, all of it in the first step of a one-step policy.
:class:`RollingScatter` does the same kind of work a fixed number of searches at a time, while
the agents move:

* **Start.** An agent whose goal changes (every agent at the first step) gets its *shortest*
  path at once: from its current cell, each step to the first neighbour (in action order) that
  is one closer to the goal. No search; only a walk down its distance row.
* **Refinement.** Then passes as Scatter's: a random order of the agents (the caller's rng), and
  each agent in turn is replanned by Scatter's search (the same kernel, lacam3's order and the
  same margin) from its *current* cell at the *current* step, against the other agents' guide
  paths where they are then (the remaining parts of the paths planned at earlier steps). A
  caller spends ``budget`` searches per step (:meth:`RollingScatter.refine`), so a pass over N
  agents takes ``ceil(N / budget)`` steps; the number of searches, never the clock, decides.
* **Passes.** A pass sums the collisions of each path it plans, counted when it is planned.
  An agent whose search could not improve its path is skipped (no search counted): one on its
  goal, where its path ends, or one on its path on time whose rest is shortest and collides
  with nothing. Passes go on as Scatter's: at least two, then while a pass lowers that total by at least
  ``min_gain`` (5 %), the total is above 0 and fewer than ``max_passes`` passes ran. An agent
  whose goal changes later is replanned once, by the running pass or, when the passes are
  over, in a pass of its own (after the first goals' passes).
* **Time.** Collisions are counted as Scatter's (same step, swaps, a cell passed after its
  owner arrived), in absolute steps: the table is a ring of ``horizon`` columns, and the cells
  of every path at steps already past are taken out at the start of each call (so the ring
  holds only the future). A path planned at step ``s`` is recorded from step ``s``; a search
  is bounded by ``min(shortest + margin, horizon - 2)`` moves (the horizon is set from the
  agents' distances at construction; an agent pushed farther than that gets a shorter bound,
  and keeps its old path if that fails).

The agents' real cells may drift from their paths (PIBT pushes them); the paths stay guidance
(the policy's guide move needs the agent to stand on its path), and the table keeps the
paths as planned, which is what Scatter's lockstep reading does as well.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.planners.scatter import _enroll, _path_collisions, _search

__all__ = ["RollingScatter"]


@nb.njit(cache=True, nogil=True)
def _shortest(neighbors, dist, drow, start, cap, out):
    """Walk down ``dist[drow]`` from ``start`` (the first closer neighbour in action order);
    writes at most ``cap`` cells into ``out``, returns their count (1: at the goal or stuck)."""
    out[0] = start
    n = 1
    v = start
    d = np.int64(dist[drow, v])
    while d > 0 and n < cap:
        nxt = -1
        for a in range(1, neighbors.shape[1]):
            u = neighbors[v, a]
            if u >= 0 and np.int64(dist[drow, u]) == d - 1:
                nxt = u
                break
        if nxt < 0:
            break
        out[n] = nxt
        n += 1
        v = nxt
        d -= 1
    return n


@nb.njit(cache=True, nogil=True)
def _retire(count, idsum, flat, offsets, lengths, t0, retired, clock):
    """Take the path cells at steps before ``clock`` out of the ring (each agent's cells in order,
    so the work is one cell per agent and step)."""
    horizon = count.shape[0]
    for i in range(lengths.shape[0]):
        n = min(lengths[i], horizon)
        lo = offsets[i]
        while retired[i] < n and t0[i] + retired[i] < clock:
            t = retired[i]
            s = (t0[i] + t) % horizon
            count[s, flat[lo + t]] -= 1
            idsum[s, flat[lo + t]] -= i + 1
            retired[i] += 1


@nb.njit(cache=True, nogil=True)
def _settled(dist, drow, cell, clock, flat, lo, n, t0, retired, agent, count, idsum, goal_time):
    """Whether a search could not improve the agent's path: it stands on its goal, where its
    path ends, or on its path on time with a rest that is shortest and collides with nothing."""
    if np.int64(dist[drow, cell]) == 0 and flat[lo + n - 1] == cell:
        return True   # on its goal, which its path ends on
    j = clock - t0
    if j < 0 or j >= n or flat[lo + j] != cell or n - 1 - j != np.int64(dist[drow, cell]):
        return False
    horizon = count.shape[0]
    _enroll(count, idsum, goal_time, flat, lo, lo + n, agent, -1, retired, t0 % horizon, t0)
    c = _path_collisions(count, idsum, goal_time, flat, lo + j, lo + n, clock % horizon, clock)
    _enroll(count, idsum, goal_time, flat, lo, lo + n, agent, 1, retired, t0 % horizon, t0)
    return c == 0


@nb.njit(cache=True, nogil=True)
def _replan(neighbors, dist, agents, drows, starts, goals, margin, clock, search, flat, offsets,
            lengths, t0, retired, count, idsum, goal_time, closed_parent, closed_g, used, heap,
            load, node_v, node_g, node_parent, buf, node_c, coll, deeper_first, weight,
            stats, stop_at):
    """Give each ``agents[k]`` a new path from ``starts[k]`` at ``clock``: Scatter's search
    when ``search`` (else its shortest path); ``coll[k]``: the new path's collisions, -1 where
    the search was skipped (:func:`_settled`); ``stats[0]`` counts the cells expanded. With
    ``stop_at > 0`` no search starts once ``stats[0] >= stop_at``; returns how many agents
    were handled."""
    horizon = count.shape[0]
    base = clock % horizon
    for k in range(agents.shape[0]):
        i = agents[k]
        lo = offsets[i]
        coll[k] = 0
        if search and lengths[i] > 0 and _settled(dist, drows[k], starts[k], clock, flat, lo,
                                                    lengths[i], t0[i], retired[i], i, count,
                                                    idsum, goal_time):
            coll[k] = -1   # no search: its rest is shortest and collision-free
            continue
        if search and stop_at > 0 and stats[0] >= stop_at:
            return k
        if lengths[i] > 0:   # the remaining part of the old path leaves the table
            _enroll(count, idsum, goal_time, flat, lo, lo + lengths[i], i, -1, retired[i],
                    t0[i] % horizon, t0[i])
        bound = min(np.int64(dist[drows[k], starts[k]]) + margin, horizon - 2)
        if search:
            n = _search(neighbors, dist, drows[k], starts[k], goals[k], bound, count, idsum,
                        goal_time, closed_parent, closed_g, used, heap, load, node_v, node_g,
                        node_parent, buf, deeper_first, weight, node_c, base, clock,
                        stats)
        else:
            n = _shortest(neighbors, dist, drows[k], starts[k], bound + 1, buf)
        if n > 0:
            for t in range(n):
                flat[lo + t] = buf[t]
            lengths[i] = n
            t0[i] = clock
            retired[i] = 0
        if lengths[i] > 0:
            if n > 0 and search:
                coll[k] = _path_collisions(count, idsum, goal_time, flat, lo, lo + n, base,
                                           clock)
            _enroll(count, idsum, goal_time, flat, lo, lo + lengths[i], i, 1, retired[i],
                    t0[i] % horizon, t0[i])
    return agents.shape[0]


@nb.njit(cache=True, nogil=True)
def _next_cells(flat, offsets, lengths, agents, cells, out):
    """``out[k]``: the cell after ``cells[k]`` on agent ``agents[k]``'s path, -1 if none."""
    for k in range(agents.shape[0]):
        i = agents[k]
        out[k] = -1
        lo = offsets[i]
        for t in range(lengths[i] - 1):
            if flat[lo + t] == cells[k]:
                out[k] = flat[lo + t + 1]
                break


class RollingScatter:
    """Guide paths refined a fixed number of searches per step (module docstring).

    Args:
        neighbors: the grid's neighbour table.
        num_agents: agent rows (paths are kept per row).
        horizon: steps the collision table looks ahead (at least the longest path + 2).
        margin: allowed extra length over the shortest path (lacam3: 10).
        rng: pass-order randomness.
        max_passes: refinement passes at most.
        min_gain: a new pass starts only after a pass that lowered the total by this fraction.
        deeper_first, collision_weight: the search's order, as
            :class:`~mapf_env.planners.scatter.Scatter`'s (defaults: lacam3's).
    """

    def __init__(self, neighbors: np.ndarray, num_agents: int, horizon: int, *,
                 margin: int = 10, rng: np.random.Generator, max_passes: int = 10,
                 min_gain: float = 0.05, deeper_first: bool = False,
                 collision_weight: int = 0) -> None:
        n = int(num_agents)
        cells = neighbors.shape[0]
        self.neighbors = neighbors
        self.horizon = max(3, int(horizon))
        self.margin = int(margin)
        self.rng = rng
        self.max_passes = int(max_passes)
        self.min_gain = float(min_gain)
        self.deeper_first = bool(deeper_first)
        self.collision_weight = np.int64(collision_weight)
        self.offsets = np.arange(n + 1, dtype=np.int64) * self.horizon
        self.flat = np.zeros(n * self.horizon, dtype=np.int32)
        self.lengths = np.zeros(n, dtype=np.int64)
        self.t0 = np.zeros(n, dtype=np.int64)
        self.retired = np.zeros(n, dtype=np.int64)
        self.count = np.zeros((self.horizon, cells), dtype=np.uint16 if n < 2**16 else np.int32)
        self.idsum = np.zeros((self.horizon, cells), dtype=np.int32 if n < 2**15 else np.int64)
        # written once now: fresh pages cost a fault on first touch (about 15 ms for the 15 MB
        # of 450 agents on warehouse-10-20-10-2-1 on this project's VM), here rather than in
        # the first searches
        self.count.fill(0)
        self.idsum.fill(0)
        self.goal_time = np.full(cells, -1, dtype=np.int64)
        self._closed_parent = np.full(cells, -1, dtype=np.int32)
        self._closed_g = np.full(cells, -1, dtype=np.int64)
        self._used = np.empty(cells, dtype=np.int32)
        cap = 4 * cells + 8   # the search's scratch, touched now as well (zeros)
        self._heap = np.zeros(cap, dtype=np.int64)
        self._load = np.zeros(cap, dtype=np.int32)
        self._node_v = np.zeros(cap, dtype=np.int32)
        self._node_g = np.zeros(cap, dtype=np.int64)
        self._node_parent = np.zeros(cap, dtype=np.int32)
        self._node_c = np.zeros(cap, dtype=np.int64)
        for scratch in (self._heap, self._load, self._node_v, self._node_g, self._node_parent,
                        self._node_c, self.flat):
            scratch.fill(0)
        self._buf = np.empty(self.horizon + 1, dtype=np.int32)
        self._stats = np.zeros(1, dtype=np.int64)   # cells expanded so far
        self.passes = 0          # refinement passes started
        self.searches = 0        # searches run so far
        self.totals: list[int] = []   # collision total per pass
        self._queue = np.zeros(0, dtype=np.int64)
        self._pos = 0
        self._running = 0        # this pass's total so far
        self._pending: list[int] = []   # new goals waiting for a pass of their own
        self._clock = 0

    def _run(self, agents: np.ndarray, drows: np.ndarray, starts: np.ndarray,
             goals: np.ndarray, dist: np.ndarray, search: bool,
             stop_at: int = 0) -> tuple[np.ndarray, int]:
        coll = np.zeros(agents.shape[0], dtype=np.int64)
        handled = _replan(self.neighbors, dist, agents.astype(np.int64), drows.astype(np.int64),
                starts.astype(np.int64), goals.astype(np.int64), np.int64(self.margin),
                np.int64(self._clock), search, self.flat, self.offsets, self.lengths, self.t0,
                self.retired, self.count, self.idsum, self.goal_time, self._closed_parent,
                self._closed_g, self._used, self._heap, self._load, self._node_v, self._node_g,
                self._node_parent, self._buf, self._node_c, coll, self.deeper_first,
                self.collision_weight, self._stats, np.int64(stop_at))
        return coll[:handled], int(handled)

    def advance(self, clock: int) -> None:
        """Move the table to step ``clock`` (non-decreasing): past cells leave the ring."""
        self._clock = max(self._clock, int(clock))
        _retire(self.count, self.idsum, self.flat, self.offsets, self.lengths, self.t0,
                self.retired, np.int64(self._clock))

    def start(self, agents: np.ndarray, drows: np.ndarray, starts: np.ndarray,
              goals: np.ndarray, dist: np.ndarray) -> None:
        """Shortest paths for ``agents`` (their goals changed) and a refinement for each."""
        agents = np.asarray(agents, dtype=np.int64)
        self._run(agents, drows, starts, goals, dist, False)
        if self.passes == 0:   # the first goals: the passes of the module docstring
            if self.max_passes > 0:
                self._new_pass(agents)
            return
        waiting = set(self._queue[self._pos:].tolist())
        self._pending.extend(int(a) for a in agents if int(a) not in waiting)

    def _new_pass(self, agents: np.ndarray) -> None:
        self._queue = self.rng.permutation(np.asarray(agents, dtype=np.int64))
        self._pos = 0
        self._running = 0
        self.passes += 1

    def _pass_over(self) -> None:
        """Close the running pass; start the next one (module docstring) or the pending."""
        self.totals.append(self._running)
        now = self.totals[-1]
        gain = len(self.totals) < 2 or now < (1.0 - self.min_gain) * self.totals[-2]
        more = (now > 0 and gain and self.passes < self.max_passes and self._queue.size > 0)
        if more:
            self._new_pass(self._queue)
        elif self._pending:
            self._queue = np.asarray(self._pending, dtype=np.int64)
            self._pending = []
            self._pos = 0
            self._running = 0
            self.max_passes = self.passes   # the passes are over: later goals get one each
        else:
            self._queue = np.zeros(0, dtype=np.int64)
            self._pos = 0

    def refine(self, budget: int, rows: np.ndarray, drows: np.ndarray, cells: np.ndarray,
               goals: np.ndarray, dist: np.ndarray, expansions: int = 0) -> int:
        """Run at most ``budget`` searches of the running pass for the agents among ``rows``
        (at ``cells``, distance rows ``dist[drows]``), and with ``expansions > 0`` start none
        once this call expanded that many cells (a running search is not cut, so the last one
        may pass it); returns how many searches ran."""
        where = np.full(self.lengths.shape[0], -1, dtype=np.int64)
        where[np.asarray(rows, dtype=np.int64)] = np.arange(len(rows))
        done = 0
        stop_at = int(self._stats[0]) + int(expansions) if expansions > 0 else 0
        while done < budget and not (stop_at and self._stats[0] >= stop_at):
            if self._pos >= self._queue.size:
                if self._queue.size == 0 and not self._pending:
                    break
                self._pass_over()
                if self._queue.size == 0:
                    break
                continue
            take = self._queue[self._pos:self._pos + min(budget - done, 1 << 20)]
            k = where[take]
            valid = np.flatnonzero(k >= 0)   # agents not on the map now wait for the next
            if valid.size == 0:
                self._pos += take.size
                continue
            coll, handled = self._run(take[valid], drows[k[valid]], cells[k[valid]],
                                      goals[k[valid]], dist, True, stop_at)
            self._pos += take.size if handled == valid.size else int(valid[handled])
            self._running += int(coll[coll > 0].sum())
            done += int((coll >= 0).sum())
        self.searches += done
        return done

    @property
    def expanded(self) -> int:
        """Cells expanded by all searches so far."""
        return int(self._stats[0])

    def next_cells(self, agents: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """``(B,)`` int64: the next cell of each agent's path from ``cells``, -1 where none."""
        out = np.empty(len(agents), dtype=np.int64)
        _next_cells(self.flat, self.offsets, self.lengths, np.asarray(agents, dtype=np.int64),
                    np.asarray(cells, dtype=np.int64), out)
        return out
