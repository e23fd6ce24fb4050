"""Multi-valued decision diagrams (MDDs): every ``(cell, t)`` on some shortest constrained path.

The MDD of an agent for cost ``c`` under its constraints holds, per level ``t = 0 .. c``, the cells
the agent can occupy at time ``t`` on a path that satisfies the constraints and reaches its goal
for the last time at ``c`` (the package cost definition: so it is off the goal at ``c - 1``). After level ``c`` the agent is at its
goal. A level of width 1 is a cell the agent cannot avoid without paying more: a conflict there is
*cardinal* for that agent (ICBS, Boyarski et al. 2015).

Built by a numba kernel: a forward sweep keeps the cells with ``t + h(cell) <= c`` that the
constraints allow, a backward sweep keeps those that still reach the goal at ``c``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.planners.astar import _blocked, index_constraints
from mapf_env.planners.constraints import INF_TIME
from mapf_env.types import UNREACHABLE


@nb.njit(cache=True, nogil=True)
def build_mdd_levels(neighbors, h, start: int, goal: int, cost: int, cons, slot_cell,
                     slot_first, nxt, earliest: int, length_max: int, pos_cell):
    """``(level_start (cost + 2,), cells)``: level ``t`` is ``cells[level_start[t]:level_start[t+1]]``.

    Every level is empty when no path of exactly ``cost`` exists.
    """
    num_cells = neighbors.shape[0]
    level_start = np.zeros(cost + 2, dtype=np.int64)
    if (earliest > cost or cost > length_max or earliest >= INF_TIME or h[start] > cost
            or _blocked(cons, slot_cell, slot_first, nxt, start, start, np.int64(0))
            or (pos_cell.shape[0] > 0 and pos_cell[0] >= 0 and pos_cell[0] != start)):
        return level_start, np.zeros(0, dtype=np.int32)
    cap = 64
    buf = np.empty(cap, dtype=np.int32)
    buf[0] = start
    count = 1
    level_start[1] = 1
    seen = np.full(num_cells, -1, dtype=np.int64)
    for t in range(cost):
        nt = t + 1
        required = pos_cell[nt] if nt < pos_cell.shape[0] else -1
        for i in range(level_start[t], level_start[t + 1]):
            u = buf[i]
            for a in range(neighbors.shape[1]):
                v = neighbors[u, a]
                if v < 0 or seen[v] == nt or (required >= 0 and v != required):
                    continue
                hv = h[v]
                if hv >= UNREACHABLE or nt + max(hv, earliest - nt) > cost:
                    continue
                if _blocked(cons, slot_cell, slot_first, nxt, np.int64(u), np.int64(v), nt):
                    continue
                seen[v] = nt
                if count == cap:
                    cap *= 2
                    grown = np.empty(cap, dtype=np.int32)
                    for k in range(count):   # not a slice assignment: see sipp_search
                        grown[k] = buf[k]
                    buf = grown
                buf[count] = v
                count += 1
        level_start[nt + 1] = count
    # backward sweep; kept cells of level t are marked with -(t + 2) in `seen`
    keep = np.zeros(count, dtype=np.bool_)
    for i in range(level_start[cost], level_start[cost + 1]):
        if buf[i] == goal:
            keep[i] = True
            seen[goal] = -(cost + 2)
    for t in range(cost - 1, -1, -1):
        mark_next = -(t + 3)
        for i in range(level_start[t], level_start[t + 1]):
            u = buf[i]
            if t == cost - 1 and u == goal:
                continue  # waiting into the goal at `cost` would make the cost cost - 1
            for a in range(neighbors.shape[1]):
                v = neighbors[u, a]
                if v >= 0 and seen[v] == mark_next and not _blocked(
                        cons, slot_cell, slot_first, nxt, np.int64(u), np.int64(v), t + 1):
                    keep[i] = True
                    break
        for i in range(level_start[t], level_start[t + 1]):
            if keep[i]:
                seen[buf[i]] = -(t + 2)
    out_start = np.zeros(cost + 2, dtype=np.int64)
    out = np.empty(count, dtype=np.int32)
    n = 0
    for t in range(cost + 1):
        for i in range(level_start[t], level_start[t + 1]):
            if keep[i]:
                out[n] = buf[i]
                n += 1
        out_start[t + 1] = n
    if n == 0 or out_start[1] == 0:
        return np.zeros(cost + 2, dtype=np.int64), np.zeros(0, dtype=np.int32)
    return out_start, out[:n].copy()


@nb.njit(cache=True, nogil=True)
def _singletons(level_start, cells) -> np.ndarray:
    levels = level_start.shape[0] - 1
    single = np.full(levels, -1, dtype=np.int32)
    for t in range(levels):
        if level_start[t + 1] - level_start[t] == 1:
            single[t] = cells[level_start[t]]
    return single


class MDD:
    """The MDD of one agent for one cost under one constraint set (immutable).

    Attributes:
        cost: the path cost ``c`` it was built for.
        goal: the agent's goal (the only cell of every level after ``c``).
        level_start: ``(c + 2,)`` offsets into ``cells``.
        cells: the levels' cells, concatenated.
        single: ``(c + 1,)`` the only cell of each width-1 level, -1 elsewhere.
    """

    __slots__ = ("cost", "goal", "level_start", "cells", "single", "_sets")

    def __init__(self, cost: int, goal: int, level_start: np.ndarray, cells: np.ndarray) -> None:
        self.cost = int(cost)
        self.goal = int(goal)
        self.level_start = level_start
        self.cells = cells
        self.single = _singletons(level_start, cells)
        self._sets: list[frozenset[int]] | None = None

    @property
    def empty(self) -> bool:
        return self.cells.shape[0] == 0

    def level(self, t: int) -> np.ndarray:
        """Cells of level ``t`` (``[goal]`` after the last level)."""
        if t > self.cost:
            return np.array([self.goal], dtype=np.int32)
        return self.cells[self.level_start[t]: self.level_start[t + 1]]

    def width(self, t: int) -> int:
        return 1 if t > self.cost else int(self.level_start[t + 1] - self.level_start[t])

    def only(self, t: int) -> int:
        """The single cell of level ``t``, or -1 if the level is wider."""
        return self.goal if t > self.cost else int(self.single[t])

    def contains(self, cell: int, t: int) -> bool:
        if t > self.cost:
            return cell == self.goal
        if self._sets is None:
            self._sets = [frozenset(self.level(k).tolist()) for k in range(self.cost + 1)]
        return int(cell) in self._sets[t]

    def __len__(self) -> int:
        return int(self.cells.shape[0])

    def __repr__(self) -> str:
        return f"MDD(cost={self.cost}, nodes={len(self)})"


def build_mdd(neighbors: np.ndarray, heuristic: np.ndarray, start: int, goal: int, cost: int,
              rows: np.ndarray) -> MDD:
    """The MDD of an agent (heuristic row = its BFS distances) for ``cost`` under ``rows``."""
    rows = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1, 5)
    slot_cell, slot_first, nxt, earliest, length_max, _, pos_cell = index_constraints(rows, goal)
    level_start, cells = build_mdd_levels(neighbors, heuristic, int(start), int(goal), int(cost),
                                          rows, slot_cell, slot_first, nxt, earliest,
                                          length_max, pos_cell)
    return MDD(cost, goal, level_start, cells)
