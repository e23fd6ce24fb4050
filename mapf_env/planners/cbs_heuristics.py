"""Admissible high-level heuristics for CBS (Felner et al. 2018; Li et al. IJCAI 2019).

Each heuristic builds a graph over the agents of a CT node and returns the (weighted) minimum
vertex cover of it, a lower bound on how much the node's sum of costs must still rise:

* ``cg`` (cardinal conflict graph): an edge for every pair with a cardinal conflict: one of the
  two agents must get more expensive.
* ``dg`` (dependency graph): an edge for every pair whose MDDs admit no conflict-free pair of
  paths at their current costs (:func:`mdds_dependent`), which includes the cardinal pairs.
* ``wdg`` (weighted dependency graph): the edge of a dependent pair weighs the true increase of
  the pair's cost, found by a small CBS on the two agents under their constraints and cached.
  When that CBS hits its node budget, its proven lower bound is used, which keeps the weight
  admissible.

All three use conservative inputs where they are not exact (an MDD built from an older, smaller
constraint set of an agent is a superset of the exact one), which can only lower the value.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from mapf_env.planners.base import PlannerStats
from mapf_env.planners.constraints import CARDINAL

if TYPE_CHECKING:  # pragma: no cover
    from mapf_env.planners.cbs import _Node, _Search, _View


# ---------------------------------------------------------------------------------------------
# minimum (weighted) vertex cover
# ---------------------------------------------------------------------------------------------
def _matching_bound(edges: dict[tuple[int, int], int]) -> int:
    """Weights of greedily chosen disjoint edges: every cover pays at least that much."""
    used: set[int] = set()
    total = 0
    for (u, v), w in sorted(edges.items(), key=lambda item: -item[1]):
        if u not in used and v not in used:
            used.update((u, v))
            total += w
    return total


def _components(edges: dict[tuple[int, int], int]) -> list[dict[tuple[int, int], int]]:
    adjacency: dict[int, list[int]] = {}
    for u, v in edges:
        adjacency.setdefault(u, []).append(v)
        adjacency.setdefault(v, []).append(u)
    seen: set[int] = set()
    out = []
    for root in sorted(adjacency):
        if root in seen:
            continue
        stack, members = [root], {root}
        seen.add(root)
        while stack:
            for w in adjacency[stack.pop()]:
                if w not in seen:
                    seen.add(w)
                    members.add(w)
                    stack.append(w)
        out.append({e: w for e, w in edges.items() if e[0] in members})
    return out


def _cover_component(edges: dict[tuple[int, int], int], budget: int) -> int:
    """Exact weighted vertex cover of one connected component by depth-first branch and bound
    (values ``x_v`` with ``x_u + x_v >= w_uv``); falls back to the matching bound on budget."""
    adjacency: dict[int, list[tuple[int, int]]] = {}
    for (u, v), w in edges.items():
        adjacency.setdefault(u, []).append((v, w))
        adjacency.setdefault(v, []).append((u, w))
    order = sorted(adjacency, key=lambda v: (-len(adjacency[v]), v))
    position = {v: k for k, v in enumerate(order)}
    top = {v: max(w for _, w in adjacency[v]) for v in order}
    value: dict[int, int] = {}
    best = sum(top[v] for v in order)  # every vertex at its largest incident weight is a cover
    lower = _matching_bound(edges)
    steps = 0

    def dfs(k: int, cost: int) -> bool:
        nonlocal best, steps
        steps += 1
        if steps > budget:
            return False
        if cost >= best:
            return True
        if k == len(order):
            best = cost
            return True
        v = order[k]
        need = 0
        for u, w in adjacency[v]:
            if position[u] < k:
                need = max(need, w - value[u])
        rest = {e: w for e, w in edges.items() if position[e[0]] > k and position[e[1]] > k}
        bound = _matching_bound(rest) if rest else 0
        for x in range(need, top[v] + 1):
            if cost + x + bound >= best:
                break
            value[v] = x
            if not dfs(k + 1, cost + x):
                return False
        value.pop(v, None)
        return True

    if lower == best or dfs(0, 0):
        return best
    return lower


def minimum_vertex_cover(edges: dict[tuple[int, int], int], budget: int = 20_000) -> int:
    """Weight of a minimum weighted vertex cover (edge ``(u, v)`` weight ``w`` needs
    ``x_u + x_v >= w``); a lower bound of it where a component exceeds ``budget`` search steps."""
    edges = {e: int(w) for e, w in edges.items() if w > 0}
    return sum(_cover_component(comp, budget) for comp in _components(edges))


# ---------------------------------------------------------------------------------------------
# pairwise dependency from two MDDs
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# the heuristics
# ---------------------------------------------------------------------------------------------
class CardinalGraphHeuristic:
    """``cg``: minimum vertex cover of the cardinal conflict graph."""

    def __init__(self, search: _Search) -> None:
        self.search = search

    def conflict_pairs(self, node: _Node) -> dict[tuple[int, int], bool]:
        """Each conflicting pair (lower id first) and whether it has a cardinal conflict."""
        pairs: dict[tuple[int, int], bool] = {}
        rows = node.conflicts[:, 1:3].tolist()
        for (a, b), c in zip(rows, node.card.tolist(), strict=True):
            key = (a, b) if a < b else (b, a)
            pairs[key] = pairs.get(key, False) or c == CARDINAL
        return pairs

    def edges(self, node: _Node, view: _View) -> dict[tuple[int, int], int]:
        return {p: 1 for p, cardinal in self.conflict_pairs(node).items() if cardinal}

    def __call__(self, node: _Node, view: _View) -> int:
        return minimum_vertex_cover(self.edges(node, view))


class DependencyGraphHeuristic(CardinalGraphHeuristic):
    """``dg``: minimum vertex cover of the pairwise dependency graph."""

    def __init__(self, search: _Search) -> None:
        super().__init__(search)
        self.dependent_cache: dict[tuple[int, int, int, int], bool] = {}

    def dependent(self, view: _View, a: int, b: int) -> bool:
        key = (a, view.version[a].serial, b, view.version[b].serial)
        found = self.dependent_cache.get(key)
        if found is None:
            m1 = self.search.mdd(view, a)
            m2 = self.search.mdd(view, b)
            found = bool(mdds_dependent(self.search.instance.grid.neighbors, m1.level_start,
                                        m1.cells, m1.goal, m1.cost, m2.level_start, m2.cells,
                                        m2.goal, m2.cost))
            if len(self.dependent_cache) > 500_000:
                self.dependent_cache.clear()
            self.dependent_cache[key] = found
        return found

    def dependent_pairs(self, node: _Node, view: _View) -> Iterable[tuple[int, int]]:
        for (a, b), cardinal in self.conflict_pairs(node).items():
            if cardinal or self.dependent(view, a, b):
                yield a, b

    def edges(self, node: _Node, view: _View) -> dict[tuple[int, int], int]:
        return {p: 1 for p in self.dependent_pairs(node, view)}


class WeightedDependencyGraphHeuristic(DependencyGraphHeuristic):
    """``wdg``: weighted minimum vertex cover, edge weights from two-agent CBS searches."""

    def __init__(self, search: _Search) -> None:
        super().__init__(search)
        self.weight_cache: dict[tuple[int, int, int, int], int] = {}
        self.sub_stats = {"calls": 0, "hl_generated": 0, "ll_calls": 0, "unsolved": 0}
        search.stats.extra["wdg"] = self.sub_stats

    def edges(self, node: _Node, view: _View) -> dict[tuple[int, int], int]:
        return {(a, b): self.weight(view, a, b) for a, b in self.dependent_pairs(node, view)}

    def weight(self, view: _View, a: int, b: int) -> int:
        key = (a, view.version[a].serial, b, view.version[b].serial)
        found = self.weight_cache.get(key)
        if found is None:
            found = self._solve_pair(view, a, b)
            if len(self.weight_cache) > 500_000:
                self.weight_cache.clear()
            self.weight_cache[key] = found
        return found

    def _solve_pair(self, view: _View, a: int, b: int) -> int:
        from mapf_env.planners.cbs import CBS, _Search, _Timeout

        search = self.search
        parent = search.cbs
        sub_cbs = CBS(heuristic="none", prioritize_conflicts=True, bypass=True,
                      target_reasoning=parent.target_reasoning,
                      corridor_reasoning=parent.corridor_reasoning,
                      corridor_target_reasoning=parent.corridor_target_reasoning,
                      rectangle_reasoning=parent.rectangle_reasoning,
                      max_nodes=parent.wdg_nodes, feasibility_states=0)
        rows = [search.agent_rows(view.version[a], a), search.agent_rows(view.version[b], b)]
        sub = search.instance.subset([a, b])
        stats = PlannerStats(algorithm="cbs")
        status, paths = _Search(sub_cbs, sub, search.deadline, stats, base_rows=rows,
                                root_paths=[view.paths[a], view.paths[b]]).run()
        self.sub_stats["calls"] += 1
        self.sub_stats["hl_generated"] += stats.hl_generated
        self.sub_stats["ll_calls"] += stats.ll_calls
        base = int(view.costs[a] + view.costs[b])
        if status == "timeout":
            raise _Timeout
        if status == "solved":
            cost = sum(len(p) - 1 for p in paths)
        else:
            self.sub_stats["unsolved"] += 1
            cost = max(stats.lower_bound, base)
        return max(0, int(cost) - base)


def make_heuristic(name: str, search: _Search) -> CardinalGraphHeuristic:
    """The heuristic object for ``name`` (``"cg"``, ``"dg"`` or ``"wdg"``)."""
    classes = {"cg": CardinalGraphHeuristic, "dg": DependencyGraphHeuristic,
               "wdg": WeightedDependencyGraphHeuristic}
    return classes[name](search)
