"""Corridor and corridor-target reasoning for CBS (after Li et al., "Pairwise symmetry reasoning
for multi-agent path finding search", AIJ 2021), with soundness arguments of our own.

A *corridor* is a maximal chain ``c_0, c_1, ..., c_L`` of cells in which every inner cell
``c_1 .. c_{L-1}`` has exactly two passable neighbours (its predecessor and successor in the
chain) and the endpoints ``c_0``, ``c_L`` do not. It is a property of the map, found once per
cell. Two agents cannot pass each other inside it. Times below are lower bounds computed under
the agent's vertex and edge constraints with waiting always allowed
(:func:`~mapf_env.planners.astar.earliest_arrivals`); lower bounds keep every rule sound.

**Corridor (swap) rule.** Agent ``a1`` leaves the corridor at ``c_L`` and ``a2`` at ``c_0``, and
they must pass each other: not both start inside with ``a1`` already beyond ``a2``. Let
``tau_1`` be ``a1``'s first arrival at ``c_L``. If ``tau_1 < t1'``, where ``t1'`` bounds the
first arrival at ``c_L`` *not* from ``c_{L-1}``, then ``a1`` arrives from inside: since its last
visit to ``c_0`` (or since time 0, if it started inside and never was at ``c_0``) it was in the
interior. Same for ``a2`` towards ``c_0``. Two such traversals in opposite directions cannot
overlap in time (order on a line is kept without vertex or swap conflicts), so one agent is
out before the other one last leaves its own entrance. If ``a1`` is first, ``a2`` was at ``c_L``
after ``tau_1`` and then needs ``L`` steps: ``tau_2 >= max(e_1(c_L) + 1, e_2(c_L)) + L =: B_2``.
Symmetrically ``tau_1 >= max(e_2(c_0) + 1, e_1(c_0)) + L =: B_1``. So every solution keeps
``a1`` off ``c_L`` during ``[0, min(t1' - 1, B_1 - 1)]`` or ``a2`` off ``c_0`` during
``[0, min(t2' - 1, B_2 - 1)]``: those range constraints are the two branches. With both agents
entering from outside this is the rule of Li et al. (with the bypass time measured by removing
only the directed edge into the far end, which is what the argument needs); with starts inside
the corridor the range constraints sit at the corridor's ends instead of at the other agent's
start, so one split decides which agent leaves the corridor first.

**Corridor-target rule.** The goal ``g = c_j`` of agent ``m`` is an inner cell, and agent ``o``
passes ``g`` on its way out at endpoint ``X`` (``Z`` is the other endpoint, ``j_X`` and ``j_Z``
the distances from ``g``), starting outside the interior or on ``Z``'s side of ``g``. Let
``T_m`` be ``m``'s final arrival at ``g``; ``o`` can be at ``g`` only before ``T_m``. If ``o``
first reaches ``X`` from inside (before ``t_o'``, as above), it crossed ``g`` at some
``pi < T_m``, and then ``T_m`` is large, by how ``m`` got to ``g`` for the last time:

* via ``X`` (``m`` ahead of ``o``): ``m`` cannot be inside while ``o`` passes it, so it entered at
  ``X`` after ``o`` left: ``T_m >= max(e_o(X) + 1, e_m(X)) + j_X``;
* via ``Z`` (``m`` behind ``o``): ``T_m >= max(e_m(Z) + j_Z, e_o(g) + 1)``;
* staying inside from its start: only possible when ``m`` starts inside behind ``o``, which
  starts inside too; then ``T_m >= max(e_o(g) + 1, e_m(g))``.

With ``l`` one less than the smallest of these bounds, every solution has ``T_m > l``, or
``T_m <= l`` and ``o`` off ``X`` during ``[0, t_o' - 1]``. The branches are
``LENGTH_MIN(m, g, l)`` and ``LENGTH_MAX(m, g, l)`` plus that range constraint on ``o``. Plain
target reasoning splits at the conflict time and, where ``o`` passes behind ``m`` in a corridor,
needs one split per time step; this rule moves the split to the first time at which the
geometry allows ``o`` to pass at all.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from mapf_env.planners.astar import earliest_arrivals, index_constraints
from mapf_env.planners.constraints import (
    CONFLICT_CORRIDOR,
    CONFLICT_TARGET,
    EDGE,
    INF_TIME,
    VERTEX,
    Conflict,
    Constraint,
    agent_constraint_rows,
    path_violates,
)

if TYPE_CHECKING:  # pragma: no cover
    from mapf_env.planners.cbs import _Node, _Search, _View

#: Lower-bound arrays kept per (agent, constraint version, cut move, target cells); int32, so
#: at most 4 bytes x cells x this many (40 MB on the 10k-cell warehouse).
ARRIVAL_CACHE = 1024


def _arrives_by(path: np.ndarray, cell: int, t: int) -> bool:
    """Whether the path (staying at its last cell forever) is at ``cell`` at some time in
    ``[0, t]``: it breaks the range constraint ``cell`` during ``[0, t]``."""
    return t >= 0 and bool(np.any(path[: t + 1] == cell))


def _range_end(bound: int) -> int:
    """Last time of a range constraint that holds before ``bound`` (forever if unbounded)."""
    return INF_TIME if bound >= INF_TIME - 1 else bound - 1


class Corridor(NamedTuple):
    """A maximal chain of degree-2 cells with its two endpoints: ``cells[0]``, ``cells[-1]``."""

    cells: tuple[int, ...]
    index: dict[int, int]

    @property
    def length(self) -> int:
        return len(self.cells) - 1

    def inner(self, cell: int) -> int:
        """Position of ``cell`` if it is an inner cell, else -1."""
        i = self.index.get(int(cell), -1)
        return i if 0 < i < len(self.cells) - 1 else -1


def find_corridor(neighbors: np.ndarray, degree: np.ndarray, cell: int) -> Corridor | None:
    """The corridor through the degree-2 ``cell``; None if it closes into a ring (no endpoint)
    or both ends are the same cell."""
    if degree[cell] != 2:
        return None
    ends = [int(v) for v in neighbors[cell, 1:] if v >= 0]
    halves = []
    for first in ends:
        walk = [first]
        prev, cur = cell, first
        while degree[cur] == 2:
            nxt = [int(v) for v in neighbors[cur, 1:] if v >= 0 and v != prev]
            if len(nxt) != 1 or nxt[0] == cell:
                return None
            prev, cur = cur, nxt[0]
            walk.append(cur)
        halves.append(walk)
    cells = tuple(reversed(halves[0])) + (int(cell),) + tuple(halves[1])
    if cells[0] == cells[-1]:
        return None
    return Corridor(cells, {c: i for i, c in enumerate(cells)})


class CorridorReasoner:
    """Finds corridor and corridor-target splits for a search (see the module docstring)."""

    def __init__(self, search: _Search, degree: np.ndarray, *, swap: bool, target: bool) -> None:
        self.search = search
        self.degree = degree
        self.swap_rule = swap
        self.target_rule = target
        self.neighbors = search.instance.grid.neighbors
        self._corridors: dict[int, Corridor | None] = {}
        self._arrivals: dict[tuple, np.ndarray] = {}

    # -- map and bounds ---------------------------------------------------------------------
    def corridor(self, cell: int) -> Corridor | None:
        cell = int(cell)
        if cell not in self._corridors:
            found = find_corridor(self.neighbors, self.degree, cell)
            for c in (found.cells[1:-1] if found is not None else (cell,)):
                self._corridors[c] = found
        return self._corridors[cell]

    def arrivals(self, view: _View, agent: int, targets: tuple[int, ...],
                 cut: tuple[int, int] | None = None) -> np.ndarray:
        """Lower bounds on the agent's earliest arrival at every cell (exact for the relaxation
        at ``targets``), without the directed move ``cut`` if given. Computed under the
        constraints of the agent's version node (a subset of the node's own constraints, so
        still lower bounds) and cached per version."""
        search = self.search
        version = view.version[agent]
        key = (agent, version.serial, cut, targets)
        found = self._arrivals.get(key)
        if found is None:
            if len(self._arrivals) >= ARRIVAL_CACHE:
                self._arrivals.clear()
            rows = search.agent_rows(version, agent)
            rows = rows[(rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE)] if len(rows) else rows
            if cut is not None:
                rows = np.concatenate([rows.reshape(-1, 5),
                                       np.array([(EDGE, cut[0], cut[1], 0, INF_TIME)], np.int64)])
            rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
            slot_cell, slot_first, nxt, *_ = index_constraints(rows, -1)
            found = earliest_arrivals(self.neighbors, int(search.instance.starts[agent]), rows,
                                      slot_cell, slot_first, nxt, INF_TIME - 1,
                                      np.array(targets, dtype=np.int64)).astype(np.int32)
            self._arrivals[key] = found
            search.counts["reasoning_searches"] = search.counts.get("reasoning_searches", 0) + 1
        return found

    def _bypass(self, view: _View, agent: int, corridor: Corridor, end: int) -> int:
        """Lower bound on the agent's first arrival at endpoint ``end`` (0 or L) not coming
        from the corridor's inside."""
        cells = corridor.cells
        inside = cells[1] if end == 0 else cells[-2]
        target = cells[end]
        if self.degree[target] <= 1:
            return INF_TIME  # a dead end: the only way in is from the corridor
        return int(self.arrivals(view, agent, (target,), (inside, target))[target])

    # -- entry point ------------------------------------------------------------------------
    def resolve(self, view: _View, node: _Node, kind: int, a1: int, a2: int, loc1: int,
                loc2: int, t: int, cardinality: int) -> Conflict | None:
        cell = loc1 if self.degree[loc1] == 2 else loc2 if (loc2 >= 0 and self.degree[loc2] == 2) else -1
        if cell < 0:
            return None
        corridor = self.corridor(cell)
        if corridor is None:
            return None
        if self.target_rule:
            for m, o in ((a1, a2), (a2, a1)):
                found = self._corridor_target(view, corridor, m, o, t, cardinality)
                if found is not None:
                    self.search.counts["corridor_target"] += 1
                    return found
        if self.swap_rule and kind != CONFLICT_TARGET:
            found = self._swap(view, corridor, a1, a2, t, cardinality)
            if found is not None:
                self.search.counts["corridor"] += 1
                return found
        return None

    # -- the swap rule ----------------------------------------------------------------------
    @staticmethod
    def _exit(path: np.ndarray, corridor: Corridor, t: int) -> int:
        """The endpoint (0 or L) the path reaches first at or after ``t``; -1 if none."""
        last = corridor.length
        for k in range(min(t, len(path) - 1), len(path)):
            i = corridor.index.get(int(path[k]), -1)
            if i == 0 or i == last:
                return i
        return -1

    def _swap(self, view: _View, corridor: Corridor, a1: int, a2: int, t: int,
              cardinality: int) -> Conflict | None:
        paths = view.paths
        ends = {a: self._exit(paths[a], corridor, t) for a in (a1, a2)}
        if ends[a1] < 0 or ends[a2] < 0 or ends[a1] == ends[a2]:
            return None
        last = corridor.length
        right, left = (a1, a2) if ends[a1] == last else (a2, a1)  # right leaves at c_L
        starts = self.search.instance.starts
        s_right, s_left = corridor.inner(starts[right]), corridor.inner(starts[left])
        if s_right >= 0 and s_left >= 0 and s_right > s_left:
            return None  # both start inside, already past each other
        c0, cl = corridor.cells[0], corridor.cells[-1]
        e_right = self.arrivals(view, right, (c0, cl))
        e_left = self.arrivals(view, left, (c0, cl))
        b_right = max(int(e_left[c0]) + 1, int(e_right[c0])) + last  # right at c_L if left first
        b_left = max(int(e_right[cl]) + 1, int(e_left[cl])) + last
        # the bypass bounds can only shorten the ranges: give up before computing them if
        # even the longest ranges leave a current path valid
        if not (_arrives_by(paths[right], cl, b_right - 1)
                and _arrives_by(paths[left], c0, b_left - 1)):
            return None
        t_right = _range_end(min(self._bypass(view, right, corridor, last), b_right))
        t_left = _range_end(min(self._bypass(view, left, corridor, 0), b_left))
        if not (_arrives_by(paths[right], cl, t_right) and _arrives_by(paths[left], c0, t_left)):
            return None
        b1 = (Constraint.vertex(right, cl, 0, t_right),)
        b2 = (Constraint.vertex(left, c0, 0, t_left),)
        return Conflict(CONFLICT_CORRIDOR, right, left, cl, c0, t, cardinality, b1, b2)

    # -- the corridor-target rule -----------------------------------------------------------
    def _corridor_target(self, view: _View, corridor: Corridor, m: int, o: int, t: int,
                         cardinality: int) -> Conflict | None:
        instance = self.search.instance
        goal = int(instance.goals[m])
        j = corridor.inner(goal)
        if j < 0:
            return None
        path_m, path_o = view.paths[m], view.paths[o]
        visits = np.flatnonzero(path_o == goal)
        if visits.size == 0:
            return None
        last = corridor.length
        x = self._exit(path_o, corridor, int(visits[-1]))
        if x < 0:
            return None
        z = last - x
        q = corridor.inner(instance.starts[o])
        if q >= 0 and (q - j) * (x - j) > 0:
            return None  # o starts between g and X: it need not pass g
        cx, cz = corridor.cells[x], corridor.cells[z]
        j_x, j_z = abs(x - j), abs(z - j)
        e_o = self.arrivals(view, o, (cx, goal))
        e_m = self.arrivals(view, m, (cx, cz, goal))
        bound = min(max(int(e_o[cx]) + 1, int(e_m[cx])) + j_x,
                    max(int(e_m[cz]) + j_z, int(e_o[goal]) + 1))
        s_m = corridor.inner(instance.starts[m])
        if q >= 0 and s_m >= 0 and abs(s_m - x) > abs(q - x):
            bound = min(bound, max(int(e_o[goal]) + 1, int(e_m[goal])))
        length = bound - 1
        if len(path_m) - 1 > length or length >= INF_TIME - 1:
            return None  # the first branch would not change m's path
        t_o = self._bypass(view, o, corridor, x)
        if t_o < 1:
            return None
        b1 = (Constraint.length_min(m, goal, length),)
        b2 = (Constraint.length_max(m, goal, length),
              Constraint.vertex(o, cx, 0, _range_end(t_o)))
        if not path_violates(path_o, agent_constraint_rows(b2, o)):
            return None
        return Conflict(CONFLICT_TARGET, m, o, goal, cx, t, cardinality, b1, b2)
