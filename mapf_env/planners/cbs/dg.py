"""``dg``: the pairwise dependency graph heuristic (Li et al., IJCAI 2019).

An edge for every pair whose MDDs admit no conflict-free pair of paths at their current costs
(:func:`mdds_dependent`), which includes the cardinal pairs. It uses conservative inputs where
they are not exact (an MDD built from an older, smaller constraint set of an agent is a superset
of the exact one), which can only lower the value.
"""

from __future__ import annotations

from collections.abc import Iterable

import numba as nb
import numpy as np

from mapf_env.planners.cbs.cg import CardinalGraphHeuristic
from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.node import CTNode, NodeView


@nb.njit(cache=True, nogil=True)
def mdds_dependent(neighbors, start1, cells1, goal1, cost1, start2, cells2, goal2, cost2) -> bool:
    """True if no pair of paths through the two MDDs is free of vertex and swap conflicts.

    ``start*`` are the MDDs' level offsets, ``cells*`` their cells; after its last level an agent
    stays at its goal. Edge constraints are not re-checked, so the joint MDD may hold more pairs
    than the exact one: "dependent" is then reported less often, never wrongly.
    """
    num_cells = neighbors.shape[0]
    horizon = max(cost1, cost2)
    pos1 = np.full(num_cells, -1, dtype=np.int64)
    pos2 = np.full(num_cells, -1, dtype=np.int64)
    cur_u = np.empty(1, dtype=np.int32)
    cur_v = np.empty(1, dtype=np.int32)
    cur_u[0] = cells1[0]
    cur_v[0] = cells2[0]
    n_cur = 1
    if cells1[0] == cells2[0]:
        return True
    for t in range(horizon):
        nt = t + 1
        if nt <= cost1:
            lo1, hi1 = start1[nt], start1[nt + 1]
            level1 = cells1[lo1:hi1]
        else:
            level1 = np.full(1, goal1, dtype=np.int32)
        if nt <= cost2:
            lo2, hi2 = start2[nt], start2[nt + 1]
            level2 = cells2[lo2:hi2]
        else:
            level2 = np.full(1, goal2, dtype=np.int32)
        for k in range(level1.shape[0]):
            pos1[level1[k]] = k
        for k in range(level2.shape[0]):
            pos2[level2[k]] = k
        alive = np.zeros((level1.shape[0], level2.shape[0]), dtype=np.bool_)
        count = 0
        for p in range(n_cur):
            u, v = cur_u[p], cur_v[p]
            for a in range(neighbors.shape[1]):
                u2 = neighbors[u, a]
                if u2 < 0 or pos1[u2] < 0:
                    continue
                for b in range(neighbors.shape[1]):
                    v2 = neighbors[v, b]
                    if v2 < 0 or pos2[v2] < 0 or u2 == v2 or (u2 == v and v2 == u):
                        continue
                    if not alive[pos1[u2], pos2[v2]]:
                        alive[pos1[u2], pos2[v2]] = True
                        count += 1
        for k in range(level1.shape[0]):
            pos1[level1[k]] = -1
        for k in range(level2.shape[0]):
            pos2[level2[k]] = -1
        if count == 0:
            return True
        cur_u = np.empty(count, dtype=np.int32)
        cur_v = np.empty(count, dtype=np.int32)
        n_cur = 0
        for x in range(level1.shape[0]):
            for y in range(level2.shape[0]):
                if alive[x, y]:
                    cur_u[n_cur] = level1[x]
                    cur_v[n_cur] = level2[y]
                    n_cur += 1
    return False


class DependencyGraphHeuristic(CardinalGraphHeuristic):
    """``dg``: minimum vertex cover of the pairwise dependency graph."""

    def __init__(self, ctx: SearchContext) -> None:
        super().__init__(ctx)
        self.dependent_cache: dict[tuple[int, int, int, int], bool] = {}

    def dependent(self, view: NodeView, a: int, b: int) -> bool:
        key = (a, view.version[a].serial, b, view.version[b].serial)
        found = self.dependent_cache.get(key)
        if found is None:
            m1 = self.ctx.mdd(view, a)
            m2 = self.ctx.mdd(view, b)
            found = bool(mdds_dependent(self.ctx.instance.grid.neighbors, m1.level_start,
                                        m1.cells, m1.goal, m1.cost, m2.level_start, m2.cells,
                                        m2.goal, m2.cost))
            if len(self.dependent_cache) > 500_000:
                self.dependent_cache.clear()
            self.dependent_cache[key] = found
        return found

    def dependent_pairs(self, node: CTNode, view: NodeView) -> Iterable[tuple[int, int]]:
        for (a, b), cardinal in self.conflict_pairs(node).items():
            if cardinal or self.dependent(view, a, b):
                yield a, b

    def edges(self, node: CTNode, view: NodeView) -> dict[tuple[int, int], int]:
        return {p: 1 for p in self.dependent_pairs(node, view)}
