"""Guide paths for one-step policies: lacam3's "scatter" (SUO) outside LaCAM's search.

LaCAM's PIBT prefers, for an agent standing on its guide path, the next cell of that path
(:class:`mapf_env.planners.scatter.Scatter`). That took LaCAM's first-solution soc/lb on
warehouse-10-20-10-2-1 from about 1.34 to 1.0 at 100 agents (docs/rl.md). This module gives
the same guidance to the policies that run PIBT one step at a time: ``pibt:guide=true``
(:class:`GuidePIBTPolicy`) and the learned policy's shield (``learned:guide=true``,
:class:`~mapf_env.policies.shield.ShieldedPolicy`'s ``guide`` option).

Rules (pinned by ``tests/test_guide.py``):

* **When paths are planned.** :meth:`GuidePaths.update` plans a guide path for every agent whose
  goal differs from the goal its path was planned for (all agents at the first step), from the
  agent's *current* cell, with one :class:`Scatter` over exactly those agents (margin, passes and
  the 5 % gain rule as LaCAM's; the planning order is drawn from the policy's seeded rng).
  In one-shot MAPF that is one call at the first step, for all agents together, as in LaCAM. In
  lifelong runs the agents whose goals change at the same step are planned together, against
  each other only: the other agents' remaining guide paths are not counted as collisions.
* **The guide move.** An agent whose current cell lies on its guide path and is not the path's
  last cell has one guide move: the action to the next cell of the path. Off the path, or at its
  end, it has none (its preferences are unchanged). An agent pushed off its path and back onto
  any of its cells resumes from there (a guide path never visits a cell twice).
* **Release** (``release_after = R > 0``; default 0: never): an agent whose distance to its
  goal has not reached a new minimum for ``R`` steps (waiting and oscillating count, on its goal
  resets the count) loses its guide move until its goal changes. Following a guide path never
  stalls that long when ``R > margin`` (a path at most ``margin`` longer than shortest has at
  most ``margin`` steps without a new minimum), so only a livelock around the path releases it:
  two agents whose guide paths run through each other's goals in a one-cell dead end, as
  measured on POGEMA's map (docs/rl.md).
* **Combining** (:func:`apply_guide`): with ``weight = inf`` (the default) the guide move ranks
  first and every other move keeps its order, which is what ``Scatter.apply`` does inside
  LaCAM's PIBT. With a finite ``weight`` the guide move's score is raised by ``weight``; on
  log-probabilities plus ``-w * distance`` (the shield's ranking), the model can then still
  prefer another move when it is confident enough.

* **Amortized planning** (``guide_budget = K >= 1`` and/or ``guide_cells = C >= 1``; default
  0: off, all of the above):
  :class:`RollingGuidePaths`. An agent whose goal changes (all agents at the first step) gets
  its shortest path at once (a walk down its distance row; at the first step that is all
  the step plans), and from the next step Scatter's passes run at most ``K`` agent searches
  per step, each from the agent's current cell at the current step,
  against the other agents' paths where they are then
  (:class:`~mapf_env.planners.rolling_scatter.RollingScatter`). With ``guide_cells = C``
  (alone or with ``K``) no search starts in a step once that step's searches expanded ``C``
  cells per agent on the map (a running search is not cut). Searches and expanded cells, never
  the clock, bound a step, so the moves do not depend on the machine. The guide move and the
  release are the same rules on these paths.

Guide paths are guidance only: every joint move is still PIBT's, free of conflicts whatever the
paths are. Without a budget the planning time falls into the step that plans (the first step of
an episode); with one it is spread over the steps of the passes.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from mapf_env.errors import MapfEnvError
from mapf_env.planners.base import Deadline
from mapf_env.planners.rolling_scatter import RollingScatter
from mapf_env.planners.scatter import Scatter
from mapf_env.policies.pibt import PIBTPolicy, current_instance

__all__ = ["GuidePIBTPolicy", "GuidePaths", "RollingGuidePaths", "apply_guide", "make_guide_paths"]


class GuidePaths:
    """Each agent's guide path as a lookup ``(agent row, cell) -> next cell`` (module docstring).

    Args:
        num_rows: agent rows (the policy's agent index).
        num_cells: cells of the grid.
        margin: guide paths are at most this much longer than shortest (lacam3: 10).
        max_passes: Scatter's passes at most (default 10; lacam3 repeats while the collision
            count falls, which takes 3-6 passes on warehouse-10-20-10-2-1; the bound also
            keeps a pass count that stops falling from repeating, see docs/rl.md).
        seed: the planning order's randomness (its own stream, so that the guide leaves the
            policy's tie-breaking noise as it was).
        time_limit: seconds one :meth:`update` may spend planning (None: no limit); when it
            runs out the agents not yet planned have no guide path until their goal changes.
        release_after: the release rule of the module docstring (0: never).
    """

    def __init__(self, num_rows: int, num_cells: int, *, margin: int = 10,
                 max_passes: int = 10, seed: int | None = None,
                 time_limit: float | None = None, release_after: int = 0) -> None:
        if int(margin) < 0:
            raise MapfEnvError(f"expected a guide margin >= 0, found {margin!r}")
        self.num_cells = int(num_cells)
        self.margin = int(margin)
        if int(max_passes) < 1:
            raise MapfEnvError(f"expected guide max_passes >= 1, found {max_passes!r}")
        self.max_passes = int(max_passes)
        self.time_limit = time_limit
        self.rng = np.random.default_rng(seed)
        self.goals = np.full(int(num_rows), -1, dtype=np.int64)
        self.release_after = int(release_after)
        self._best = np.full(int(num_rows), np.iinfo(np.int64).max, dtype=np.int64)
        self._stalled = np.zeros(int(num_rows), dtype=np.int64)
        self.released = np.zeros(int(num_rows), dtype=bool)
        self.keys = np.zeros(0, dtype=np.int64)   # sorted row * cells + cell
        self.vals = np.zeros(0, dtype=np.int32)   # the next cell on that row's path
        self.last_plan_s = 0.0
        self.planned = 0

    def update(self, neighbors: np.ndarray, dist: Any, rows: np.ndarray, cells: np.ndarray,
               goals: np.ndarray, dist_rows: np.ndarray | None = None) -> int:
        """Plan new guide paths for the agents among ``rows`` whose goal changed (module
        docstring); ``dist[dist_rows[k]]`` is agent ``k``'s distance row (``dist_rows``
        default ``rows``). Returns how many agents were planned."""
        rows = np.asarray(rows, dtype=np.int64)
        goals = np.asarray(goals, dtype=np.int64)
        changed = np.flatnonzero(self.goals[rows] != goals)
        self.last_plan_s = 0.0
        if changed.size == 0:
            return 0
        start = time.perf_counter()
        deadline = None if self.time_limit is None else Deadline(self.time_limit)
        who = rows[changed]
        src = np.asarray(dist_rows if dist_rows is not None else rows, dtype=np.int64)[changed]
        table = dist if isinstance(dist, np.ndarray) else dist.table
        at = np.ascontiguousarray(cells[changed], dtype=np.int32)
        scatter = Scatter(neighbors, np.ascontiguousarray(table[src]), at,
                          np.ascontiguousarray(goals[changed], dtype=np.int32),
                          margin=self.margin, rng=self.rng, deadline=deadline,
                          max_passes=self.max_passes)
        new_keys, new_vals = _read_paths(scatter, neighbors, who, at, self.num_cells)
        # drop the replanned agents' old entries and merge the new ones in (the kept entries
        # stay sorted: only the new ones are sorted, then inserted)
        keep = ~np.isin(self.keys // self.num_cells, who)
        order = np.argsort(new_keys)
        at_keys = np.searchsorted(self.keys[keep], new_keys[order])
        self.keys = np.insert(self.keys[keep], at_keys, new_keys[order])
        self.vals = np.insert(self.vals[keep], at_keys, new_vals[order])
        self.goals[who] = goals[changed]
        self._best[who] = np.iinfo(np.int64).max
        self._stalled[who] = 0
        self.released[who] = False
        self.planned += int(changed.size)
        self.last_plan_s = time.perf_counter() - start
        return int(changed.size)

    def next_cells(self, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """``(B,)`` int64: the next guide cell of each agent, -1 where it has none."""
        key = np.asarray(rows, dtype=np.int64) * self.num_cells + np.asarray(cells, np.int64)
        out = np.full(key.shape[0], -1, dtype=np.int64)
        if self.keys.size == 0:
            return out
        at = np.minimum(np.searchsorted(self.keys, key), self.keys.size - 1)
        hit = self.keys[at] == key
        out[hit] = self.vals[at[hit]]
        return out

    def _stalled_after(self, rows: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The release rule's stall counts of ``rows`` once this step (distances ``d``) is
        counted: 0 on a new least distance or on the goal, else one more."""
        return np.where((d < self._best[rows]) | (d == 0), 0, self._stalled[rows] + 1)

    def observe(self, rows: np.ndarray, togo: np.ndarray) -> None:
        """Count one step of the release rule; ``togo``: each agent's distance to its goal."""
        if self.release_after <= 0:
            return
        rows = np.asarray(rows, dtype=np.int64)
        d = np.asarray(togo, dtype=np.int64)
        stalled = self._stalled_after(rows, d)
        self._best[rows] = np.minimum(d, self._best[rows])
        self._stalled[rows] = stalled
        self.released[rows[stalled >= self.release_after]] = True

    def released_ahead(self, rows: np.ndarray, togo: np.ndarray) -> np.ndarray:
        """``(B,)`` bool: which of ``rows`` are released once :meth:`observe` counts this step
        (``togo``), computed without changing any count (for a scorer that runs before it)."""
        rows = np.asarray(rows, dtype=np.int64)
        released = self.released[rows].copy()
        if self.release_after > 0:
            stalled = self._stalled_after(rows, np.asarray(togo, dtype=np.int64))
            released |= stalled >= self.release_after
        return released

    def moves(self, neighbors: np.ndarray, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """``(B,)`` int64: each agent's guide move (action 1-4), -1 where it has none (off its
        path, at its end, or released)."""
        nxt = self.next_cells(rows, cells)
        nxt[self.released[np.asarray(rows, dtype=np.int64)]] = -1
        table = neighbors[np.asarray(cells, dtype=np.int64)]
        match = (table == nxt[:, None]) & (nxt[:, None] >= 0)
        match[:, 0] = False
        return np.where(match.any(axis=1), match.argmax(axis=1), -1)


class RollingGuidePaths(GuidePaths):
    """Guide paths refined ``budget`` searches per step (``guide_budget = K > 0``), or as many
    as ``cells`` expanded cells per agent allow (``guide_cells``; module docstring "Amortized
    planning"): the same guide move, release rule and interface as
    :class:`GuidePaths`, planned by :class:`~mapf_env.planners.rolling_scatter.RollingScatter`.
    Every :meth:`update` call is one step of the episode (the policies call it once per step).
    """

    def __init__(self, num_rows: int, num_cells: int, *, budget: int = 0, cells: int = 0,
                 margin: int = 10,
                 max_passes: int = 10, seed: int | None = None, release_after: int = 0,
                 deeper_first: bool = False) -> None:
        super().__init__(num_rows, num_cells, margin=margin, max_passes=max_passes, seed=seed,
                         release_after=release_after)
        _check_budget(budget, cells)
        if int(budget) == 0 and int(cells) == 0:
            raise MapfEnvError("expected guide_budget >= 1 or guide_cells >= 1 for rolling "
                               "guide paths")
        self.budget = int(budget)
        self.cells = int(cells)
        self.deeper_first = bool(deeper_first)
        self.clock = -1
        self._managed = False
        self._refined_at = -2
        self.searches = 0
        self.rolling: RollingScatter | None = None

    def begin_step(self) -> None:
        """A policy's new step (its ``act``): the :meth:`update` calls until the next
        ``begin_step`` belong to it and share one budget (a scorer that reads the guide may
        call :meth:`update` before the policy does). Without it every call is a step."""
        self._managed = True
        self.clock += 1

    def update(self, neighbors: np.ndarray, dist: Any, rows: np.ndarray, cells: np.ndarray,
               goals: np.ndarray, dist_rows: np.ndarray | None = None) -> int:
        """One step: shortest paths for the agents among ``rows`` whose goal changed, then at
        most ``budget`` searches of the running pass; returns how many goals changed."""
        start = time.perf_counter()
        if not self._managed:   # used alone: every call is a step
            self.clock += 1
        rows = np.asarray(rows, dtype=np.int64)
        goals = np.asarray(goals, dtype=np.int64)
        drows = np.asarray(dist_rows if dist_rows is not None else rows, dtype=np.int64)
        table = dist if isinstance(dist, np.ndarray) else dist.table
        if self.rolling is None:
            if rows.size == 0:
                return 0
            self.reserve(neighbors, table, drows, np.asarray(cells))
        assert self.rolling is not None
        self.rolling.advance(self.clock)
        changed = np.flatnonzero(self.goals[rows] != goals)
        if changed.size:
            who = rows[changed]
            if self.rolling.passes == 0:   # the first step walks every path and searches none
                self._refined_at = self.clock
            self.rolling.start(who, drows[changed], np.asarray(cells)[changed],
                               goals[changed], table)
            self.goals[who] = goals[changed]
            self._best[who] = np.iinfo(np.int64).max
            self._stalled[who] = 0
            self.released[who] = False
            self.planned += int(changed.size)
        if self._refined_at != self.clock:   # one budget a step, however many calls
            self._refined_at = self.clock
            self.searches += self.rolling.refine(
                self.budget if self.budget > 0 else rows.size, rows, drows, np.asarray(cells),
                goals, table, expansions=self.cells * int(rows.size))
        self.last_plan_s = time.perf_counter() - start
        return int(changed.size)

    def reserve(self, neighbors: np.ndarray, table: np.ndarray, drows: np.ndarray,
                cells: np.ndarray) -> None:
        """Allocate (and touch) the planner's tables for agents at ``cells`` with distance
        rows ``table[drows]``: memory only, no path (the policies call it from ``prepare`` at
        reset, or the first :meth:`update` does). The ring holds the longest path: shortest
        + margin from the start cells, and another margin for agents pushed farther before
        they are replanned."""
        d = np.asarray(table[drows, cells], dtype=np.int64)
        longest = int(d[d < self.num_cells].max(initial=0))   # unreachable: no path anyway
        self.rolling = RollingScatter(neighbors, self.goals.shape[0],
                                      longest + 2 * self.margin + 2, margin=self.margin,
                                      rng=self.rng, max_passes=self.max_passes,
                                      deeper_first=self.deeper_first)

    def next_cells(self, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        if self.rolling is None:
            return np.full(len(rows), -1, dtype=np.int64)
        return self.rolling.next_cells(rows, cells)


def _check_budget(budget: Any, cells: Any) -> None:
    for name, value in (("guide_budget", budget), ("guide_cells", cells)):
        if isinstance(value, bool) or int(value) < 0:
            raise MapfEnvError(f"expected {name} >= 0, found {value!r}")


def make_guide_paths(num_rows: int, num_cells: int, *, budget: int = 0, cells: int = 0,
                     margin: int = 10,
                     seed: int | None = None, release_after: int = 0,
                     deeper_first: bool = False) -> GuidePaths:
    """:class:`GuidePaths` (``budget`` and ``cells`` 0: every path planned in the step its goal
    changes) or :class:`RollingGuidePaths` (at most ``budget`` searches per step, and with
    ``cells`` no search started once the step expanded ``cells`` per agent on the map)."""
    _check_budget(budget, cells)
    if int(budget) == 0 and int(cells) == 0:
        return GuidePaths(num_rows, num_cells, margin=margin, seed=seed,
                          release_after=release_after)
    return RollingGuidePaths(num_rows, num_cells, budget=int(budget), cells=int(cells),
                             margin=margin, seed=seed,
                             release_after=release_after, deeper_first=deeper_first)


def _read_paths(scatter: Scatter, neighbors: np.ndarray, who: np.ndarray, cells: np.ndarray,
                num_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``(row * cells + cell, next cell)`` pairs of the paths ``scatter`` planned, read
    through its public ``apply``: every agent walks its path from its start, one call a step
    (an agent at its path's end, or without a path, has no next cell and stops)."""
    keys, vals = [], []
    at = cells.astype(np.int32).copy()
    buf = np.zeros((at.shape[0], neighbors.shape[1]), dtype=np.float64)
    index = np.arange(at.shape[0])
    for _ in range(num_cells):   # a guide path never repeats a cell
        buf.fill(0.0)
        scatter.apply(at, neighbors, buf, bonus=1.0)
        step = buf.argmax(axis=1)
        has = np.flatnonzero(buf[index, step] > 0)
        if has.size == 0:
            break
        dst = neighbors[at[has], step[has]]
        keys.append(who[has] * np.int64(num_cells) + at[has])
        vals.append(dst.astype(np.int32))
        at[has] = dst
    if not keys:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int32)
    return np.concatenate(keys), np.concatenate(vals)


def apply_guide(scores: np.ndarray, moves: np.ndarray, weight: float = float("inf")) -> None:
    """Raise each agent's guide move in ``scores`` (``(B, 5)``, higher first) in place: to the
    top (``weight = inf``) or by ``weight``; rows with ``moves < 0`` stay as they are."""
    on = np.flatnonzero(moves >= 0)
    if on.size == 0:
        return
    a = moves[on]
    if np.isinf(weight):
        finite = np.where(np.isfinite(scores[on]), scores[on], -np.inf)
        scores[on, a] = finite.max(axis=1) + 1.0
    else:
        scores[on, a] += float(weight)


class GuidePIBTPolicy(PIBTPolicy):
    """PIBT with guide paths (``make_policy("pibt:guide=true")``): distance-greedy preferences
    with each agent's guide move first (module docstring), which is the configuration generator
    of LaCAM's first PIBT rollout run one step at a time."""

    def __init__(self, *, swap: bool = True, seed: int | None = None, name: str | None = None,
                 margin: int = 10, release_after: int = 0, guide_budget: int = 0,
                 guide_cells: int = 0) -> None:
        super().__init__(swap=swap, seed=seed, name=name or "pibt:guide=true")
        self.margin = int(margin)
        self.guide_budget = int(guide_budget)
        self.guide_cells = int(guide_cells)
        _check_budget(guide_budget, guide_cells)
        self.release_after = int(release_after)
        self._guide_seed = seed
        self.guide: GuidePaths | None = None

    def reset(self, env: Any, seed: int | None = None) -> None:
        self._guide_seed = self.seed if self.seed is not None else seed
        self.guide = None
        super().reset(env, seed)   # then prepare (the guide's memory with a budget)

    def _new_guide(self) -> GuidePaths:
        return make_guide_paths(len(self._agents), self._grid.neighbors.shape[0],
                                budget=self.guide_budget, cells=self.guide_cells,
                                margin=self.margin,
                                seed=self._guide_seed, release_after=self.release_after)

    def prepare(self, env: Any) -> None:
        """:meth:`PIBTPolicy.prepare`, and with ``guide_budget`` > 0 the guide planner's
        memory (:meth:`RollingGuidePaths.reserve`; no path is planned here)."""
        super().prepare(env)
        instance = current_instance(env)
        if (self.guide_budget <= 0 and self.guide_cells <= 0) or instance is None \
                or self._dist is None:
            return
        _, _, rows = self._live(env)
        slots = self._dist.agent_row[rows]
        if (slots < 0).any():   # rows left to the first steps' fill budget
            return
        self.guide = self._new_guide()
        assert isinstance(self.guide, RollingGuidePaths)
        self.guide.reserve(self._grid.neighbors, self._dist.table, slots, instance.starts)

    def _rank(self, rows: np.ndarray, cells: np.ndarray,
              goals: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray]:
        prefs, dist, dist_rows = super()._rank(rows, cells, goals)
        neighbors = self._grid.neighbors
        if self.guide is None:
            self.guide = self._new_guide()
        # an agent still waiting for its distance row (PIBTPolicy's fill budget: the zero row)
        # is planned at the first step that has its row
        if isinstance(self.guide, RollingGuidePaths):
            self.guide.begin_step()
        ready = np.flatnonzero(dist_rows != getattr(dist, "zero_row", -1))
        self.guide.update(neighbors, dist, rows[ready], cells[ready], goals[ready],
                          dist_rows=dist_rows[ready])
        if self.release_after > 0:
            self.guide.observe(rows[ready], dist.lookup(dist_rows[ready], cells[ready]))
        apply_guide(prefs, self.guide.moves(neighbors, rows, cells))
        return prefs, dist, dist_rows
