"""Corridor-target reasoning for CBS (after Li et al., "Pairwise symmetry reasoning for multi-agent
path finding search", AIJ 2021), with a soundness argument of our own. Corridors, endpoints and
the lower bounds ``e_i``, ``t'`` are those of :mod:`.corridor`.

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

import numpy as np

from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.corridor import (
    Corridor,
    CorridorMap,
    conflict_corridor,
    path_exit,
    range_end,
)
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.protocols import ConflictRow
from mapf_env.planners.constraints import (
    CONFLICT_TARGET,
    INF_TIME,
    Conflict,
    Constraint,
    agent_constraint_rows,
    path_violates,
)


class CorridorTargetReasoner:
    """An agent passing another one's goal inside a corridor: split by a length constraint at
    the first time the passing is possible, plus a range constraint on the passer."""

    name = "corridor_target"

    def __init__(self, ctx: SearchContext, corridors: CorridorMap) -> None:
        self.ctx = ctx
        self.map = corridors

    def resolve(self, view: NodeView, node: CTNode, row: ConflictRow,
                cardinality: int) -> Conflict | None:
        corridor = conflict_corridor(self.map, row)
        if corridor is None:
            return None
        for m, o in ((row.a1, row.a2), (row.a2, row.a1)):
            found = self._corridor_target(view, corridor, m, o, row.t, cardinality)
            if found is not None:
                self.ctx.count("corridor_target")
                return found
        return None

    def _corridor_target(self, view: NodeView, corridor: Corridor, m: int, o: int, t: int,
                         cardinality: int) -> Conflict | None:
        instance = self.ctx.instance
        goal = int(instance.goals[m])
        j = corridor.inner(goal)
        if j < 0:
            return None
        path_m, path_o = view.paths[m], view.paths[o]
        visits = np.flatnonzero(path_o == goal)
        if visits.size == 0:
            return None
        last = corridor.length
        x = path_exit(path_o, corridor, int(visits[-1]))
        if x < 0:
            return None
        z = last - x
        q = corridor.inner(instance.starts[o])
        if q >= 0 and (q - j) * (x - j) > 0:
            return None  # o starts between g and X: it need not pass g
        cx, cz = corridor.cells[x], corridor.cells[z]
        j_x, j_z = abs(x - j), abs(z - j)
        e_o = self.map.arrivals(view, o, (cx, goal))
        e_m = self.map.arrivals(view, m, (cx, cz, goal))
        bound = min(max(int(e_o[cx]) + 1, int(e_m[cx])) + j_x,
                    max(int(e_m[cz]) + j_z, int(e_o[goal]) + 1))
        s_m = corridor.inner(instance.starts[m])
        if q >= 0 and s_m >= 0 and abs(s_m - x) > abs(q - x):
            bound = min(bound, max(int(e_o[goal]) + 1, int(e_m[goal])))
        length = bound - 1
        if len(path_m) - 1 > length or length >= INF_TIME - 1:
            return None  # the first branch would not change m's path
        t_o = self.map.bypass(view, o, corridor, x)
        if t_o < 1:
            return None
        b1 = (Constraint.length_min(m, goal, length),)
        b2 = (Constraint.length_max(m, goal, length),
              Constraint.vertex(o, cx, 0, range_end(t_o)))
        if not path_violates(path_o, agent_constraint_rows(b2, o)):
            return None
        return Conflict(CONFLICT_TARGET, m, o, goal, cx, t, cardinality, b1, b2)
