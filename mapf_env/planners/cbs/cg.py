"""``cg``: the cardinal conflict graph heuristic (Felner et al., ICAPS 2018).

An edge for every pair of agents with a cardinal conflict: one of the two must get more
expensive, so the minimum vertex cover of the graph is admissible.
"""

from __future__ import annotations

from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.cover import minimum_vertex_cover
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.constraints import CARDINAL


class CardinalGraphHeuristic:
    """``cg``: minimum vertex cover of the cardinal conflict graph."""

    def __init__(self, ctx: SearchContext) -> None:
        self.ctx = ctx

    def conflict_pairs(self, node: CTNode) -> dict[tuple[int, int], bool]:
        """Each conflicting pair (lower id first) and whether it has a cardinal conflict."""
        pairs: dict[tuple[int, int], bool] = {}
        assert node.conflicts is not None and node.card is not None
        rows = node.conflicts[:, 1:3].tolist()
        for (a, b), c in zip(rows, node.card.tolist(), strict=True):
            key = (a, b) if a < b else (b, a)
            pairs[key] = pairs.get(key, False) or c == CARDINAL
        return pairs

    def edges(self, node: CTNode, view: NodeView) -> dict[tuple[int, int], int]:
        return {p: 1 for p, cardinal in self.conflict_pairs(node).items() if cardinal}

    def __call__(self, node: CTNode, view: NodeView) -> int:
        return minimum_vertex_cover(self.edges(node, view))
