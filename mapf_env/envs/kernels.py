"""Numba kernels of the env: move resolution, goals and rewards, episode flags, observations.

All kernels work on a *batch* of ``E`` envs with ``N`` agents each (the single PettingZoo env is
a batch of one), over preallocated arrays that they update in place; none allocates. Shapes:

* ``positions, goals`` ``(E, N)`` int32 flat cell ids; ``active`` ``(E, N)`` bool (an agent
  removed under ``on_goal="remove"`` is inactive: it neither acts nor occupies a cell);
* ``occupancy`` ``(E, cells)`` int32: the agent standing on each cell, or -1;
* ``claims`` ``(E, cells)`` int32 scratch, -1 everywhere between calls;
* the observation maps and tables are padded by ``r = obs_radius`` cells on every side (see
  :func:`observe_kernel`).

Observations (:func:`observe_kernel`) read padded maps, so every window row is one contiguous
run with no bounds checks, and keep, per agent, the window of raw distances around its last
observed cell; after a one-cell move only the new edge line of the agent's table is read (a row
of the padded table, or of its transposed copy for a sideways move), so a step touches one or
two cache lines per agent instead of a window's worth of table rows. Per-cell lookups
(:func:`cell_geometry`) replace integer divisions. :func:`step_observe_kernel` fuses the step,
the observations and the action masks into one call for the batched env.

The step rule (DESIGN.md, "Actions and the step rule") is applied in four linear passes:

1. targets: ``neighbors[position, action]``; a -1 entry (off the map, or into a blocked cell)
   makes the agent wait and flags ``invalid``. Every mover *claims* its target cell; a cell
   claimed twice is marked -2.
2. conflicts, judged on the intended moves: a mover whose target is claimed twice (vertex
   conflict) waits; a mover whose target holds an agent that intends to move into the mover's
   cell (swap conflict) waits.
3. blocking: starting from every agent that waits (by choice, by an invalid action, or by
   pass 2), the unique claimant of its cell (if any) waits too, repeated through a stack until
   nothing changes. This is the fixed point of "an agent whose target is the current cell of a
   waiting agent waits": each agent is pushed at most once, so the pass is O(N).
4. movers left move at once; following into a vacated cell and rotations of three or more
   agents go through, because only waiting agents block.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.core.distance import bfs_fill
from mapf_env.envs.tasks import advance_env

#: ``flags`` values of the step kernel: the agent waits, moves, or its move was cancelled.
WAITS = 0
MOVES = 1
BLOCKED = 2

#: Indices into the ``reward_weights`` array (see :class:`mapf_env.envs.rewards.RewardSpec`).
R_OFF_GOAL, R_ON_GOAL, R_ARRIVAL, R_COLLISION, R_INVALID = 0, 1, 2, 3, 4

#: Observation channels.
OBS_OBSTACLES, OBS_AGENTS, OBS_GOAL, OBS_COST_TO_GO = 0, 1, 2, 3
NUM_OBS_CHANNELS = 4


@nb.njit(cache=True, nogil=True)
def first_bad_action(actions: np.ndarray, active: np.ndarray, env_mask: np.ndarray) -> int:
    """Flat row ``e * N + i`` of the first active agent whose action is outside 0..4, else -1."""
    num_envs, num_agents = actions.shape
    for e in range(num_envs):
        if not env_mask[e]:
            continue
        for i in range(num_agents):
            if active[e, i]:
                a = actions[e, i]
                if a < 0 or a > 4:
                    return e * num_agents + i
    return -1


@nb.njit(cache=True, nogil=True)
def _resolve_env(neighbors, actions, pos, active, occ, claims, targets, flags, stack,
                 invalid, collided, headings):
    """The four passes of the module docstring for one env (1-D views)."""
    num_agents = pos.shape[0]
    # pass 1: targets, invalid moves, claims
    for i in range(num_agents):
        invalid[i] = False
        collided[i] = False
        flags[i] = WAITS
        if not active[i]:
            targets[i] = -1
            continue
        p = pos[i]
        t = neighbors[p, actions[i]]
        if t < 0:
            invalid[i] = True
            t = p
        targets[i] = t
        if t != p:
            flags[i] = MOVES
            claims[t] = i if claims[t] == -1 else -2
    # pass 2: vertex and swap conflicts on the intended moves
    top = 0
    for i in range(num_agents):
        if not active[i]:
            continue
        if flags[i] == WAITS:
            stack[top] = i
            top += 1
            continue
        t = targets[i]
        stop = claims[t] == -2
        if not stop:
            j = occ[t]
            stop = j >= 0 and flags[j] != WAITS and targets[j] == pos[i]
        if stop:
            flags[i] = BLOCKED
            collided[i] = True
            stack[top] = i
            top += 1
    # pass 3: whoever targets the cell of a waiting agent waits, to the fixed point
    while top > 0:
        top -= 1
        k = claims[pos[stack[top]]]
        if k >= 0 and flags[k] == MOVES:
            flags[k] = BLOCKED
            collided[k] = True
            stack[top] = k
            top += 1
    # pass 4: apply the remaining moves (vacate first, so following and rotations work)
    for i in range(num_agents):
        if flags[i] == MOVES:
            occ[pos[i]] = -1
    for i in range(num_agents):
        if flags[i] != WAITS:
            t = targets[i]
            claims[t] = -1
            if flags[i] == MOVES:
                occ[t] = i
                pos[i] = t
                headings[i] = actions[i]


@nb.njit(cache=True, nogil=True)
def _score_env(pos, goals, active, at_goal, occ, invalid, collided, rewards, reached,
               weights, remove_on_goal, task, e):
    """Goals, rewards and removals for one env after its moves and checkpoint visits; returns
    (on goal, still active).

    An agent that visited a checkpoint in the step counts as on its goal for the reward (the
    goal it walked to); ``at_goal`` is whether it stands on its *current* goal now, which after
    the visiting rule implies it has visited all its checkpoints. Removal needs that too.
    """
    num_agents = pos.shape[0]
    n_goal = 0
    n_active = 0
    for i in range(num_agents):
        reached[i] = False
        if not active[i]:
            rewards[i] = 0.0
            continue
        on = pos[i] == goals[i]
        scored = on
        finished = True
        if task is not None:
            scored = on or task[5][e, i] > 0
            finished = task[4][e, i] >= task[2][e, i]
        r = weights[R_ON_GOAL] if scored else weights[R_OFF_GOAL]
        if scored and not at_goal[i]:
            r += weights[R_ARRIVAL]
        if collided[i]:
            r += weights[R_COLLISION]
        if invalid[i]:
            r += weights[R_INVALID]
        rewards[i] = r
        at_goal[i] = on
        if on:
            n_goal += 1
            if remove_on_goal and finished:
                active[i] = False
                occ[pos[i]] = -1
                reached[i] = True
                continue
        n_active += 1
    return n_goal, n_active


@nb.njit(cache=True, nogil=True)
def step_kernel(neighbors, actions, positions, goals, active, at_goal, occupancy, claims,
                targets, flags, stack, invalid, collided, headings, rewards, reached, terminated,
                truncated, step_count, num_on_goal, returns, weights, remove_on_goal, max_cycles,
                env_mask, env_done, task):
    """One step of every env with ``env_mask[e]``; writes rewards and per-row episode flags.

    ``task`` is None with one goal per agent (one-shot), else ``(cells, start, length, cap,
    cursor, visits, key, pool_cells, pool_offsets, generate, lifelong, flags)`` (the world's
    ``task_*`` arrays): after the moves, the checkpoint rule
    (:func:`mapf_env.envs.tasks.advance_env`) advances each agent's current goal (``goals``)
    through its sequence; ``visits`` counts what each agent visited; ``flags[e]`` gets bit 1
    when env ``e``'s generated sequences need to grow and bit 2 when a goal changed. In
    ``lifelong`` mode no env terminates. (None compiles a specialisation without any of it:
    each array argument costs the dispatcher about 0.2 us per call.)

    Returns -1, or (changing nothing) the flat row ``e * N + i`` of the first live agent whose
    action is outside ``0..4``. ``returns[e]`` accumulates the env's rewards over all agents.

    Episode end (per env): ``on_goal="stay"``: every agent on its goal (its last checkpoint,
    all visited) -> all rows terminated;
    otherwise ``step_count == max_cycles`` -> all rows truncated. ``on_goal="remove"``: a row is
    terminated on the step its agent reaches its goal (and becomes inactive); rows still active at
    ``max_cycles`` are truncated. ``env_done[e]`` is set when env ``e`` has no live agent left.
    ``headings[e, i]`` becomes the action of the agent's last executed move (kept while it waits).
    Rows of envs not stepped get zero rewards and False flags.
    """
    num_envs, num_agents = positions.shape
    bad = first_bad_action(actions, active, env_mask)
    if bad >= 0:
        return bad
    for e in range(num_envs):
        env_done[e] = False
        if not env_mask[e]:
            for i in range(num_agents):
                rewards[e, i] = 0.0
                terminated[e, i] = False
                truncated[e, i] = False
                invalid[e, i] = False
                collided[e, i] = False
                reached[e, i] = False
            continue
        _resolve_env(neighbors, actions[e], positions[e], active[e], occupancy[e], claims[e],
                     targets[e], flags[e], stack, invalid[e], collided[e], headings[e])
        lifelong = False
        if task is not None:
            lifelong = task[10]
            task[11][e] = advance_env(positions[e], goals[e], active[e], task[0][e],
                                      task[1][e], task[2][e], task[3][e], task[4][e],
                                      task[5][e], task[6][e], task[7], task[8], task[9])
        n_goal, n_active = _score_env(positions[e], goals[e], active[e], at_goal[e],
                                      occupancy[e], invalid[e], collided[e], rewards[e],
                                      reached[e], weights, remove_on_goal, task, e)
        step_count[e] += 1
        num_on_goal[e] = n_goal
        total = 0.0
        for i in range(num_agents):
            total += rewards[e, i]
        returns[e] += total
        all_home = (not remove_on_goal) and (not lifelong) and n_goal == num_agents
        out_of_time = step_count[e] >= max_cycles
        for i in range(num_agents):
            if remove_on_goal:
                # an agent leaves ``active`` only by reaching its last goal, so "still active"
                # is "was live this step and did not finish"
                terminated[e, i] = reached[e, i]
                truncated[e, i] = out_of_time and active[e, i]
            else:
                terminated[e, i] = all_home
                truncated[e, i] = out_of_time and not all_home
        if remove_on_goal:
            env_done[e] = n_active == 0 or out_of_time
        else:
            env_done[e] = all_home or out_of_time
    return -1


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


@nb.njit(cache=True, nogil=True)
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


@nb.njit(cache=True, nogil=True)
def _refresh_window(dist_rows, dist_cols, geom, wp, hp, row, p, cached_at, win, radius):
    """Make ``win[row]`` (flat ``S*S`` float32 distances around ``cached_at``) the window at ``p``.

    After a one-cell move the window shifts by one row (``S`` values) or one value, and only the
    line entering it is read: a row of the agent's padded table ``dist_rows[row]``, or for a
    sideways move a row of its transposed copy ``dist_cols[row]`` (one line per padded map
    column), one or two cache lines either way. A one-value shift carries a neighbouring row's
    edge value into the vacated column, which the edge load then overwrites. Anything else
    (first call, a jump) reads all ``S`` rows. ``cached_at`` is -1 when the cache is empty.
    """
    size = 2 * radius + 1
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


@nb.njit(cache=True, nogil=True)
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
                                window_at[e, i], windows, radius)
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
        bfs_fill(neighbors, g, scratch)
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
def step_observe_kernel(neighbors, actions, positions, goals, active, at_goal, occupancy, claims,
                        targets, flags, stack, invalid, collided, headings, rewards, reached,
                        terminated, truncated, step_count, num_on_goal, returns, weights,
                        remove_on_goal, max_cycles, env_mask, env_done, blocked_pad,
                        agent_grid, agent_mark, dist_rows, dist_cols, geom, wp, windows,
                        window_at, window, all_envs, obs_out, mask_out):
    """:func:`step_kernel`, then (unless an episode ended) observations and action masks.

    One call per step of the batched env instead of three. Returns what :func:`step_kernel`
    returns (-1, or the row of a bad action, in which case nothing changed), or -2 when an
    episode ended or an agent was removed in the step: then nothing is observed and the caller
    finishes those rows before observing. Observations cover every env (``all_envs``) and their
    ``active`` rows, zeroing the others, as ``observe_kernel(..., rows=active, env_mask=all_envs,
    zero_others=True)``.
    """
    bad = step_kernel(neighbors, actions, positions, goals, active, at_goal, occupancy, claims,
                      targets, flags, stack, invalid, collided, headings, rewards, reached,
                      terminated, truncated, step_count, num_on_goal, returns, weights,
                      remove_on_goal, max_cycles, env_mask, env_done, None)
    if bad >= 0:
        return bad
    for e in range(env_done.shape[0]):
        if env_done[e]:
            return -2
    if remove_on_goal:
        num_envs, num_agents = reached.shape
        for e in range(num_envs):
            for i in range(num_agents):
                if reached[e, i]:
                    return -2
    observe_kernel(blocked_pad, agent_grid, agent_mark, dist_rows, dist_cols, geom, wp,
                   positions, goals, active, active, windows, window_at, window, all_envs,
                   True, obs_out)
    action_mask_kernel(neighbors, positions, active, mask_out)
    return -1


@nb.njit(cache=True, nogil=True)
def info_keys_kernel(cell_pattern, positions, at_goal, collided, invalid, cursor, after_step,
                     out):
    """``out[i] = 16 * cell_pattern[cell] + 8 * min(cursor, 1) + 4 * at_goal + 2 * collided
    + invalid`` for the agents of env 0, ``cell_pattern`` the action-mask bits of each cell
    (``cursor``: checkpoints visited; the templates cover one checkpoint per agent).

    ``after_step`` (one goal per agent, where the step kernel keeps no cursor): an agent on its
    goal after a step has visited it, so ``cursor[0, i]`` becomes 1 first.

    Everything an agent's ``infos`` entry holds is a function of this key (its action mask
    depends on the cell's pattern only), so the PettingZoo env can keep one template per key.
    """
    for i in range(positions.shape[1]):
        if after_step and at_goal[0, i]:
            cursor[0, i] = 1
        out[i] = (16 * cell_pattern[positions[0, i]] + 8 * min(cursor[0, i], 1)
                  + 4 * at_goal[0, i] + 2 * collided[0, i] + invalid[0, i])
    # nothing returned: boxing an array on the way out builds a new ndarray object (microseconds)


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


@nb.njit(cache=True, nogil=True)
def load_env_kernel(e, starts, goal_cells, positions, goals, active, at_goal, occupancy,
                    headings, step_count, num_on_goal, returns):
    """Put the agents of a new episode into env ``e`` (clears its old occupancy first)."""
    num_agents = positions.shape[1]
    occupancy[e, :] = -1
    n_goal = 0
    for i in range(num_agents):
        positions[e, i] = starts[i]
        goals[e, i] = goal_cells[i]
        active[e, i] = True
        at_goal[e, i] = starts[i] == goal_cells[i]
        if at_goal[e, i]:
            n_goal += 1
        occupancy[e, starts[i]] = i
        headings[e, i] = 0
    step_count[e] = 0
    num_on_goal[e] = n_goal
    returns[e] = 0.0
