"""``wdg``: the weighted dependency graph heuristic (Li et al., IJCAI 2019).

The edge of a dependent pair (:mod:`.dg`) weighs the true increase of the pair's cost, found
by a small CBS on the two agents under their constraints (:func:`~mapf_env.planners.cbs.search.pair_search`)
and cached per constraint version. When that CBS hits its node budget, its proven lower bound
is used, which keeps the weight admissible.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mapf_env.planners.base import PlannerStats
from mapf_env.planners.cbs.context import SearchContext, SearchTimeout
from mapf_env.planners.cbs.dg import DependencyGraphHeuristic
from mapf_env.planners.cbs.node import CTNode, NodeView

#: ``(view, a, b) -> (status, paths, stats)`` of the two-agent search of ``a`` and ``b`` under
#: their constraints at the view's node.
PairSolver = Callable[[NodeView, int, int], tuple[str, list[np.ndarray], PlannerStats]]


class WeightedDependencyGraphHeuristic(DependencyGraphHeuristic):
    """``wdg``: weighted minimum vertex cover, edge weights from two-agent CBS searches."""

    def __init__(self, ctx: SearchContext, solve_pair: PairSolver) -> None:
        super().__init__(ctx)
        self.solve_pair = solve_pair
        self.weight_cache: dict[tuple[int, int, int, int], int] = {}
        self.sub_stats = {"calls": 0, "hl_generated": 0, "ll_calls": 0, "unsolved": 0}
        ctx.stats.extra["wdg"] = self.sub_stats

    def edges(self, node: CTNode, view: NodeView) -> dict[tuple[int, int], int]:
        return {(a, b): self.weight(view, a, b) for a, b in self.dependent_pairs(node, view)}

    def weight(self, view: NodeView, a: int, b: int) -> int:
        key = (a, view.version[a].serial, b, view.version[b].serial)
        found = self.weight_cache.get(key)
        if found is None:
            found = self._solve_pair(view, a, b)
            if len(self.weight_cache) > 500_000:
                self.weight_cache.clear()
            self.weight_cache[key] = found
        return found

    def _solve_pair(self, view: NodeView, a: int, b: int) -> int:
        status, paths, stats = self.solve_pair(view, a, b)
        self.sub_stats["calls"] += 1
        self.sub_stats["hl_generated"] += stats.hl_generated
        self.sub_stats["ll_calls"] += stats.ll_calls
        base = int(view.costs[a] + view.costs[b])
        if status == "timeout":
            raise SearchTimeout
        if status == "solved":
            cost = sum(len(p) - 1 for p in paths)
        else:
            self.sub_stats["unsolved"] += 1
            cost = max(stats.lower_bound, base)
        return max(0, int(cost) - base)
