"""Choosing the conflict a CT node is split on, and its two branches.

Conflicts are ranked by cardinality (cardinal first, when classified), then target conflicts
before the others, then earlier time, then the agent ids. The first :data:`REASONING_TRIES`
conflicts of the most urgent class are offered to the reasoner chain; the first split a
technique returns is used. Otherwise the best conflict gets the standard split (each agent
avoids it), or with disjoint splitting one agent's negative and positive constraint.
"""

from __future__ import annotations

import time

import numpy as np

from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.protocols import ConflictReasoner, ConflictRow
from mapf_env.planners.constraints import (
    CONFLICT_EDGE,
    CONFLICT_TARGET,
    UNKNOWN,
    Conflict,
    Constraint,
    standard_split,
)

#: Conflicts of the most urgent class offered to the reasoning per expansion.
REASONING_TRIES = 4

_CLASS_NAMES = ("cardinal", "semi_cardinal", "non_cardinal", "non_cardinal")


class Splitter:
    """Splits nodes of one search with its reasoner chain.

    Args:
        ctx: the search context.
        reasoners: the chain, tried in order.
        disjoint: disjoint splitting (a negative and a positive constraint of one agent).
        use_mdds: choose the disjoint split's agent by MDD width (needs classification).
    """

    def __init__(self, ctx: SearchContext, reasoners: list[ConflictReasoner], *,
                 disjoint: bool, use_mdds: bool) -> None:
        self.ctx = ctx
        self.reasoners = reasoners
        self.disjoint = disjoint
        self.use_mdds = use_mdds

    def choose(self, node: CTNode, view: NodeView) -> Conflict:
        """The split of ``node`` (module docstring)."""
        conflicts = node.conflicts
        assert conflicts is not None
        card = node.card if node.card is not None else np.full(len(conflicts), UNKNOWN, np.int8)
        kind_rank = np.where(conflicts[:, 0] == CONFLICT_TARGET, 1, 2)
        lo = np.minimum(conflicts[:, 1], conflicts[:, 2])
        hi = np.maximum(conflicts[:, 1], conflicts[:, 2])
        order = np.lexsort((hi, lo, conflicts[:, 5], kind_rank, card))
        best = int(order[0])
        cardinality = int(card[best])
        self.ctx.count(_CLASS_NAMES[cardinality])
        if self.reasoners:
            t0 = time.perf_counter()
            try:
                for idx in order[:REASONING_TRIES].tolist():
                    if card[idx] != cardinality:
                        break
                    row = ConflictRow(*(int(x) for x in conflicts[idx]))
                    for reasoner in self.reasoners:
                        found = reasoner.resolve(view, node, row, cardinality)
                        if found is not None:
                            return found
            finally:
                self.ctx.phase["reasoning"] += time.perf_counter() - t0
        kind, a1, a2, loc1, loc2, t = (int(x) for x in conflicts[best])
        b1, b2 = standard_split(kind, a1, a2, loc1, loc2, t)
        if self.disjoint:
            b1, b2 = self._disjoint(view, ConflictRow(kind, a1, a2, loc1, loc2, t))
        return Conflict(kind, a1, a2, loc1, loc2, t, cardinality, b1, b2)

    def _disjoint(self, view: NodeView,
                  row: ConflictRow) -> tuple[tuple[Constraint, ...], tuple[Constraint, ...]]:
        """Disjoint splitting: the agent keeps out (negative) or must be there (positive)."""
        kind, a1, a2, loc1, loc2, t = row
        # split on the agent whose MDD is narrower at the conflict: its positive branch is
        # more likely to push the other agents' costs up
        agent = a1
        if kind != CONFLICT_TARGET and self.use_mdds:
            w1 = self.ctx.mdd(view, a1).width(t)
            w2 = self.ctx.mdd(view, a2).width(t)
            agent = a1 if w1 <= w2 else a2
        if kind == CONFLICT_TARGET:
            agent = a2  # a positive constraint on the finished agent is the length constraint
        if kind == CONFLICT_EDGE:
            src, dst = (loc1, loc2) if agent == a1 else (loc2, loc1)
            return (Constraint.edge(agent, src, dst, t),), (Constraint.positive_edge(agent, src, dst, t),)
        return (Constraint.vertex(agent, loc1, t),), (Constraint.positive(agent, loc1, t),)
