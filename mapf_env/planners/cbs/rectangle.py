"""Rectangle reasoning for CBS (Li et al., "Pairwise symmetry reasoning for multi-agent path
finding search", AIJ 2021).

Two agents cross an open rectangle ``R`` on the same wavefront: in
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
conditions differently; the explicit check keeps this version provably sound.)

The earliest-arrival times come from relaxed searches (vertex and edge constraints only), which
makes them lower bounds and keeps the range and barrier constraints sound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.planners.astar import earliest_arrivals, index_constraints
from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.protocols import ConflictRow
from mapf_env.planners.constraints import (
    CONFLICT_RECTANGLE,
    CONFLICT_VERTEX,
    EDGE,
    VERTEX,
    Conflict,
    Constraint,
    agent_constraint_rows,
    path_violates,
)


class RectangleReasoner:
    """Splits vertex conflicts of two agents crossing a rectangle by barrier constraints."""

    name = "rectangle"

    def __init__(self, ctx: SearchContext) -> None:
        self.ctx = ctx

    def resolve(self, view: NodeView, node: CTNode, row: ConflictRow,
                cardinality: int) -> Conflict | None:
        if row.kind != CONFLICT_VERTEX:
            return None
        found = self._rectangle(view, node, row.a1, row.a2, row.loc1, row.t, cardinality)
        if found is not None:
            self.ctx.count("rectangle")
        return found

    def _corners(self, path: np.ndarray, mdd, cell: int, t: int) -> tuple[int, int] | None:
        """The corners of the agent's rectangle (Li et al.'s singleton rule): the path moves
        straight (Manhattan-optimally) to ``cell`` from every time of an interval ``[a, t]``
        and from it over ``[t, b]``; the near corner is the earliest time of ``[a, t]``, the
        far corner the latest of ``[t, b]`` where the MDD is the path's cell alone."""
        width = self.ctx.instance.grid.width
        r, c = divmod(cell, width)
        last = len(path) - 1
        times = np.arange(last + 1)
        manhattan = np.abs(path // width - r) + np.abs(path % width - c)
        straight = np.flatnonzero(manhattan == np.abs(t - times))
        before = straight[straight <= t].tolist()
        after = straight[straight >= t][::-1].tolist()
        first = next((ts for ts in before if mdd.only(ts) == path[ts]), None)
        final = next((tg for tg in after if mdd.only(tg) == path[tg]), None)
        if first is None or final is None:
            return None
        return int(path[first]), int(path[final])

    def _rectangle(self, view: NodeView, node: CTNode, a1: int, a2: int, cell: int, t: int,
                   cardinality: int) -> Conflict | None:
        ctx = self.ctx
        paths = (view.paths[a1], view.paths[a2])
        if t >= len(paths[0]) - 1 or t >= len(paths[1]) - 1:
            return None  # an agent at its goal: target reasoning's case
        c1 = self._corners(paths[0], ctx.mdd(view, a1), cell, t)
        if c1 is None:
            return None
        c2 = self._corners(paths[1], ctx.mdd(view, a2), cell, t)
        if c2 is None:
            return None
        geometry = _RectangleGeometry.build(ctx.instance.grid, (c1, c2), cell, t)
        if geometry is None:
            return None
        return self._split(view, node, geometry, a1, a2, cell, t, cardinality, {})

    def _split(self, view: NodeView, node: CTNode, geometry: _RectangleGeometry, a1: int, a2: int,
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
        return self.ctx.instance.grid.distances(int(self.ctx.instance.starts[agent]))

    def _exact_arrivals(self, node: CTNode, agent: int, horizon: int) -> np.ndarray:
        rows = self.ctx.agent_rows(node, agent)
        rows = np.ascontiguousarray(rows[(rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE)]
                                    if len(rows) else rows.reshape(-1, 5), dtype=np.int64)
        slot_cell, slot_first, nxt, *_ = index_constraints(rows, -1)
        self.ctx.count("reasoning_searches")
        return earliest_arrivals(self.ctx.instance.grid.neighbors,
                                 int(self.ctx.instance.starts[agent]), rows, slot_cell,
                                 slot_first, nxt, int(horizon), np.zeros(0, dtype=np.int64))


@dataclass(frozen=True)
class _RectangleGeometry:
    """A rectangle ``[r0, r1] x [c0, c1]`` in coordinates flipped so that both agents move to
    larger rows and columns (``r' = sr * row``, ``c' = sc * col``) with wavefront time
    ``T = phi + r' + c'``; ``horizon`` bounds every time the soundness check looks at."""

    grid: GridMap
    sr: int
    sc: int
    r0: int
    r1: int
    c0: int
    c1: int
    phi: int
    horizon: int

    @classmethod
    def build(cls, grid: GridMap, corners: tuple[tuple[int, int], tuple[int, int]], cell: int,
              t: int) -> _RectangleGeometry | None:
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
        r0, r1 = max(sr * s1r, sr * s2r), min(sr * g1r, sr * g2r)
        c0, c1 = max(sc * s1c, sc * s2c), min(sc * g1c, sc * g2c)
        if r0 >= r1 or c0 >= c1:
            return None  # a line, not a rectangle
        vr, vc = divmod(cell, w)
        phi = t - (sr * vr + sc * vc)
        if phi + r0 + c0 < 0:
            return None
        return cls(grid, sr, sc, r0, r1, c0, c1, phi, phi + r1 + c1 + 2)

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
