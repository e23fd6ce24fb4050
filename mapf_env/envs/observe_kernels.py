"""The env's observation kernels: egocentric windows over padded maps, the padded distance
tables, action masks (split from :mod:`mapf_env.envs.kernels`, which re-exports every name).

Shapes and the padding scheme are described in :mod:`mapf_env.envs.kernels`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.core.distance import bfs_fill

#: Observation channels.
OBS_OBSTACLES, OBS_AGENTS, OBS_GOAL, OBS_COST_TO_GO = 0, 1, 2, 3
NUM_OBS_CHANNELS = 4


# ``fastmath=True`` on observe_kernel and its helpers: ``_observe_row`` needs it for its cost-to-go,
# and LLVM does not inline a function into one with other fast-math attributes, so without it
# on the callers each agent's row and window refresh paid a call (about 8 % of the observation
# kernel at 10 and 100 agents). The callers do no float arithmetic (stores of 0 and 1, exact
# uint16 -> float32 conversions), so their results are unchanged bit for bit.

# The observation kernels read maps padded by ``r`` cells on every side (obstacle, no agent, no
# distance), so each window row is one contiguous run of ``2r+1`` cells with no bounds checks, and
# index them with unsigned integers: numba then skips its negative-index wraparound and the short
# row loops vectorise (several times faster than signed indices or per-agent array views, which
# also cost a reference-count update each).


#: Columns of the per-cell geometry table ``geom`` (``(cells, 3)`` int32, see
#: :func:`cell_geometry`): row, column, and the cell's id in the padded map.
G_ROW, G_COL, G_PADDED = 0, 1, 2


def cell_geometry(height: int, width: int, radius: int) -> np.ndarray:
    """The ``geom`` table of the observation kernels: per-cell lookups instead of integer
    divisions (``p // width``), which cost tens of cycles each."""
    rows, cols = np.divmod(np.arange(height * width, dtype=np.int64), width)
    geom = np.empty((height * width, 3), dtype=np.int32)
    geom[:, G_ROW] = rows
    geom[:, G_COL] = cols
    geom[:, G_PADDED] = (rows + radius) * (width + 2 * radius) + cols + radius
    return geom


@nb.njit(cache=True, nogil=True, fastmath=True)
def _sync_agent_grid(agent_grid, agent_mark, e, positions, active, geom):
    """Make ``agent_grid[e]`` (padded, 1.0 where a live agent stands) match env ``e``.

    ``agent_mark[e, i]`` is the padded cell where agent ``i``'s 1.0 was written (-1: none), so
    only agents that moved, left or (re)appeared since the last call touch the grid. All stale
    marks are cleared before any new one is set, so an agent stepping into a cell just left by
    another keeps its 1.0 (live cells are distinct both before and after).
    """
    num_agents = positions.shape[1]
    for i in range(num_agents):
        m = agent_mark[e, i]
        if m >= 0 and (not active[e, i] or m != geom[positions[e, i], G_PADDED]):
            agent_grid[e, np.uint64(m)] = 0.0
    for i in range(num_agents):
        want = geom[positions[e, i], G_PADDED] if active[e, i] else -1
        if agent_mark[e, i] != want:
            if want >= 0:
                agent_grid[e, np.uint64(want)] = 1.0
            agent_mark[e, i] = want


@nb.njit(cache=True, nogil=True, inline="always")
def _load_line(win, row, dst, stride, table, start, size):
    """``win[row, dst + k * stride] = table[row, start + k]`` for ``k < S`` (as float32)."""
    r = np.uint64(row)
    d = np.uint64(dst)
    st = np.uint64(stride)
    src = np.uint64(start)
    for k in range(np.uint64(size)):
        win[r, d + k * st] = np.float32(table[r, src + k])


@nb.njit(cache=True, nogil=True, fastmath=True)
def _refresh_window(dist_rows, dist_cols, geom, wp, hp, row, p, cached_at, win, window):
    """Make ``win[row]`` (flat ``S*S`` float32 distances around ``cached_at``) the window at ``p``.

    After a one-cell move the window shifts by one row (``S`` values) or one value, and only the
    line entering it is read: a row of the agent's padded table ``dist_rows[row]``, or for a
    sideways move a row of its transposed copy ``dist_cols[row]`` (one line per padded map
    column), one or two cache lines either way. A one-value shift carries a neighbouring row's
    edge value into the vacated column, which the edge load then overwrites. Anything else
    (first call, a jump) reads all ``S`` rows. ``cached_at`` is -1 when the cache is empty.
    ``window``: as in :func:`observe_kernel` (the size as a compile-time constant lets the
    shifts vectorise: about 15 % of an observation at 100 agents).
    """
    size = len(window)
    pr = geom[p, G_ROW]
    pc = geom[p, G_COL]
    dr = dc = size  # no usable cache: rebuild
    if cached_at >= 0:
        dr = pr - geom[cached_at, G_ROW]
        dc = pc - geom[cached_at, G_COL]
    r = np.uint64(row)
    s = np.uint64(size)
    area = s * s
    one = np.uint64(1)
    # padded coordinates: map cell (a, b) is padded (a + r, b + r), so the window's top-left
    # corner (pr - r, pc - r) is padded (pr, pc); flat unsigned loops vectorise
    if dr == 1 and dc == 0:  # up by a row, a new bottom row
        for k in range(area - s):
            win[r, k] = win[r, k + s]
        _load_line(win, row, (size - 1) * size, 1, dist_rows, (pr + size - 1) * wp + pc, size)
    elif dr == -1 and dc == 0:  # down by a row, a new top row
        for k in range(area - s):
            j = area - one - k
            win[r, j] = win[r, j - s]
        _load_line(win, row, 0, 1, dist_rows, pr * wp + pc, size)
    elif dc == 1 and dr == 0:  # left by one, a new right column
        for k in range(area - one):
            win[r, k] = win[r, k + one]
        _load_line(win, row, size - 1, size, dist_cols, (pc + size - 1) * hp + pr, size)
    elif dc == -1 and dr == 0:  # right by one, a new left column
        for k in range(area - one):
            j = area - one - k
            win[r, j] = win[r, j - one]
        _load_line(win, row, 0, size, dist_cols, pc * hp + pr, size)
    else:
        for y in range(size):
            _load_line(win, row, y * size, 1, dist_rows, (pr + y) * wp + pc, size)


@nb.njit(cache=True, nogil=True, fastmath=True)
def _observe_row(blocked_pad, agent_grid, win, e, geom, p, wp, window, row, out):
    """All four channels of one agent into the flat ``out[row]`` (the caller sets the goal).

    ``blocked_pad`` and ``agent_grid[e]`` are padded maps, so every window row of channels 0
    and 1 is one contiguous copy; channels 2 and 3 are single flat loops.
    """
    size = len(window)
    radius = size // 2
    s = np.uint64(size)
    area = s * s
    r = np.uint64(row)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    # the window's top-left corner (pr - r, pc - r) is padded cell (pr, pc)
    src = np.uint64(geom[p, G_ROW]) * np.uint64(wp) + np.uint64(geom[p, G_COL])
    for y in range(s):
        dst = y * s
        for x in range(s):
            out[r, dst + x] = blocked_pad[src + x]
        for x in range(s):
            out[r, area + dst + x] = agent_grid[e, src + x]
        src += np.uint64(wp)
    centre = np.uint64(radius) * s + np.uint64(radius)
    out[r, area + centre] = zero  # the agent itself
    goal0 = np.uint64(2) * area
    for k in range(area):
        out[r, goal0 + k] = zero
    ctg0 = np.uint64(3) * area
    d0 = win[r, centre]
    scale = np.float32(1.0 / (2.0 * radius))
    for k in range(area):
        # a sentinel distance saturates to 1, no branch (observe_kernel)
        out[r, ctg0 + k] = min(one, max(-one, (win[r, k] - d0) * scale))


@nb.njit(cache=True, nogil=True, fastmath=True)
def observe_kernel(blocked_pad, agent_grid, agent_mark, dist_rows, dist_cols, geom, wp,
                   positions, goals, active, rows, windows, window_at, window, env_mask,
                   zero_others, out):
    """Egocentric windows: ``out[e * N + i]`` for every row with ``rows[e, i]``.

    The distance tables must hold the current goals (the world calls :func:`refresh_tables`
    first whenever a goal changed).

    ``out`` is ``(E*N, 4 * S * S)`` float32 (a flat view of ``(E*N, 4, S, S)``). Envs without
    ``env_mask[e]`` are not touched; within the others, rows without ``rows[e, i]`` are
    zero-filled if ``zero_others``, else left as they are. Every map below is padded by
    ``radius`` cells on each side (``(H+2r) x (W+2r)``, ``P`` cells):

    * ``blocked_pad`` ``(P,)`` float32, 1 for blocked and padding cells;
    * ``agent_grid`` ``(E, P)`` float32 and ``agent_mark`` ``(E, N)``: the picture of the
      ``active`` agents, a pure cache brought up to date here (:func:`_sync_agent_grid`);
    * ``dist_rows`` ``(E*N, P)``: agent ``e * N + i``'s BFS distance table to its own goal, the
      sentinel (the table dtype's largest value, or UNREACHABLE) in blocked, unreachable and padding cells; ``dist_cols`` the same
      tables transposed (padded cell ``(a, b)`` at ``b * (H+2r) + a``);
    * ``windows`` ``(E*N, S*S)`` float32 and ``window_at`` ``(E, N)`` (-1: none): each agent's
      window of raw distances, a pure cache keyed by its centre (:func:`_refresh_window`);
    * ``geom``: per-cell lookups (:func:`cell_geometry`); ``wp`` the padded width;
      ``window`` any tuple of ``S`` values (its length, known at compile time, is the window
      size: numba compiles one specialisation per size, with constant loop bounds).

    All windows are refreshed first, then all outputs written, so that the scattered table
    reads of the refreshes overlap each other instead of queueing behind the output stores.

    Channels (``(4, 2r+1, 2r+1)``, the agent at the centre ``(r, r)``):

    0. obstacles: 1 for a blocked cell or a cell off the map;
    1. other agents: 1 where another live agent stands;
    2. own goal: 1 at the goal's cell; a goal outside the window is shown on the border cell
       nearest to it (its row and column offsets clipped to ``[-r, r]``);
    3. cost-to-go: ``clip((d(cell) - d(agent's cell)) / (2 r), -1, 1)`` with ``d`` the BFS
       distance to the own goal; 1 for blocked, unreachable and off-map cells. The best moves
       lead to the neighbour with the lowest value (``-1 / (2r)`` on a shortest path).
       The sentinel exceeds every finite distance by more than ``2r``, so sentinel cells
       saturate to 1 with no branch (and to 0, the others to -1, should the centre itself be
       the sentinel, as UNREACHABLE arithmetic gives).
    """
    radius = len(window) // 2
    num_envs, num_agents = positions.shape
    hp = dist_rows.shape[1] // wp
    size = 2 * radius + 1
    area = size * size
    for e in range(num_envs):
        if not env_mask[e]:
            continue
        _sync_agent_grid(agent_grid, agent_mark, e, positions, active, geom)
        for i in range(num_agents):
            p = positions[e, i]
            if rows[e, i] and window_at[e, i] != p:
                _refresh_window(dist_rows, dist_cols, geom, wp, hp, e * num_agents + i, p,
                                window_at[e, i], windows, window)
                window_at[e, i] = p
        for i in range(num_agents):
            row = e * num_agents + i
            if not rows[e, i]:
                if zero_others:
                    for k in range(4 * area):
                        out[row, k] = 0.0
                continue
            p = positions[e, i]
            _observe_row(blocked_pad, agent_grid, windows, e, geom, p, wp, window, row, out)
            g = goals[e, i]
            dy = min(radius, max(-radius, geom[g, G_ROW] - geom[p, G_ROW]))
            dx = min(radius, max(-radius, geom[g, G_COL] - geom[p, G_COL]))
            out[row, 2 * area + (dy + radius) * size + dx + radius] = 1.0


@nb.njit(cache=True, nogil=True)
def refresh_tables(goals, neighbors, table_goal, scratch, height, width, radius, sentinel,
                   dist_rows, dist_cols, window_at):
    """Refill the padded tables of the rows whose goal changed (``table_goal``, -1: none):
    a BFS from the goal, then copies into both padded layouts; the window cache of the row is
    dropped. Goals change at reset and when a checkpoint is visited."""
    num_envs, num_agents = goals.shape
    hp = height + 2 * radius
    wp = width + 2 * radius
    for k in range(num_envs * num_agents):
        e = k // num_agents
        i = k % num_agents
        g = goals[e, i]
        if table_goal[e, i] == g:
            continue
        bfs_fill(neighbors, np.int64(g), scratch)
        row = e * num_agents + i
        for a in range(height):
            for b in range(width):
                d = min(scratch[a * width + b], sentinel)
                dist_rows[row, (a + radius) * wp + b + radius] = d
                dist_cols[row, (b + radius) * hp + a + radius] = d
        table_goal[e, i] = g
        window_at[e, i] = -1


@nb.njit(cache=True, nogil=True)
def action_mask_kernel(neighbors, positions, active, out):
    """``out[e * N + i, a]`` = 1 where action ``a`` stays on the map and off obstacles.

    Only walls count (other agents do not): a masked action is exactly one that ``step`` would
    flag as ``invalid_action``. Inactive rows allow only the wait action.
    """
    num_envs, num_agents = positions.shape
    for e in range(num_envs):
        for i in range(num_agents):
            row = out[e * num_agents + i]
            if not active[e, i]:
                row[0] = 1
                for a in range(1, 5):
                    row[a] = 0
                continue
            p = positions[e, i]
            for a in range(5):
                row[a] = 1 if neighbors[p, a] >= 0 else 0


@nb.njit(cache=True, nogil=True)
def load_tables_kernel(table, height, width, radius, sentinel, dist_rows, dist_cols, first_row):
    """Copy BFS tables ``table`` (``(N, H*W)`` int32, UNREACHABLE where cut off) into the padded
    observation tables: ``dist_rows[first_row + i]`` row-major and ``dist_cols[first_row + i]``
    transposed (padded map ``(H+2r) x (W+2r)``), distances capped at ``sentinel``; the padding
    keeps the sentinel it was allocated with."""
    hp = height + 2 * radius
    wp = width + 2 * radius
    for i in range(table.shape[0]):
        row = first_row + i
        for a in range(height):
            for b in range(width):
                d = min(table[i, a * width + b], sentinel)
                dist_rows[row, (a + radius) * wp + b + radius] = d
                dist_cols[row, (b + radius) * hp + a + radius] = d
