"""Symmetry reasoning for CBS (Li et al., "Pairwise symmetry reasoning for multi-agent path
finding search", AIJ 2021): split a conflict with constraints that cut away whole families of
symmetric collisions at once, where plain CBS would need one CT level per wait.

Each technique returns a :class:`~mapf_env.planners.constraints.Conflict` whose two branches
still cover every solution of the node (so the search stays optimal) while excluding the current
paths, or ``None`` when it does not apply.

* **Target reasoning**: ``a1`` has finished at its goal ``g`` by ``t`` and ``a2`` is at ``g`` at
  ``t``. Branches: ``a1``'s final arrival is after ``t`` (``LENGTH_MIN``), or it is at most ``t``
  and then every other agent keeps off ``g`` from ``t`` on (``LENGTH_MAX``).
* **Corridor and corridor-target reasoning** (head-on agents in a corridor; an agent passing
  another one's goal inside a corridor): :mod:`mapf_env.planners.cbs_corridor`.
* **Rectangle reasoning**: two agents cross an open rectangle ``R`` on the same wavefront: in
  coordinates flipped so that both move towards larger rows and columns, each is at cell ``x``
  of ``R`` at time ``T(x) = phi + row(x) + col(x)``. Barriers: ``a1`` (crossing ``R``
  horizontally) is kept off the far column of ``R`` at the wavefront times, ``a2`` (crossing
  vertically) off the far row. Soundness, checked for every rectangle before it is used, with
  ``e_i(x)`` agent ``i``'s earliest arrival time at ``x``: ``e_i(x) >= T(x)`` on ``R``; the
  agent cannot be on the outer neighbour of the near side it does not cross at ``T`` (above
  ``R`` for ``a1``, left of ``R`` for ``a2``), nor on the outer neighbours of the far sides at
  ``T - 2``. Then an agent on its barrier at the barrier time has moved, step by step back in
  time, monotonically across ``R`` on the wavefront: ``a1`` from the far column to the near
  column, ``a2`` from the far row to the near row. A left-right and a top-bottom 4-connected
  path in a rectangle share a cell, and both agents are there at ``T`` of that cell: a vertex
  conflict. So no solution has both agents on their barriers, and the two branches cover all
  solutions. (Li et al. choose the rectangle from MDD singletons, as done here, but state the
  conditions differently; the explicit check keeps this version provably sound.) The argument
  uses only the checked conditions, not where the corners came from, so the opt-in
  ``generalised_rectangles`` may take corners where the MDD is wider than one cell.

The earliest-arrival times come from relaxed searches (vertex and edge constraints only), which
makes them lower bounds and keeps the range and barrier constraints sound.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mapf_env.planners.astar import earliest_arrivals, index_constraints
from mapf_env.planners.cbs_corridor import CorridorReasoner
from mapf_env.planners.constraints import (
    CONFLICT_RECTANGLE,
    CONFLICT_TARGET,
    CONFLICT_VERTEX,
    EDGE,
    VERTEX,
    Conflict,
    Constraint,
    agent_constraint_rows,
    path_violates,
)

if TYPE_CHECKING:  # pragma: no cover
    from mapf_env.planners.cbs import _Node, _Search, _View


class SymmetryReasoner:
    """Applies the enabled reasoning techniques of a search to its chosen conflicts."""

    def __init__(self, search: _Search) -> None:
        self.search = search
        cbs = search.cbs
        self.target = cbs.target_reasoning
        self.rectangle = cbs.rectangle_reasoning
        self.generalised = cbs.rectangle_reasoning and cbs.generalised_rectangles
        if self.generalised:
            search.counts["rectangle_generalised"] = 0
        neighbors = search.instance.grid.neighbors
        self.degree = (neighbors[:, 1:] >= 0).sum(axis=1)
        self.corridors = None
        if cbs.corridor_reasoning or cbs.corridor_target_reasoning:
            self.corridors = CorridorReasoner(search, self.degree, swap=cbs.corridor_reasoning,
                                              target=cbs.corridor_target_reasoning)

    def resolve(self, view: _View, node: _Node, kind: int, a1: int, a2: int, loc1: int,
                loc2: int, t: int, cardinality: int) -> Conflict | None:
        if self.corridors is not None:
            found = self.corridors.resolve(view, node, kind, a1, a2, loc1, loc2, t, cardinality)
            if found is not None:
                return found
        if kind == CONFLICT_TARGET:
            if not self.target:
                return None
            self.search.counts["target"] += 1
            return Conflict(kind, a1, a2, loc1, -1, t, cardinality,
                            (Constraint.length_min(a1, loc1, t),),
                            (Constraint.length_max(a1, loc1, t),))
        if self.rectangle and kind == CONFLICT_VERTEX:
            found = self._rectangle(view, node, a1, a2, loc1, t, cardinality)
            if found is not None:
                self.search.counts["rectangle"] += 1
                return found
        return None

    # -- rectangle reasoning --------------------------------------------------------------------
    def _candidates(self, path: np.ndarray, mdd, cell: int, t: int) -> tuple[list[int], list[int]]:
        """Times of the agent's path usable as the corners of its rectangle: before ``t`` (the
        near corner) and after it (the far corner), best first.

        The path moves straight (Manhattan-optimally) to ``cell`` from every time of an interval
        ``[a, t]`` and from it over ``[t, b]``. The singleton rule (Li et al.) takes the earliest
        time of ``[a, t]`` and the latest of ``[t, b]`` where the MDD is the path's cell alone.
        With ``generalised_rectangles`` the interval ends ``a`` and ``b`` follow as further
        candidates even where the MDD is wider there (no singleton may exist at all: an agent
        with an equal-cost alternative route into or out of the rectangle). Only the candidates
        change: every rectangle is still checked for soundness in :meth:`_rectangle`.
        """
        width = self.search.instance.grid.width
        r, c = divmod(cell, width)
        last = len(path) - 1
        times = np.arange(last + 1)
        manhattan = np.abs(path // width - r) + np.abs(path % width - c)
        # the path moves straight at (from) the cell between ts and t (t and tg)
        straight = np.flatnonzero(manhattan == np.abs(t - times))
        before = straight[straight <= t].tolist()
        after = straight[straight >= t][::-1].tolist()
        first = next((ts for ts in before if mdd.only(ts) == path[ts]), None)
        final = next((tg for tg in after if mdd.only(tg) == path[tg]), None)
        starts = [] if first is None else [first]
        goals = [] if final is None else [final]
        if self.generalised:
            # the ends of the straight run: the largest rectangle the path itself spans
            if before and before[0] not in starts:
                starts.append(before[0])
            if after and after[0] not in goals:
                goals.append(after[0])
        return starts, goals

    def _corner_pairs(self, paths, mdds, cell: int,
                      t: int) -> list[tuple[list[tuple[int, int]], bool]]:
        """Corner choices ``([(start1, goal1), (start2, goal2)], generalised)`` to try, the
        singleton rule's choice first; ``generalised`` marks a choice with a corner the
        singleton rule would not take (none unless ``generalised_rectangles``)."""
        options = []
        for i in range(2):
            starts, goals = self._candidates(paths[i], mdds[i], cell, t)
            single = {ts for ts in starts + goals if mdds[i].only(ts) == paths[i][ts]}
            options.append([((int(paths[i][s]), int(paths[i][g])),
                              s not in single or g not in single)
                             for s in starts for g in goals])
            if not options[i]:
                return []
        return [([c1, c2], w1 or w2) for c1, w1 in options[0] for c2, w2 in options[1]]

    def _rectangle(self, view: _View, node: _Node, a1: int, a2: int, cell: int, t: int,
                   cardinality: int) -> Conflict | None:
        search = self.search
        paths = (view.paths[a1], view.paths[a2])
        if t >= len(paths[0]) - 1 or t >= len(paths[1]) - 1:
            return None  # an agent at its goal: target reasoning's case
        mdds = (search.mdd(view, a1), search.mdd(view, a2))
        arrivals: dict[int, tuple[int, np.ndarray]] = {}
        for corners, generalised in self._corner_pairs(paths, mdds, cell, t):
            geometry = _RectangleGeometry.build(search.instance.grid, corners, cell, t)
            if geometry is None:
                continue
            found = self._split(view, node, geometry, a1, a2, cell, t, cardinality, arrivals)
            if found is not None:
                if generalised:
                    search.counts["rectangle_generalised"] += 1
                return found
        return None

    def _split(self, view: _View, node: _Node, geometry: _RectangleGeometry, a1: int, a2: int,
               cell: int, t: int, cardinality: int,
               arrivals: dict[int, tuple[int, np.ndarray]]) -> Conflict | None:
        """The rectangle conflict of ``geometry`` if it is sound for one assignment of the
        horizontal and vertical roles and its barriers exclude both current paths."""
        for horizontal, vertical in ((a1, a2), (a2, a1)):
            ok = True
            for agent, role in ((horizontal, "h"), (vertical, "v")):
                if not geometry.holds(self._lower_bounds(agent, None), role):
                    # exact arrivals up to a larger horizon serve a smaller one as well
                    if agent not in arrivals or arrivals[agent][0] < geometry.horizon:
                        arrivals[agent] = (geometry.horizon,
                                           self._exact_arrivals(node, agent, geometry.horizon))
                    if not geometry.holds(arrivals[agent][1], role):
                        ok = False
                        break
            if not ok:
                continue
            b1 = tuple(Constraint.vertex(horizontal, loc, time, time)
                       for loc, time in geometry.barrier("h"))
            b2 = tuple(Constraint.vertex(vertical, loc, time, time)
                       for loc, time in geometry.barrier("v"))
            if not b1 or not b2:
                continue
            ph = view.paths[horizontal]
            pv = view.paths[vertical]
            if (path_violates(ph, agent_constraint_rows(b1, horizontal))
                    and path_violates(pv, agent_constraint_rows(b2, vertical))):
                return Conflict(CONFLICT_RECTANGLE, horizontal, vertical, cell, -1, t,
                                cardinality, b1, b2)
        return None

    def _lower_bounds(self, agent: int, _unused) -> np.ndarray:
        return self.search.instance.grid.distances(int(self.search.instance.starts[agent]))

    def _exact_arrivals(self, node: _Node, agent: int, horizon: int) -> np.ndarray:
        rows = self.search.agent_rows(node, agent)
        rows = np.ascontiguousarray(rows[(rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE)]
                                    if len(rows) else rows.reshape(-1, 5), dtype=np.int64)
        slot_cell, slot_first, nxt, *_ = index_constraints(rows, -1)
        self.search.counts["reasoning_searches"] = self.search.counts.get("reasoning_searches", 0) + 1
        return earliest_arrivals(self.search.instance.grid.neighbors,
                                 int(self.search.instance.starts[agent]), rows, slot_cell,
                                 slot_first, nxt, int(horizon), np.zeros(0, dtype=np.int64))


class _RectangleGeometry:
    """A rectangle in coordinates flipped so that both agents move to larger rows and columns
    (``r' = sr * row``, ``c' = sc * col``) with wavefront time ``T = phi + r' + c'``."""

    __slots__ = ("grid", "sr", "sc", "r0", "r1", "c0", "c1", "phi", "horizon")

    @classmethod
    def build(cls, grid, corners, cell: int, t: int) -> _RectangleGeometry | None:
        (s1, g1), (s2, g2) = corners
        w = grid.width
        (s1r, s1c), (g1r, g1c) = divmod(s1, w), divmod(g1, w)
        (s2r, s2c), (g2r, g2c) = divmod(s2, w), divmod(g2, w)
        if (g1r - s1r) * (g2r - s2r) < 0 or (g1c - s1c) * (g2c - s2c) < 0:
            return None  # not the same directions
        sr = int(np.sign(g1r - s1r) or np.sign(g2r - s2r))
        sc = int(np.sign(g1c - s1c) or np.sign(g2c - s2c))
        if sr == 0 or sc == 0:
            return None
        self = cls()
        self.grid, self.sr, self.sc = grid, sr, sc
        self.r0, self.r1 = max(sr * s1r, sr * s2r), min(sr * g1r, sr * g2r)
        self.c0, self.c1 = max(sc * s1c, sc * s2c), min(sc * g1c, sc * g2c)
        if self.r0 >= self.r1 or self.c0 >= self.c1:
            return None  # a line, not a rectangle
        vr, vc = divmod(cell, w)
        self.phi = t - (sr * vr + sc * vc)
        if self.phi + self.r0 + self.c0 < 0:
            return None
        self.horizon = self.phi + self.r1 + self.c1 + 2
        return self

    def _cells(self, rps: np.ndarray, cps: np.ndarray) -> np.ndarray:
        """Flat ids of flipped coordinates, -1 outside the map or blocked."""
        rows, cols = self.sr * rps, self.sc * cps
        grid = self.grid
        inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
        ids = np.where(inside, rows * grid.width + cols, 0)
        ok = inside & grid.passable.reshape(-1)[ids]
        return np.where(ok, ids, -1)

    def _checks(self, role: str) -> tuple[np.ndarray, np.ndarray]:
        """Cells and lower bounds on the agent's earliest arrival that make the rectangle sound
        for one role (module docstring)."""
        rows = np.arange(self.r0, self.r1 + 1)
        cols = np.arange(self.c0, self.c1 + 1)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        parts = [(rr.ravel(), cc.ravel(), 0)]  # inside R: not before the wavefront
        if role == "h":  # not on the outside of the near row at the wavefront time
            parts.append((np.full(cols.size, self.r0 - 1), cols, 1))
        else:  # not on the outside of the near column
            parts.append((rows, np.full(rows.size, self.c0 - 1), 1))
        parts.append((np.full(cols.size, self.r1 + 1), cols, -1))  # far sides at T - 2
        parts.append((rows, np.full(rows.size, self.c1 + 1), -1))
        cells = np.concatenate([self._cells(r, c) for r, c, _ in parts])
        bounds = np.concatenate([self.phi + r + c + k for r, c, k in parts])
        keep = cells >= 0
        return cells[keep], bounds[keep]

    def holds(self, arrival: np.ndarray, role: str) -> bool:
        """Whether the agent's earliest arrivals meet the soundness conditions for ``role``
        (``"h"`` crosses to the far column, ``"v"`` to the far row)."""
        cells, bounds = self._checks(role)
        return bool(np.all(arrival[cells] >= bounds))

    def barrier(self, role: str) -> list[tuple[int, int]]:
        """``(cell, time)`` of the far column (``"h"``) or the far row (``"v"``)."""
        if role == "h":
            rps = np.arange(self.r0, self.r1 + 1)
            cps = np.full(rps.size, self.c1)
        else:
            cps = np.arange(self.c0, self.c1 + 1)
            rps = np.full(cps.size, self.r1)
        cells = self._cells(rps, cps)
        times = self.phi + rps + cps
        return [(int(c), int(t)) for c, t in zip(cells, times, strict=True) if c >= 0]
