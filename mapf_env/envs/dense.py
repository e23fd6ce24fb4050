"""The dense-traffic observation: the egocentric window plus what the neighbours are about to do.

``DenseObserver(grid, radius)`` builds, for each agent, a ``(C, 2r+1, 2r+1)`` float32 window
centred on the agent (rows grow downwards as on the map). It reads only the world's arrays
(current cells, current goals, which agents are on the map), so a policy can build it from any
env's state, and the env builds the same thing with ``parallel_env(..., observation="dense")``.
The channels (:data:`DENSE_CHANNELS`), for a cell ``x`` of agent ``i``'s window:

=====  =================  ===================================================================
index  name               value
=====  =================  ===================================================================
0      obstacles          1 for a blocked cell or a cell off the map
1      agents             1 where another live agent stands
2      cost_to_go         ``clip((d_i(x) - d_i(centre)) / (2r), -1, 1)``, ``d_i`` the BFS
                          distance to ``i``'s current goal; 1 on blocked/off-map/unreachable
3      goal               1 at ``i``'s goal, projected onto the border when outside the window
4      neighbour_next     how many *other* agents' greedy next cell is ``x`` (clipped to 1).
                          An agent's greedy next cell is its own cell when it is on its goal,
                          else the first neighbour cell (order up, down, left, right) that lowers
                          its distance (MAPF-GPT's "greedy next action" of each neighbour)
5      neighbour_at_goal  1 where another agent stands on its own goal
6      neighbour_togo     at another agent's cell ``x``: ``min(d_j(x), 32) / 32`` (how far it
                          still has to go; PIBT's priority grows with it)
7      stalled            at every agent's cell, the centre included: ``min(w, 8) / 8`` with
                          ``w`` the steps since that agent last changed cell (its recent
                          actions; 0 for a moving agent, and before the first step)
=====  =================  ===================================================================

Channels 0-3 carry the information of the default window (:mod:`mapf_env.envs.observations`),
with channels 2 and 3 in swapped order. ``channels=`` selects a subset (in the order given),
which is how the ablation of docs/rl.md was run.

``stalled`` needs the previous step's cells: :meth:`DenseObserver.observe` counts a step each
time it is called with a new ``step`` number (the env's step counter), so calling it twice in
one step does not count twice; :meth:`DenseObserver.reset` starts an episode.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba as nb
import numpy as np

from mapf_env.core.distance import bfs_fill
from mapf_env.core.grid import GridMap
from mapf_env.errors import EnvConfigError
from mapf_env.types import UNREACHABLE

DENSE_CHANNELS: tuple[str, ...] = ("obstacles", "agents", "cost_to_go", "goal", "neighbour_next",
                                   "neighbour_at_goal", "neighbour_togo", "stalled")
TOGO_SCALE = 32.0
STALL_SCALE = 8.0


@nb.njit(cache=True, nogil=True)
def _greedy_cells(neighbors, dist, positions, goals, live, out):
    """``out[j]``: agent ``j``'s greedy next cell (module docstring), -1 for removed agents."""
    for j in range(positions.shape[0]):
        if not live[j]:
            out[j] = -1
            continue
        p = positions[j]
        best = p
        if p != goals[j]:
            bd = dist[j, p]
            for a in range(1, neighbors.shape[1]):
                q = neighbors[p, a]
                if q >= 0 and dist[j, q] < bd:
                    bd = dist[j, q]
                    best = q
                    break
        out[j] = best


@nb.njit(cache=True, nogil=True)
def dense_kernel(neighbors, height, width, radius, dist, positions, goals, live, stalled,
                 rows, select, out):
    """Write the windows of agents ``rows`` into ``out[b, k]`` for channel ``select[k]``."""
    cells = neighbors.shape[0]
    n = positions.shape[0]
    occ = np.full(cells, -1, dtype=np.int64)
    wanted = np.zeros(cells, dtype=np.int32)
    greedy = np.empty(n, dtype=np.int64)
    _greedy_cells(neighbors, dist, positions, goals, live, greedy)
    for j in range(n):
        if live[j]:
            occ[positions[j]] = j
            wanted[greedy[j]] += 1
    size = 2 * radius + 1
    scale = 1.0 / (2.0 * radius)
    # channel index -> output slot (-1 = not selected)
    slot = np.full(8, -1, dtype=np.int64)
    for k in range(select.shape[0]):
        slot[select[k]] = k
    for b in range(rows.shape[0]):
        i = rows[b]
        for k in range(select.shape[0]):
            for u in range(size):
                for v in range(size):
                    out[b, k, u, v] = 0.0
        p = positions[i]
        pr = p // width
        pc = p - pr * width
        d0 = dist[i, p]
        for u in range(size):
            rr = pr + u - radius
            for v in range(size):
                cc = pc + v - radius
                if rr < 0 or rr >= height or cc < 0 or cc >= width or neighbors[rr * width + cc, 0] < 0:
                    if slot[0] >= 0:
                        out[b, slot[0], u, v] = 1.0
                    if slot[2] >= 0:
                        out[b, slot[2], u, v] = 1.0
                    continue
                x = rr * width + cc
                if slot[2] >= 0:
                    dx = dist[i, x]
                    if dx >= UNREACHABLE or d0 >= UNREACHABLE:
                        out[b, slot[2], u, v] = 1.0
                    else:
                        val = (dx - d0) * scale
                        out[b, slot[2], u, v] = min(1.0, max(-1.0, val))
                if slot[4] >= 0:
                    w = wanted[x] - (1 if greedy[i] == x else 0)
                    if w > 0:
                        out[b, slot[4], u, v] = 1.0
                j = occ[x]
                if j >= 0:
                    if slot[7] >= 0:
                        out[b, slot[7], u, v] = min(stalled[j], 8) / 8.0
                    if j != i:
                        if slot[1] >= 0:
                            out[b, slot[1], u, v] = 1.0
                        if slot[5] >= 0 and positions[j] == goals[j]:
                            out[b, slot[5], u, v] = 1.0
                        if slot[6] >= 0:
                            dj = dist[j, x]
                            out[b, slot[6], u, v] = min(dj, 32) / 32.0
        if slot[3] >= 0:
            g = goals[i]
            gr = g // width - pr
            gc = g - (g // width) * width - pc
            gr = min(radius, max(-radius, gr))
            gc = min(radius, max(-radius, gc))
            out[b, slot[3], gr + radius, gc + radius] = 1.0


class DenseObserver:
    """Builds the dense windows of the module docstring for one env's agents.

    Args:
        grid: the map.
        radius: the window is ``2 * radius + 1`` cells wide.
        channels: channel names from :data:`DENSE_CHANNELS` (default: all, in that order).
    """

    def __init__(self, grid: GridMap, radius: int = 5,
                 channels: Sequence[str] = DENSE_CHANNELS) -> None:
        if int(radius) < 1:
            raise EnvConfigError(f"expected a dense observation radius >= 1, found {radius}")
        unknown = [c for c in channels if c not in DENSE_CHANNELS]
        if unknown or not channels:
            raise EnvConfigError(f"expected dense channels from {list(DENSE_CHANNELS)}, found "
                                 f"{list(channels)}")
        self.grid = grid
        self.radius = int(radius)
        self.channels = tuple(channels)
        self._select = np.array([DENSE_CHANNELS.index(c) for c in self.channels], dtype=np.int64)
        self._goals = np.empty(0, dtype=np.int32)
        self._dist = np.empty((0, grid.num_cells), dtype=np.int32)
        self._prev: np.ndarray | None = None
        self._stalled = np.zeros(0, dtype=np.int64)
        self._step: int | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        size = 2 * self.radius + 1
        return (len(self.channels), size, size)

    def reset(self) -> None:
        """Forget the previous cells (a new episode); distance tables are kept."""
        self._prev = None
        self._step = None

    def distances(self, goals: np.ndarray) -> np.ndarray:
        """``(N, cells)`` int32 BFS distances to ``goals``; rows recomputed only where a goal
        changed since the last call."""
        goals = np.asarray(goals, dtype=np.int32)
        if goals.shape != self._goals.shape:
            self._goals = np.full(goals.shape, -1, dtype=np.int32)
            self._dist = np.empty((goals.shape[0], self.grid.num_cells), dtype=np.int32)
        for k in np.flatnonzero(goals != self._goals):
            bfs_fill(self.grid.neighbors, np.int64(goals[k]), self._dist[k])
        self._goals = goals.copy()
        return self._dist

    def _count_step(self, positions: np.ndarray, step: int | None) -> None:
        if self._prev is None or self._prev.shape != positions.shape:
            self._stalled = np.zeros(positions.shape[0], dtype=np.int64)
        elif step is None or step != self._step:
            moved = positions != self._prev
            self._stalled = np.where(moved, 0, self._stalled + 1)
        self._prev = positions.copy()
        self._step = step

    def observe(self, positions: np.ndarray, goals: np.ndarray, live: np.ndarray | None = None,
                rows: np.ndarray | None = None, step: int | None = None,
                out: np.ndarray | None = None) -> np.ndarray:
        """Windows ``(len(rows), C, S, S)`` float32 of agents ``rows`` (default: the live ones).

        ``positions``, ``goals``, ``live``: per-agent arrays of all agents of the env;
        ``step``: the env's step counter (module docstring, "stalled").
        """
        positions = np.asarray(positions, dtype=np.int64)
        goals = np.asarray(goals, dtype=np.int64)
        live = np.ones(positions.shape[0], dtype=np.bool_) if live is None else \
            np.asarray(live, dtype=np.bool_)
        if rows is None:
            rows = np.flatnonzero(live)
        rows = np.asarray(rows, dtype=np.int64)
        dist = self.distances(goals)
        self._count_step(positions, step)
        if out is None:
            out = np.empty((rows.shape[0], *self.shape), dtype=np.float32)
        dense_kernel(self.grid.neighbors, self.grid.height, self.grid.width, self.radius, dist,
                     positions, goals, live, self._stalled, rows, self._select, out)
        return out

    def greedy_cells(self, positions: np.ndarray, goals: np.ndarray,
                     live: np.ndarray | None = None) -> np.ndarray:
        """Each agent's greedy next cell (channel ``neighbour_next``'s rule)."""
        positions = np.asarray(positions, dtype=np.int64)
        goals = np.asarray(goals, dtype=np.int64)
        live = np.ones(positions.shape[0], dtype=np.bool_) if live is None else \
            np.asarray(live, dtype=np.bool_)
        out = np.empty(positions.shape[0], dtype=np.int64)
        _greedy_cells(self.grid.neighbors, self.distances(goals), positions, goals, live, out)
        return out
