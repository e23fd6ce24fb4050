"""Minimum weighted vertex cover for the CBS heuristics (Felner et al. 2018; Li et al. IJCAI 2019).

The heuristics build a graph over the agents of a CT node and take the weight of its minimum
vertex cover (edge ``(u, v)`` of weight ``w`` needs ``x_u + x_v >= w``), a lower bound on how
much the node's sum of costs must still rise. Solved exactly per connected component by depth-first
branch and bound; where a component exceeds its step budget, a matching bound (still a lower
bound of the cover) is used instead, which keeps the heuristic admissible.
"""

from __future__ import annotations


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
