"""Target reasoning (Li et al., "New techniques for pairwise symmetry breaking in multi-agent path
finding", ICAPS 2020).

A target conflict: ``a1`` has finished at its goal ``g`` by ``t`` and ``a2`` is at ``g`` at
``t``. Branches: ``a1``'s final arrival is after ``t`` (``LENGTH_MIN``), or it is at most ``t``
and then every other agent keeps off ``g`` from ``t`` on (``LENGTH_MAX``). Every solution lies
in one branch, and the current paths violate both.
"""

from __future__ import annotations

from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.protocols import ConflictRow
from mapf_env.planners.constraints import CONFLICT_TARGET, Conflict, Constraint


class TargetReasoner:
    """Splits target conflicts on the finished agent's path length."""

    name = "target"

    def __init__(self, ctx: SearchContext) -> None:
        self.ctx = ctx

    def resolve(self, view: NodeView, node: CTNode, row: ConflictRow,
                cardinality: int) -> Conflict | None:
        if row.kind != CONFLICT_TARGET:
            return None
        self.ctx.count("target")
        a1, loc, t = row.a1, row.loc1, row.t
        return Conflict(row.kind, a1, row.a2, loc, -1, t, cardinality,
                        (Constraint.length_min(a1, loc, t),), (Constraint.length_max(a1, loc, t),))
