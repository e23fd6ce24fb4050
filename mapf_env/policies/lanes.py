"""Lanes for PIBT: one-way costs on a warehouse's through corridors (``make_policy("pibt:lanes=2")``).

Plain PIBT ranks each agent's moves by the shortest-path distance to its goal, so on a warehouse
floor agents meet head-on in the long corridors and spend their steps on priority inheritance and
detours. This policy gives every *through corridor* a direction and makes moving against it more
expensive; agents then rank their moves by that asymmetric cost-to-go, which splits opposite
flows into neighbouring corridors, as one-way aisles do in real warehouses.

Rules (pinned by ``tests/test_lanes.py``):

* **Through corridors**: the map rows whose cells are all free, and the map columns whose cells
  are all free. Rows get directions alternately east, west, east ... from the top; columns
  alternately south, north, south ... from the left.
* **Move cost**: 1, plus ``penalty`` for a move against the direction of the corridor it starts
  in (a west move from a cell of an eastbound row; a north move from a cell of a southbound
  column). Waiting costs 1. A cell in both a row and a column corridor takes both penalties.
  Moves are never forbidden, so every goal stays reachable and PIBT's guarantees are kept.
* **Cost-to-go**: ``d[v]``, the least total cost from ``v`` to the agent's goal (Dijkstra over
  the reversed moves, the project's heap), one int32 row per distinct goal, shared by the agents
  with that goal and cached after release as PIBT's BFS rows are
  (:class:`~mapf_env.core.distance.GoalRows`), filled when a goal has no row.
* **Preferences**: move ``a`` from cell ``u`` to ``v`` ranks by ``cost(u, a) + d[v] + noise``
  (PIBT's uniform tie-break), walls forbidden; priorities, inheritance and swap as
  :class:`~mapf_env.policies.pibt.PIBTPolicy`. With ``penalty=0`` the ranking is plain PIBT's.

Measured on POGEMA's lifelong warehouse (docs/lifelong.md): ``penalty=2`` raises PIBT's
throughput by 7 % at 32 agents and by 50-56 % from 128 agents on, at 2-3x PIBT's time per step.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from mapf_env.core.distance import GoalRows
from mapf_env.core.grid import GridMap
from mapf_env.core.heap import heap_pop, heap_push
from mapf_env.errors import MapfEnvError
from mapf_env.planners.pibt import (
    init_priorities,
)
from mapf_env.policies.pibt import PIBTPolicy
from mapf_env.types import UNREACHABLE

__all__ = ["LanePIBTPolicy", "lane_costs", "lane_distances"]

# action ids (mapf_env.types.MOVES): 0 wait, 1 up, 2 down, 3 left, 4 right
_UP, _DOWN, _LEFT, _RIGHT = 1, 2, 3, 4


def lane_costs(grid: GridMap, penalty: int) -> np.ndarray:
    """``(cells, 5)`` int32 cost of each action from each cell (module docstring)."""
    if isinstance(penalty, bool) or int(penalty) < 0:
        raise MapfEnvError(f"expected a lane penalty >= 0, found {penalty!r}")
    height, width = grid.shape
    free = grid.neighbors[:, 0].reshape(height, width) >= 0
    cost = np.ones((height * width, 5), dtype=np.int32)
    for k, r in enumerate(np.flatnonzero(free.all(axis=1)).tolist()):
        against = _LEFT if k % 2 == 0 else _RIGHT   # eastbound rows first
        cost[r * width:(r + 1) * width, against] += int(penalty)
    for k, c in enumerate(np.flatnonzero(free.all(axis=0)).tolist()):
        against = _UP if k % 2 == 0 else _DOWN      # southbound columns first
        cost[c::width, against] += int(penalty)
    return cost


@nb.njit(cache=True, nogil=True)
def _dijkstra_rows(neighbors, cost, sources, rows, out, keys, items):
    num_cells = neighbors.shape[0]
    for k in range(sources.shape[0]):
        row = out[rows[k]]
        for i in range(num_cells):
            row[i] = UNREACHABLE
        source = sources[k]
        if neighbors[source, 0] < 0:
            continue
        row[source] = 0
        size = heap_push(keys, items, 0, 0, source)
        while size > 0:
            d = keys[0]
            v, size = heap_pop(keys, items, size)
            if d > row[v]:
                continue
            for a in range(1, 5):
                u = neighbors[v, a]   # the move u -> v is the opposite of a
                if u < 0:
                    continue
                back = a + 1 if a % 2 == 1 else a - 1
                nd = d + cost[u, back]
                if nd < row[u]:
                    row[u] = nd
                    size = heap_push(keys, items, size, nd, u)


def lane_distances(grid: GridMap, cost: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``(len(goals), cells)`` int32 least cost from every cell to each goal (``UNREACHABLE``
    for blocked and cut-off cells) under the move costs ``cost`` (:func:`lane_costs`)."""
    goals = np.asarray(goals, dtype=np.int64).reshape(-1)
    out = np.empty((goals.shape[0], grid.num_cells), dtype=np.int32)
    _fill(grid, cost, goals, np.arange(goals.shape[0], dtype=np.int64), out)
    return out


def _fill(grid: GridMap, cost: np.ndarray, goals: np.ndarray, rows: np.ndarray,
          out: np.ndarray) -> None:
    cap = 4 * grid.num_cells + 8   # a cell enters the heap at most once per improving edge
    keys = np.empty(cap, dtype=np.int64)
    items = np.empty(cap, dtype=np.int64)
    _dijkstra_rows(grid.neighbors, cost, goals, rows, out, keys, items)


class _LaneRows(GoalRows):
    """:class:`GoalRows` whose rows are lane cost-to-go rows (int32, ``UNREACHABLE``)."""

    __slots__ = ("_grid_map", "_cost")

    def __init__(self, grid: GridMap, cost: np.ndarray, num_agents: int) -> None:
        super().__init__(grid.neighbors, num_agents, dtype=np.int32)
        self._grid_map = grid
        self._cost = cost

    def _fill(self, sources: np.ndarray, slots: np.ndarray) -> None:
        _fill(self._grid_map, self._cost, np.asarray(sources, dtype=np.int64),
              np.asarray(slots, dtype=np.int64), self.table)


class LanePIBTPolicy(PIBTPolicy):
    """PIBT ranking moves by the lane cost-to-go (module docstring).

    Args:
        penalty: extra cost of a move against a corridor's direction (default 2).
        swap, seed, name: as :class:`~mapf_env.policies.pibt.PIBTPolicy`.
    """

    def __init__(self, *, penalty: int = 2, swap: bool = True, seed: int | None = None,
                 name: str | None = None) -> None:
        super().__init__(swap=swap, seed=seed, name=name or f"pibt:lanes={penalty}")
        if isinstance(penalty, bool) or int(penalty) < 0:
            raise MapfEnvError(f"expected a lane penalty >= 0, found {penalty!r}")
        self.penalty = int(penalty)
        self._cost = np.zeros((0, 5), dtype=np.int32)
        self._lane_rows: _LaneRows | None = None

    def _setup(self, env: Any, instance: Any) -> None:
        n = self._setup_agents(env, instance)
        self._cost = lane_costs(instance.grid, self.penalty)
        self._lane_rows = _LaneRows(instance.grid, self._cost, n)

    def _rank(self, rows: np.ndarray, cells: np.ndarray,
              goals: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray]:
        assert self._lane_rows is not None
        slots = rows.astype(np.int64)
        cells = np.asarray(cells, dtype=np.int64)
        use, got = self._lane_rows.update(slots, goals)
        table = self._lane_rows.table
        fresh = got[self._fresh[slots[got]]]
        if fresh.size:   # PIBT's initial tie-breaker, from the lane cost-to-go
            own = slots[fresh]
            self._priorities[own] = init_priorities(table[use[fresh], cells[fresh]],
                                                    self._grid.num_cells)
            self._fresh[own] = False
        nxt = self._grid.neighbors[cells]                        # (N, 5), -1 = wall
        togo = table[use[:, None], np.maximum(nxt, 0)].astype(np.float64)
        step = self._cost[cells].astype(np.float64)
        step[:, 0] = 1.0                                         # waiting costs one step
        prefs = -(togo + step + self._rng.random((len(slots), 5)))
        prefs[(nxt < 0) | (togo >= UNREACHABLE)] = -np.inf
        return prefs, table, use
