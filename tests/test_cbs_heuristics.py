"""The CBS heuristics' building blocks against brute force: weighted vertex cover and the
pairwise dependency test on MDDs."""

from __future__ import annotations

import itertools

import numpy as np
from cbs_reference import step_cells
from hypothesis import given, settings
from hypothesis import strategies as st

from mapf_env.core.grid import GridMap
from mapf_env.planners.cbs.cover import minimum_vertex_cover
from mapf_env.planners.cbs.dg import mdds_dependent
from mapf_env.planners.mdd import build_mdd

NO_ROWS = np.zeros((0, 5), dtype=np.int64)


def brute_cover(edges: dict[tuple[int, int], int]) -> int:
    vertices = sorted({v for e in edges for v in e})
    top = max(edges.values(), default=0)
    best = None
    for values in itertools.product(range(top + 1), repeat=len(vertices)):
        x = dict(zip(vertices, values, strict=True))
        if all(x[u] + x[v] >= w for (u, v), w in edges.items()):
            total = sum(values)
            best = total if best is None else min(best, total)
    return best or 0


@st.composite
def weighted_graphs(draw):
    n = draw(st.integers(2, 6))
    pairs = [(u, v) for u in range(n) for v in range(u + 1, n)]
    chosen = draw(st.lists(st.sampled_from(pairs), unique=True, max_size=8))
    return {e: draw(st.integers(1, 3)) for e in chosen}


@settings(max_examples=150, deadline=None)
@given(weighted_graphs())
def test_minimum_vertex_cover__matches_enumeration(edges):
    assert minimum_vertex_cover(edges) == brute_cover(edges)


def test_minimum_vertex_cover__budget_fallback_is_a_lower_bound():
    # a 5-cycle with unit weights needs 3; the matching bound gives 2
    cycle = {(i, (i + 1) % 5) if i < (i + 1) % 5 else ((i + 1) % 5, i): 1 for i in range(5)}
    assert minimum_vertex_cover(cycle) == 3
    assert minimum_vertex_cover(cycle, budget=1) == 2


def _mdd_paths(grid, mdd):
    """Every cell sequence through the MDD's levels (moves checked from coordinates)."""
    paths = [[int(mdd.level(0)[0])]]
    for t in range(1, mdd.cost + 1):
        level = set(mdd.level(t).tolist())
        paths = [p + [c] for p in paths for c in step_cells(grid, p[-1]) if c in level]
    return paths


def _conflict_free(p, q) -> bool:
    horizon = max(len(p), len(q))
    at = lambda path, t: path[min(t, len(path) - 1)]  # noqa: E731
    for t in range(horizon):
        if at(p, t) == at(q, t):
            return False
        if t and at(p, t) == at(q, t - 1) and at(q, t) == at(p, t - 1) and at(p, t) != at(p, t - 1):
            return False
    return True


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_mdds_dependent__matches_enumerated_path_pairs(data):
    height, width = data.draw(st.integers(2, 4)), data.draw(st.integers(2, 4))
    grid = GridMap.from_passable(np.ones((height, width), dtype=bool))
    cells = list(range(grid.num_cells))
    s1, g1, s2, g2 = data.draw(st.lists(st.sampled_from(cells), min_size=4, max_size=4))
    if s1 == s2 or g1 == g2:
        return
    extra1, extra2 = data.draw(st.integers(0, 1)), data.draw(st.integers(0, 1))
    m1 = build_mdd(grid.neighbors, grid.distances(g1), s1, g1,
                   int(grid.distances(g1)[s1]) + extra1, NO_ROWS)
    m2 = build_mdd(grid.neighbors, grid.distances(g2), s2, g2,
                   int(grid.distances(g2)[s2]) + extra2, NO_ROWS)
    if m1.empty or m2.empty:
        return
    expected = not any(_conflict_free(p, q) for p in _mdd_paths(grid, m1)
                       for q in _mdd_paths(grid, m2))
    got = mdds_dependent(grid.neighbors, m1.level_start, m1.cells, m1.goal, m1.cost,
                         m2.level_start, m2.cells, m2.goal, m2.cost)
    assert got == expected
