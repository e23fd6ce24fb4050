"""Independent reference implementations for the CBS family's tests (plain Python, slow).

Moves come from cell coordinates and the ``passable`` array, never from ``GridMap.neighbors``,
so a bug in the neighbour table or the kernels cannot hide behind the same bug here.
"""

from __future__ import annotations

import heapq
import itertools

import numpy as np
from hypothesis import strategies as st

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.planners.constraints import (
    EDGE,
    INF_TIME,
    LENGTH_MAX,
    LENGTH_MIN,
    POSITIVE,
    VERTEX,
)


def step_cells(grid: GridMap, cell: int) -> list[int]:
    row, col = divmod(cell, grid.width)
    out = [cell]
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        r, c = row + dr, col + dc
        if 0 <= r < grid.height and 0 <= c < grid.width and grid.passable[r, c]:
            out.append(r * grid.width + c)
    return out


def allowed(rows: list[tuple], src: int, dst: int, t: int) -> bool:
    for kind, loc, loc2, lo, hi in rows:
        if kind == VERTEX and loc == dst and lo <= t <= hi:
            return False
        if kind == EDGE and loc == src and loc2 == dst and lo <= t <= hi and src != dst:
            return False
        if kind == POSITIVE and lo == t and loc != dst:
            return False
    return True


def reference_cost(grid: GridMap, start: int, goal: int, rows: list[tuple],
                   horizon: int = 60) -> int | None:
    """Earliest t at which the agent can be at its goal and stay there forever, or None."""
    length_max = min([lo for kind, _, _, lo, _ in rows if kind == LENGTH_MAX], default=INF_TIME)

    def can_stay(t: int) -> bool:
        for kind, loc, _, lo, hi in rows:
            if kind == VERTEX and loc == goal and hi >= t:
                return False
            if kind == POSITIVE and lo >= t and loc != goal:
                return False
            if kind == LENGTH_MIN and t <= lo:
                return False
        return t <= length_max

    if not allowed(rows, start, start, 0):
        return None
    if start == goal and can_stay(0):
        return 0
    frontier = {start}
    for t in range(1, horizon + 1):
        # a final arrival comes from another cell (waiting at the goal is not an arrival)
        arrived = any(u != goal and goal in step_cells(grid, u) and allowed(rows, u, goal, t)
                      for u in frontier)
        frontier = {v for u in frontier for v in step_cells(grid, u) if allowed(rows, u, v, t)}
        if arrived and can_stay(t):
            return t
        if not frontier:
            return None
    return None


def check_path(grid: GridMap, path: np.ndarray, start: int, goal: int, rows: list[tuple]) -> None:
    assert path[0] == start and path[-1] == goal
    assert len(path) == 1 or path[-2] != goal, "trailing wait at the goal"
    for t in range(1, len(path)):
        assert int(path[t]) in step_cells(grid, int(path[t - 1])), f"illegal step at {t}"
        assert allowed(rows, int(path[t - 1]), int(path[t]), t), f"constraint broken at {t}"


# ---------------------------------------------------------------------------------------------
@st.composite
def grid_and_constraints(draw):
    height = draw(st.integers(2, 5))
    width = draw(st.integers(2, 6))
    passable = np.array(draw(st.lists(st.booleans(), min_size=height * width,
                                      max_size=height * width)), dtype=bool).reshape(height, width)
    free = np.flatnonzero(passable)
    if free.size < 2:
        passable[:] = True
        free = np.flatnonzero(passable)
    grid = GridMap.from_passable(passable)
    start = int(draw(st.sampled_from(free.tolist())))
    labels = grid.components()
    same = [int(c) for c in free if labels[c] == labels[start]]
    goal = int(draw(st.sampled_from(same)))
    rows = []
    for _ in range(draw(st.integers(0, 8))):
        kind = draw(st.sampled_from([VERTEX, VERTEX, EDGE, POSITIVE, LENGTH_MAX, LENGTH_MIN]))
        t = draw(st.integers(0 if kind == VERTEX else 1, 12))
        loc = int(draw(st.sampled_from(free.tolist())))
        if kind == VERTEX:
            span = draw(st.sampled_from([0, 0, 2, INF_TIME - t]))
            if span and loc == goal:
                span = 0
            rows.append((VERTEX, loc, -1, t, t + span))
        elif kind == EDGE:
            nbrs = step_cells(grid, loc)[1:]
            if nbrs:
                span = draw(st.sampled_from([0, 0, 3, INF_TIME - t]))
                rows.append((EDGE, loc, int(draw(st.sampled_from(nbrs))), t, t + span))
        elif kind == POSITIVE:
            rows.append((POSITIVE, loc, -1, t, t))
        elif kind == LENGTH_MAX:
            rows.append((LENGTH_MAX, goal, -1, t + 6, t + 6))
        else:
            rows.append((LENGTH_MIN, goal, -1, t, t))
    return grid, start, goal, rows


# ---------------------------------------------------------------------------------------------
# brute force over joint states: the optimal sum of costs of a whole instance
# ---------------------------------------------------------------------------------------------
def _bfs_from(grid: GridMap, goal: int) -> dict[int, int]:
    dist = {goal: 0}
    frontier = [goal]
    while frontier:
        nxt = []
        for u in frontier:
            for v in step_cells(grid, u)[1:]:
                if v not in dist:
                    dist[v] = dist[u] + 1
                    nxt.append(v)
        frontier = nxt
    return dist


def joint_optimal_soc(instance: Instance, max_states: int = 400_000) -> int | None:
    """Optimal sum of costs by A* over joint states, or None when no solution exists.

    A state is (positions, done): ``done[i]`` means agent ``i`` has made its final arrival and
    stays at its goal. Each time step costs the number of agents not done, so an agent pays
    exactly the time of its last arrival (the package cost definition). An agent at its goal may
    become done at no cost. Moves: wait or 4-adjacent passable cells; no two agents on a cell, no
    two agents exchanging cells. The state space is finite, so a None answer is a proof.
    """
    grid = instance.grid
    starts = tuple(int(s) for s in instance.starts)
    goals = tuple(int(g) for g in instance.goals)
    k = len(starts)
    dists = [_bfs_from(grid, g) for g in goals]
    options = {c: step_cells(grid, c) for c in map(int, grid.free_cells())}

    def h(pos, done):
        return sum(dists[i][pos[i]] for i in range(k) if not done[i])

    begin = (starts, (False,) * k)
    best = {begin: 0}
    tie = itertools.count()
    heap = [(h(*begin), next(tie), 0, begin)]
    while heap:
        _, _, g, state = heapq.heappop(heap)
        if best.get(state, 1 << 60) < g:
            continue
        pos, done = state
        if all(done):
            return g
        if len(best) > max_states:
            raise RuntimeError("reference search too large; shrink the test instance")
        successors = []
        for i in range(k):  # finishing is free
            if not done[i] and pos[i] == goals[i]:
                successors.append(((pos, done[:i] + (True,) + done[i + 1:]), 0))
        active = [i for i in range(k) if not done[i]]
        for choice in itertools.product(*[options[pos[i]] for i in active]):
            new = list(pos)
            for i, c in zip(active, choice, strict=True):
                new[i] = c
            if len(set(new)) < k:
                continue
            if any(new[i] == pos[j] and new[j] == pos[i] and i != j
                   for i in active for j in range(k) if new[i] != pos[i]):
                continue
            successors.append(((tuple(new), done), len(active)))
        for nxt, cost in successors:
            ng = g + cost
            if ng < best.get(nxt, 1 << 60):
                best[nxt] = ng
                heapq.heappush(heap, (ng + h(*nxt), next(tie), ng, nxt))
    return None


@st.composite
def tiny_instances(draw, max_agents: int = 3, max_side: int = 4):
    """Random instances with 2..max_agents agents on grids of at most max_side x max_side."""
    height = draw(st.integers(2, max_side))
    width = draw(st.integers(2, max_side))
    cells = height * width
    passable = np.array(draw(st.lists(st.sampled_from([True, True, True, False]),
                                      min_size=cells, max_size=cells)), dtype=bool)
    passable = passable.reshape(height, width)
    grid = GridMap.from_passable(passable)
    labels = grid.components()
    free = [int(c) for c in grid.free_cells()]
    k = draw(st.integers(2, max_agents))
    if len(free) < k:
        grid = GridMap.from_passable(np.ones((height, width), dtype=bool))
        labels = grid.components()
        free = list(range(cells))
    starts = draw(st.lists(st.sampled_from(free), min_size=k, max_size=k, unique=True))
    goals = []
    for s in starts:
        choices = [c for c in free if labels[c] == labels[s] and c not in goals]
        goals.append(draw(st.sampled_from(choices)) if choices else None)
    if None in goals:  # no distinct reachable goal left: fall back to staying put
        goals = list(starts)
    return Instance(grid, np.array(starts), np.array(goals))


def random_tiny_instance(rng: np.random.Generator, max_agents: int = 3,
                         max_side: int = 4) -> Instance:
    """A seeded counterpart of :func:`tiny_instances` (for tests that count outcomes)."""
    while True:
        height, width = rng.integers(2, max_side + 1, size=2)
        passable = rng.random((height, width)) < 0.75
        grid = GridMap.from_passable(passable)
        free = grid.free_cells()
        k = int(rng.integers(2, max_agents + 1))
        if free.size < k:
            continue
        labels = grid.components()
        starts = rng.choice(free, size=k, replace=False)
        goals: list[int] = []
        for s in starts:
            choices = [int(c) for c in free if labels[c] == labels[s] and int(c) not in goals]
            if not choices:
                break
            goals.append(int(rng.choice(choices)))
        if len(goals) == k:
            return Instance(grid, starts, np.array(goals))


@st.composite
def crossing_instances(draw, max_agents: int = 3):
    """Mostly open grids with starts in the top-left and goals in the bottom-right quarter, so
    that agents cross on the same wavefront (rectangle conflicts)."""
    k = draw(st.integers(2, max_agents))
    side = 6 if k == 2 else 5
    height, width = draw(st.integers(4, side)), draw(st.integers(4, side))
    cells = height * width
    passable = np.array(draw(st.lists(st.sampled_from([True] * 9 + [False]),
                                      min_size=cells, max_size=cells)), dtype=bool)
    grid = GridMap.from_passable(passable.reshape(height, width))
    free = [int(c) for c in grid.free_cells()]
    labels = grid.components()
    near = [c for c in free if c // width < (height + 1) // 2 and c % width < (width + 1) // 2]
    far = [c for c in free if c // width >= height // 2 and c % width >= width // 2]
    if len(near) < k or len(far) < k:
        grid = GridMap.from_passable(np.ones((height, width), dtype=bool))
        labels = grid.components()
        near = [c for c in range(cells) if c // width < 2 and c % width < 2]
        far = [c for c in range(cells) if c // width >= height - 2 and c % width >= width - 2]
    starts = draw(st.lists(st.sampled_from(near), min_size=k, max_size=k, unique=True))
    goals: list[int] = []
    for s in starts:
        choices = [c for c in far if labels[c] == labels[s] and c not in goals]
        choices = choices or [int(c) for c in grid.free_cells()
                              if labels[c] == labels[s] and int(c) not in goals]
        goals.append(draw(st.sampled_from(choices)))
    return Instance(grid, np.array(starts), np.array(goals))


@st.composite
def corridor_instances(draw, max_agents: int = 3):
    """Shelf-like maps (aisle rows joined by a few gaps, some aisle cells blocked) with starts
    and goals mostly inside corridors: head-on meetings, agents starting inside a corridor and
    goals inside a corridor that others must pass (corridor and corridor-target reasoning)."""
    k = draw(st.integers(2, max_agents))
    height = draw(st.sampled_from([3, 5] if k == 2 else [3]))
    width = draw(st.integers(5, 8 if k == 2 else 6))
    passable = np.zeros((height, width), dtype=bool)
    passable[0::2, :] = True
    for row in range(1, height, 2):
        gaps = draw(st.lists(st.integers(0, width - 1), min_size=1, max_size=2, unique=True))
        passable[row, gaps] = True
    for row in range(0, height, 2):
        blocked = draw(st.lists(st.integers(0, width - 1), max_size=1))
        passable[row, blocked] = False
    grid = GridMap.from_passable(passable)
    free = [int(c) for c in grid.free_cells()]
    degree = (grid.neighbors[:, 1:] >= 0).sum(axis=1)
    inside = [c for c in free if degree[c] == 2]
    labels = grid.components()
    pool = st.sampled_from(inside) if len(inside) >= k else st.sampled_from(free)
    cells = st.one_of(pool, pool, st.sampled_from(free))
    starts = draw(st.lists(cells, min_size=k, max_size=k, unique=True))
    goals: list[int] = []
    for s in starts:
        choices = [c for c in free if labels[c] == labels[s] and c not in goals]
        preferred = [c for c in choices if degree[c] == 2] or choices
        goals.append(draw(st.one_of(st.sampled_from(preferred), st.sampled_from(choices))))
    return Instance(grid, np.array(starts), np.array(goals))
