"""SIPP through a sequence of goals (the low level of RHCR with upcoming goals).

RHCR (Li et al., AAAI 2021, and the C++ that POGEMA-benchmark runs) plans each agent through
the goals it may reach within the next window, not only to its current goal, so an agent that
arrives early keeps moving in the plan instead of waiting there until the next replanning
step. This is :mod:`mapf_env.planners.sipp`'s search with one more coordinate:

* A state is a cell, one of its safe intervals and a *leg* ``k``: the goals ``0 .. k - 1`` of
  the agent's sequence are visited and goal ``k`` is next. A node arriving at goal ``k``'s cell
  (``k`` not the last) is generated with leg ``k + 1``: standing on a goal after a step visits
  it, as in the env. Dominance (earliest arrival, then fewer soft collisions) is per (interval,
  leg).
* The search ends at the *last* goal, at or after its holding time (the end of the last hard
  reservation of that cell; :mod:`~mapf_env.planners.sipp`), so the path is the earliest way to
  visit every goal in order; intermediate goals need no holding time (the agent moves on).
* ``f = max(t + dist(cell, goal_k) + rest_k, holding)``, where ``rest_k`` is the sum of the
  shortest distances between consecutive goals after ``k``: a lower bound on the arrival at the
  last goal, consistent for the same reason as SIPP's. With another cost-to-go
  (:class:`DistanceCache` ``fill``, e.g. one-way lane costs that exceed the distances) the
  heuristic is inadmissible and steers the search: paths stay valid and visit the goals in
  order, but need not be the earliest.

The caller ensures that an agent does not start on its first goal when the sequence has more
than one goal (a visit needs a step; :class:`~mapf_env.policies.rhcr.RHCRPolicy` gives such an
agent only that goal), and that consecutive goals differ. With one goal per agent the search is
SIPP's, node for node (``tests/test_rhcr.py``).

The other agents, roles, reservation table and resumable-kernel scheme are SIPP's; the interval
loading and move lookups are its kernels (:mod:`~mapf_env.planners.kernels.intervals`).

Why a second kernel instead of a leg index in :func:`~mapf_env.planners.sipp.sipp_search`:
that one-goal kernel is the hot path of prioritized planning, PBS and LNS, and the leg costs
every node a pool column and ``K`` best-node slots per interval. With one goal this kernel
expands the same nodes (tested), so the two can merge if that cost proves negligible.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba as nb
import numpy as np

from mapf_env.core.distance import bfs_fill
from mapf_env.core.grid import GridMap
from mapf_env.core.heap import heap_pop, heap_push
from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline
from mapf_env.planners.kernels.intervals import (
    C_IV_FIRST,
    C_IV_NUM,
    C_STAMP,
    load_cell,
    moves_into,
    soft_stays,
)
from mapf_env.planners.reservation import (
    E_AGENT,
    E_B,
    E_KIND,
    E_NEXT,
    INF_TIME,
    KIND_STAY,
    ROLE_HARD,
    PathTable,
)
from mapf_env.planners.sipp import (
    _STATUS_NAMES,
    CHUNK,
    SIPP_FOUND,
    SIPP_NO_PATH,
    SIPP_NODE_LIMIT,
    SIPP_TIMEOUT,
    SippResult,
    SippWorkspace,
    _key,
    _reconstruct,
)
from mapf_env.types import UNREACHABLE

__all__ = ["ChainSIPP", "DistanceCache", "chain_search"]

_PAUSED = 4
# node pool columns: SIPP's five (so its path reconstruction reads this pool), then the leg
_CELL, _IV, _T, _CONF, _PARENT, _LEG = 0, 1, 2, 3, 4, 5
_M_STARTED, _M_SIZE, _M_GENERATED, _M_EXPANDED, _M_NUM_IV, _M_NUM_COMPACT, _M_HOLDING, \
    _M_RESULT = range(8)


@nb.njit(cache=True, nogil=True)
def _clear_legs(leg_best, first_iv, last_iv, legs):
    for j in range(first_iv * legs, last_iv * legs):
        leg_best[j] = -1


@nb.njit(cache=True, nogil=True)
def chain_search(neighbors, h, goals, rest, start, ent, head, role, cells, stamp, iv_lo, iv_hi,
                 iv_best, leg_best, compact, scratch, pool, heap_keys, heap_nodes, meta, budget,
                 max_nodes):
    """Run (or resume) SIPP from ``start`` through ``goals`` in order (module docstring).

    Args:
        h: ``(K, cells)`` int32, row ``k`` the BFS distance to ``goals[k]``; rest: ``(K,)``
            int64 distance from ``goals[k]`` through the later goals.
        leg_best: int32, at least ``K`` entries per safe interval the search may load (the
            best node per (interval, leg)).
        pool: ``(n, 6)`` int32 node pool; the other arguments as
            :func:`~mapf_env.planners.sipp.sipp_search`.

    Returns:
        ``(status, pool, heap_keys, heap_nodes)`` as ``sipp_search``.
    """
    legs = goals.shape[0]
    last_goal = goals[legs - 1]
    if meta[_M_STARTED] == 0:
        meta[_M_STARTED] = 1
        holding = 0
        e = head[last_goal]
        while e >= 0:
            if ent[e, E_KIND] == KIND_STAY and role[ent[e, E_AGENT]] == ROLE_HARD:
                if ent[e, E_B] >= INF_TIME:  # a higher-priority agent ends on the last goal
                    return SIPP_NO_PATH, pool, heap_keys, heap_nodes
                holding = max(holding, ent[e, E_B])
            e = ent[e, E_NEXT]
        num_iv, num_compact = load_cell(start, ent, head, role, cells, stamp, iv_lo, iv_hi,
                                         iv_best, np.int64(0), compact, np.int64(0), scratch)
        if num_iv == 0 or iv_lo[0] > 0:
            return SIPP_NO_PATH, pool, heap_keys, heap_nodes
        _clear_legs(leg_best, 0, num_iv, legs)
        pool[0, _CELL] = start
        pool[0, _IV] = 0
        pool[0, _T] = 0
        pool[0, _CONF] = 0
        pool[0, _PARENT] = -1
        pool[0, _LEG] = 0
        leg_best[0] = 0
        h0 = h[0, start] + rest[0]
        meta[_M_SIZE] = heap_push(heap_keys, heap_nodes, np.int64(0),
                                  _key(max(h0, holding), np.int64(0), h0), np.int64(0))
        meta[_M_GENERATED] = 1
        meta[_M_NUM_IV] = num_iv
        meta[_M_NUM_COMPACT] = num_compact
        meta[_M_HOLDING] = holding
    size = meta[_M_SIZE]
    generated = meta[_M_GENERATED]
    expanded = meta[_M_EXPANDED]
    num_iv = meta[_M_NUM_IV]
    num_compact = meta[_M_NUM_COMPACT]
    holding = meta[_M_HOLDING]
    cap = pool.shape[0]
    steps = 0

    while size > 0:
        if steps >= budget:
            meta[_M_SIZE] = size
            meta[_M_GENERATED] = generated
            meta[_M_EXPANDED] = expanded
            meta[_M_NUM_IV] = num_iv
            meta[_M_NUM_COMPACT] = num_compact
            return _PAUSED, pool, heap_keys, heap_nodes
        node, size = heap_pop(heap_keys, heap_nodes, size)
        iv = pool[node, _IV]
        leg = pool[node, _LEG]
        if leg_best[iv * legs + leg] != node:
            continue  # superseded by an earlier arrival in the same interval and leg
        expanded += 1
        steps += 1
        x = pool[node, _CELL]
        t = pool[node, _T]
        conf = pool[node, _CONF]
        if leg == legs - 1 and x == last_goal and t >= holding:
            meta[_M_GENERATED] = generated
            meta[_M_EXPANDED] = expanded
            meta[_M_RESULT] = node
            return SIPP_FOUND, pool, heap_keys, heap_nodes
        x_end = iv_hi[iv]  # the agent may stay in x up to step x_end - 1
        for action in range(1, neighbors.shape[1]):
            y = neighbors[x, action]
            if y < 0:
                continue
            if cells[y, C_STAMP] != stamp:
                before = num_iv
                num_iv, num_compact = load_cell(np.int64(y), ent, head, role, cells, stamp,
                                                 iv_lo, iv_hi, iv_best, num_iv, compact,
                                                 num_compact, scratch)
                _clear_legs(leg_best, before, num_iv, legs)
            new_leg = leg
            if new_leg < legs - 1 and y == goals[new_leg]:
                new_leg += 1   # arriving on goal new_leg visits it
            hv = h[new_leg, y] + rest[new_leg]
            first_iv = cells[y, C_IV_FIRST]
            for j in range(first_iv, first_iv + cells[y, C_IV_NUM]):
                y_lo = iv_lo[j]
                y_hi = iv_hi[j]
                if y_hi <= t + 1:
                    continue
                if y_lo > x_end:
                    break
                arrive = max(t + 1, y_lo)
                latest = min(x_end, y_hi - 1)
                while arrive <= latest and moves_into(cells, compact, x, np.bool_(True), arrive,
                                                      y) > 0:
                    arrive += 1  # a hard agent comes the other way: wait a step
                if arrive > latest:
                    continue
                new_conf = (conf + soft_stays(cells, compact, x, t + 1, arrive - 1)
                            + soft_stays(cells, compact, y, arrive, arrive)
                            + moves_into(cells, compact, x, np.bool_(False), arrive, y))
                slot = j * legs + new_leg
                best = leg_best[slot]
                if best >= 0 and (pool[best, _T] < arrive
                                  or (pool[best, _T] == arrive and pool[best, _CONF] <= new_conf)):
                    continue
                if generated >= max_nodes:
                    meta[_M_GENERATED] = generated
                    meta[_M_EXPANDED] = expanded
                    return SIPP_NODE_LIMIT, pool, heap_keys, heap_nodes
                if generated == cap:
                    cap *= 2   # element loops, as in sipp_search (no shape-check formatting)
                    grown = np.empty((cap, 6), dtype=np.int32)
                    for k in range(generated):
                        for c in range(6):
                            grown[k, c] = pool[k, c]
                    pool = grown
                    grown_keys = np.empty(cap, dtype=np.int64)
                    grown_nodes = np.empty(cap, dtype=np.int32)
                    for k in range(size):
                        grown_keys[k] = heap_keys[k]
                        grown_nodes[k] = heap_nodes[k]
                    heap_keys = grown_keys
                    heap_nodes = grown_nodes
                new = generated
                generated += 1
                pool[new, _CELL] = y
                pool[new, _IV] = j
                pool[new, _T] = arrive
                pool[new, _CONF] = new_conf
                pool[new, _PARENT] = node
                pool[new, _LEG] = new_leg
                leg_best[slot] = new
                f = max(arrive + hv, holding)
                size = heap_push(heap_keys, heap_nodes, size, _key(f, new_conf, hv), new)
    meta[_M_GENERATED] = generated
    meta[_M_EXPANDED] = expanded
    return SIPP_NO_PATH, pool, heap_keys, heap_nodes


class DistanceCache:
    """Cost-to-go rows to single cells of one grid, computed on first use and kept.

    Args:
        grid: the map.
        fill: ``fill(cell) -> (cells,) int32`` row of costs from every cell to ``cell``
            (default: BFS distances, :data:`~mapf_env.types.UNREACHABLE` where none). Another
            cost (e.g. one-way lane costs) makes :class:`ChainSIPP`'s heuristic steer the
            search along it; the paths then need not be shortest (module docstring of
            :mod:`mapf_env.policies.rhcr`).
        max_rows: rows kept (the cache is emptied when it would exceed this).
    """

    def __init__(self, grid: GridMap, fill: Callable[[int], np.ndarray] | None = None,
                 max_rows: int = 4096) -> None:
        self.grid = grid
        self.fill = fill
        self.max_rows = int(max_rows)
        self._rows: dict[int, np.ndarray] = {}

    def row(self, cell: int) -> np.ndarray:
        """int32 costs to ``cell``, from every cell."""
        row = self._rows.get(cell)
        if row is None:
            if len(self._rows) >= self.max_rows:
                self._rows.clear()
            if self.fill is None:
                row = np.empty(self.grid.num_cells, dtype=np.int32)
                bfs_fill(self.grid.neighbors, np.int64(cell), row)
            else:
                row = np.ascontiguousarray(self.fill(cell), dtype=np.int32)
            self._rows[cell] = row
        return row


class ChainSIPP:
    """SIPP through each agent's goal sequence, with :class:`~mapf_env.planners.sipp.SIPP`'s
    ``plan(agent, table, role, deadline=...)`` interface (PBS's low level).

    Args:
        instance: the agents' current cells (``starts``) and current goals (``goals``).
        sequences: per agent, int32 cells of its goal sequence; element 0 must be its
            instance goal, consecutive goals must differ, and an agent whose start is its
            first goal must have only that goal (module docstring).
        distances: where the BFS rows to the goals come from (a new cache when None).
        max_nodes: default generated-node budget per call.
    """

    def __init__(self, instance: Instance, sequences: list[np.ndarray], *,
                 distances: DistanceCache | None = None, max_nodes: int = 10_000_000) -> None:
        if len(sequences) != instance.num_agents:
            raise PlannerError(f"expected {instance.num_agents} goal sequences, "
                               f"found {len(sequences)}")
        self.instance = instance
        self.neighbors = instance.grid.neighbors
        self.max_nodes = int(max_nodes)
        cache = distances if distances is not None else DistanceCache(instance.grid)
        self.goals: list[np.ndarray] = []
        self.rows: list[np.ndarray] = []
        self.rest: list[np.ndarray] = []
        for agent, seq in enumerate(sequences):
            goals = np.ascontiguousarray(seq, dtype=np.int32)
            if goals.size == 0 or int(goals[0]) != int(instance.goals[agent]):
                raise PlannerError(f"expected agent {agent}'s sequence to start at its goal "
                                   f"{int(instance.goals[agent])}, found {goals.tolist()}")
            if goals.size > 1 and (np.any(goals[1:] == goals[:-1])
                                   or int(goals[0]) == int(instance.starts[agent])):
                raise PlannerError(f"expected agent {agent}'s sequence without repeated goals "
                                   f"and not starting at its cell, found {goals.tolist()}")
            rows = np.stack([cache.row(int(g)) for g in goals])
            legs = rows[np.arange(1, goals.size), goals[:-1]].astype(np.int64)
            if np.any(legs >= UNREACHABLE):
                raise PlannerError(f"expected agent {agent}'s goals to be connected")
            rest = np.zeros(goals.size, dtype=np.int64)
            rest[:-1] = np.cumsum(legs[::-1])[::-1]
            self.goals.append(goals)
            self.rows.append(rows)
            self.rest.append(rest)
        self.workspace = SippWorkspace(instance.grid.num_cells)
        self.workspace.pool = np.empty((1024, 6), dtype=np.int32)
        self.leg_best = np.empty(0, dtype=np.int32)

    def plan(self, agent: int, table: PathTable, role: np.ndarray, *,
             deadline: Deadline | float | None = None,
             max_nodes: int | None = None) -> SippResult:
        """Plan ``agent`` through its goals against ``table``, as
        :meth:`SIPP.plan <mapf_env.planners.sipp.SIPP.plan>` (roles, deadline, node budget)."""
        if role.dtype != np.int8 or role.shape != (table.num_agents,):
            raise PlannerError(f"expected an int8 role per table agent, shape ({table.num_agents},),"
                               f" found {role.dtype} {role.shape}")
        if isinstance(deadline, (int, float)):
            deadline = None if deadline == math.inf else Deadline.until(float(deadline))
        ws = self.workspace
        stamp = ws.prepare(table)
        goals = self.goals[agent]
        need = ws.iv_lo.shape[0] * goals.size
        if self.leg_best.shape[0] < need:
            self.leg_best = np.empty(max(need, 2 * self.leg_best.shape[0]), dtype=np.int32)
        meta = ws.meta
        meta[:] = 0
        limit = np.int64(self.max_nodes if max_nodes is None else max_nodes)
        status = _PAUSED
        while status == _PAUSED:
            if deadline is not None and deadline.expired():
                status = SIPP_TIMEOUT
                break
            status, ws.pool, ws.heap_keys, ws.heap_nodes = chain_search(
                self.neighbors, self.rows[agent], goals, self.rest[agent],
                np.int64(self.instance.starts[agent]), table.ent, table.head, role, ws.cells,
                np.int32(stamp), ws.iv_lo, ws.iv_hi, ws.iv_best, self.leg_best, ws.compact,
                ws.scratch, ws.pool, ws.heap_keys, ws.heap_nodes, meta, np.int64(CHUNK), limit)
        path = None
        conflicts = 0
        if status == SIPP_FOUND:
            node = int(meta[_M_RESULT])
            path = _reconstruct(ws.pool, node)
            conflicts = int(ws.pool[node, _CONF])
        return SippResult(_STATUS_NAMES[status], path, int(meta[_M_GENERATED]),
                          int(meta[_M_EXPANDED]), conflicts)

