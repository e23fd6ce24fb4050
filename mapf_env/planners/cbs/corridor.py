"""Corridor reasoning for CBS (after Li et al., "Pairwise symmetry reasoning for multi-agent path
finding search", AIJ 2021), with soundness arguments of our own, and the corridor map and
arrival bounds that corridor-target reasoning (:mod:`.corridor_target`) shares.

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
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mapf_env.planners.astar import earliest_arrivals, index_constraints
from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.protocols import ConflictRow
from mapf_env.planners.constraints import (
    CONFLICT_CORRIDOR,
    CONFLICT_TARGET,
    EDGE,
    INF_TIME,
    VERTEX,
    Conflict,
    Constraint,
)

#: Lower-bound arrays kept per (agent, constraint version, cut move, target cells); int32, so
#: at most 4 bytes x cells x this many (40 MB on the 10k-cell warehouse).
ARRIVAL_CACHE = 1024


def _arrives_by(path: np.ndarray, cell: int, t: int) -> bool:
    """Whether the path (staying at its last cell forever) is at ``cell`` at some time in
    ``[0, t]``: it breaks the range constraint ``cell`` during ``[0, t]``."""
    return t >= 0 and bool(np.any(path[: t + 1] == cell))


def range_end(bound: int) -> int:
    """Last time of a range constraint that holds before ``bound`` (forever if unbounded)."""
    return INF_TIME if bound >= INF_TIME - 1 else bound - 1


class Corridor(NamedTuple):
    """A maximal chain of degree-2 cells with its two endpoints: ``cells[0]``, ``cells[-1]``."""

    cells: tuple[int, ...]
    position: dict[int, int]

    @property
    def length(self) -> int:
        return len(self.cells) - 1

    def inner(self, cell: int) -> int:
        """Position of ``cell`` if it is an inner cell, else -1."""
        i = self.position.get(int(cell), -1)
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


def conflict_corridor(corridors: CorridorMap, row: ConflictRow) -> Corridor | None:
    """The corridor of a conflict's degree-2 cell (``loc1`` first), if there is one."""
    degree = corridors.degree
    loc1, loc2 = row.loc1, row.loc2
    cell = loc1 if degree[loc1] == 2 else loc2 if (loc2 >= 0 and degree[loc2] == 2) else -1
    return None if cell < 0 else corridors.corridor(cell)


def path_exit(path: np.ndarray, corridor: Corridor, t: int) -> int:
    """The endpoint (0 or L) the path reaches first at or after ``t``; -1 if none."""
    last = corridor.length
    for k in range(min(t, len(path) - 1), len(path)):
        i = corridor.position.get(int(path[k]), -1)
        if i == 0 or i == last:
            return i
    return -1


class CorridorMap:
    """The corridors of a map (found once per cell) and the agents' arrival lower bounds,
    shared by the corridor and corridor-target reasoners of one search."""

    def __init__(self, ctx: SearchContext) -> None:
        self.ctx = ctx
        self.neighbors = ctx.instance.grid.neighbors
        self.degree = (self.neighbors[:, 1:] >= 0).sum(axis=1)
        self._corridors: dict[int, Corridor | None] = {}
        self._arrivals: dict[tuple, np.ndarray] = {}

    def corridor(self, cell: int) -> Corridor | None:
        cell = int(cell)
        if cell not in self._corridors:
            found = find_corridor(self.neighbors, self.degree, cell)
            for c in (found.cells[1:-1] if found is not None else (cell,)):
                self._corridors[c] = found
        return self._corridors[cell]

    def arrivals(self, view: NodeView, agent: int, targets: tuple[int, ...],
                 cut: tuple[int, int] | None = None) -> np.ndarray:
        """Lower bounds on the agent's earliest arrival at every cell (exact for the relaxation
        at ``targets``), without the directed move ``cut`` if given. Computed under the
        constraints of the agent's version node (a subset of the node's own constraints, so
        still lower bounds) and cached per version."""
        ctx = self.ctx
        version = view.version[agent]
        key = (agent, version.serial, cut, targets)
        found = self._arrivals.get(key)
        if found is None:
            if len(self._arrivals) >= ARRIVAL_CACHE:
                self._arrivals.clear()
            rows = ctx.agent_rows(version, agent)
            rows = rows[(rows[:, 0] == VERTEX) | (rows[:, 0] == EDGE)] if len(rows) else rows
            if cut is not None:
                rows = np.concatenate([rows.reshape(-1, 5),
                                       np.array([(EDGE, cut[0], cut[1], 0, INF_TIME)], np.int64)])
            rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
            slot_cell, slot_first, nxt, *_ = index_constraints(rows, -1)
            found = earliest_arrivals(self.neighbors, int(ctx.instance.starts[agent]), rows,
                                      slot_cell, slot_first, nxt, INF_TIME - 1,
                                      np.array(targets, dtype=np.int64)).astype(np.int32)
            self._arrivals[key] = found
            ctx.count("reasoning_searches")
        return found

    def bypass(self, view: NodeView, agent: int, corridor: Corridor, end: int) -> int:
        """Lower bound on the agent's first arrival at endpoint ``end`` (0 or L) not coming
        from the corridor's inside."""
        cells = corridor.cells
        inside = cells[1] if end == 0 else cells[-2]
        target = cells[end]
        if self.degree[target] <= 1:
            return INF_TIME  # a dead end: the only way in is from the corridor
        return int(self.arrivals(view, agent, (target,), (inside, target))[target])


class CorridorReasoner:
    """The swap rule: head-on agents in a corridor split by range constraints at its ends."""

    name = "corridor"

    def __init__(self, ctx: SearchContext, corridors: CorridorMap) -> None:
        self.ctx = ctx
        self.map = corridors

    def resolve(self, view: NodeView, node: CTNode, row: ConflictRow,
                cardinality: int) -> Conflict | None:
        if row.kind == CONFLICT_TARGET:
            return None
        corridor = conflict_corridor(self.map, row)
        if corridor is None:
            return None
        found = self._swap(view, corridor, row.a1, row.a2, row.t, cardinality)
        if found is not None:
            self.ctx.count("corridor")
        return found

    def _swap(self, view: NodeView, corridor: Corridor, a1: int, a2: int, t: int,
              cardinality: int) -> Conflict | None:
        paths = view.paths
        ends = {a: path_exit(paths[a], corridor, t) for a in (a1, a2)}
        if ends[a1] < 0 or ends[a2] < 0 or ends[a1] == ends[a2]:
            return None
        last = corridor.length
        right, left = (a1, a2) if ends[a1] == last else (a2, a1)  # right leaves at c_L
        starts = self.ctx.instance.starts
        s_right, s_left = corridor.inner(starts[right]), corridor.inner(starts[left])
        if s_right >= 0 and s_left >= 0 and s_right > s_left:
            return None  # both start inside, already past each other
        c0, cl = corridor.cells[0], corridor.cells[-1]
        e_right = self.map.arrivals(view, right, (c0, cl))
        e_left = self.map.arrivals(view, left, (c0, cl))
        b_right = max(int(e_left[c0]) + 1, int(e_right[c0])) + last  # right at c_L if left first
        b_left = max(int(e_right[cl]) + 1, int(e_left[cl])) + last
        # the bypass bounds can only shorten the ranges: give up before computing them if
        # even the longest ranges leave a current path valid
        if not (_arrives_by(paths[right], cl, b_right - 1)
                and _arrives_by(paths[left], c0, b_left - 1)):
            return None
        t_right = range_end(min(self.map.bypass(view, right, corridor, last), b_right))
        t_left = range_end(min(self.map.bypass(view, left, corridor, 0), b_left))
        if not (_arrives_by(paths[right], cl, t_right) and _arrives_by(paths[left], c0, t_left)):
            return None
        b1 = (Constraint.vertex(right, cl, 0, t_right),)
        b2 = (Constraint.vertex(left, c0, 0, t_left),)
        return Conflict(CONFLICT_CORRIDOR, right, left, cl, c0, t, cardinality, b1, b2)
