"""The occupancy / conflict-avoidance table: where the other agents' paths are, per cell.

The low-level search counts collisions of a candidate step with these paths (ICBS's
conflict-avoidance table) to break ties among shortest paths; the conflict detector reads the
same table.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numba as nb
import numpy as np

from mapf_env.planners.constraints import INF_TIME

__all__ = ["OccupancyTable", "build_occupancy", "cat_cost", "cat_future"]


class OccupancyTable(NamedTuple):
    """Where the agents' paths are: a CSR over cells of ``(t, agent, next_cell)`` records for
    every step before an agent's final arrival, plus the goal occupied from ``goal_time[cell]``
    on by ``goal_agent[cell]`` (agents stay at their goals)."""

    start: np.ndarray  # (cells + 1,) int32
    data: np.ndarray  # (records, 3) int32: t, agent, next cell
    goal_time: np.ndarray  # (cells,) int32, INF_TIME where no agent finishes
    goal_agent: np.ndarray  # (cells,) int32, -1 where no agent finishes
    max_time: int = 0  # the longest path's last time step: nothing changes after it

    @classmethod
    def empty(cls, num_cells: int) -> OccupancyTable:
        return cls(np.zeros(num_cells + 1, dtype=np.int32), np.zeros((0, 3), dtype=np.int32),
                   np.full(num_cells, INF_TIME, dtype=np.int32),
                   np.full(num_cells, -1, dtype=np.int32), 0)

    @classmethod
    def from_paths(cls, paths: Sequence[np.ndarray | None], num_cells: int) -> OccupancyTable:
        """The table of all given paths (``None`` entries are skipped)."""
        agents = np.array([i for i, p in enumerate(paths) if p is not None], dtype=np.int32)
        if agents.size == 0:
            return cls.empty(num_cells)
        chosen = [p for p in paths if p is not None]
        lengths = np.array([len(p) for p in chosen], dtype=np.int64)
        offsets = np.zeros(len(chosen) + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        flat = np.concatenate(chosen).astype(np.int32, copy=False)
        start, data, goal_time, goal_agent = build_occupancy(flat, offsets, agents, num_cells)
        return cls(start, data, goal_time, goal_agent, int(lengths.max()) - 1)


@nb.njit(cache=True, nogil=True)
def build_occupancy(flat, offsets, agents, num_cells):
    start = np.zeros(num_cells + 1, dtype=np.int32)
    goal_time = np.full(num_cells, INF_TIME, dtype=np.int32)
    goal_agent = np.full(num_cells, -1, dtype=np.int32)
    n = agents.shape[0]
    for k in range(n):
        for p in range(offsets[k], offsets[k + 1] - 1):
            start[flat[p] + 1] += 1
    for c in range(num_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    data = np.empty((start[num_cells], 3), dtype=np.int32)
    for k in range(n):
        lo, hi = offsets[k], offsets[k + 1]
        for p in range(lo, hi - 1):
            cell = flat[p]
            e = fill[cell]
            fill[cell] += 1
            data[e, 0] = p - lo
            data[e, 1] = agents[k]
            data[e, 2] = flat[p + 1]
        goal = flat[hi - 1]
        goal_time[goal] = hi - 1 - lo
        goal_agent[goal] = agents[k]
    return start, data, goal_time, goal_agent


@nb.njit(cache=True, nogil=True)
def cat_cost(cat_start, cat_data, goal_time, goal_agent, me: int, src: int, dst: int,
              t: int) -> int:
    """Collisions of the step ``src -> dst`` arriving at ``t`` with the other agents' paths."""
    c = 0
    for e in range(cat_start[dst], cat_start[dst + 1]):
        if cat_data[e, 1] == me:
            continue
        et = cat_data[e, 0]
        if et == t or (src != dst and et == t - 1 and cat_data[e, 2] == src):
            c += 1
    if goal_time[dst] <= t and goal_agent[dst] != me:
        c += 1
    return c


@nb.njit(cache=True, nogil=True)
def cat_future(cat_start, cat_data, me: int, goal: int, t: int) -> int:
    """Visits of other agents to ``goal`` after ``t`` (collisions if the agent finishes at t)."""
    c = 0
    for e in range(cat_start[goal], cat_start[goal + 1]):
        if cat_data[e, 1] != me and cat_data[e, 0] > t:
            c += 1
    return c
