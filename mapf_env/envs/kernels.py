"""Numba kernels of the env: move resolution, goals and rewards, episode flags, and the fused
step + observation kernel (the observation kernels themselves are in
:mod:`mapf_env.envs.observe_kernels`; their names are re-exported here).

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
the observations and the action masks into one call for the batched env;
:func:`single_step_kernel` the step, the observations and the info keys for the PettingZoo env,
taking the world's arrays as the few blocks they are views of (fewer arguments to unbox).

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

from mapf_env.envs.observe_kernels import (  # noqa: F401 (re-exported)
    G_COL,
    G_PADDED,
    G_ROW,
    NUM_OBS_CHANNELS,
    OBS_AGENTS,
    OBS_COST_TO_GO,
    OBS_GOAL,
    OBS_OBSTACLES,
    _load_line,
    _observe_row,
    _refresh_window,
    _sync_agent_grid,
    action_mask_kernel,
    cell_geometry,
    load_tables_kernel,
    observe_kernel,
    refresh_tables,
)
from mapf_env.envs.tasks import advance_env

#: ``flags`` values of the step kernel: the agent waits, moves, or its move was cancelled.
WAITS = 0
MOVES = 1
BLOCKED = 2

#: Indices into the ``reward_weights`` array (see :class:`mapf_env.envs.rewards.RewardSpec`).
R_OFF_GOAL, R_ON_GOAL, R_ARRIVAL, R_COLLISION, R_INVALID = 0, 1, 2, 3, 4



def compiled_entry(kernel, args: tuple):
    """The compiled entry point of ``kernel`` for the types of ``args``, else ``kernel``.

    A numba dispatcher resolves the type of every argument on every call (about 15 ns per
    array) before it reaches the compiled code; calling the entry point of the matching
    overload skips that. Only for call sites whose arguments keep their types for good (the
    same arrays, or arrays created the same way): the entry point converts its arguments by
    the overload's signature without checking them. Falls back to ``kernel`` (the dispatcher)
    when no overload matches exactly or numba's JIT is off.
    """
    try:
        sig = tuple(kernel.typeof_pyval(a) for a in args)
        return kernel.overloads[sig].entry_point
    except (AttributeError, KeyError, TypeError, ValueError):
        return kernel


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


#: Rows of the world's blocks (:class:`~mapf_env.envs.world.MAPFWorld` names a view for each),
#: in the order :func:`single_step_kernel` unpacks them.
AGENT_I32 = ("positions", "goals", "targets", "agent_mark", "window_at", "task_cursor",
             "table_goal", "_stack_row")
AGENT_BOOL = ("active", "at_goal", "invalid", "collided", "reached", "terminated", "truncated",
              "live_rows")
AGENT_I8 = ("headings", "flags")
CELL_I32 = ("occupancy", "claims")
ENV_I32 = ("step_count", "num_on_goal")
ENV_BOOL = ("env_done", "all_envs")


@nb.njit(cache=True, nogil=True)
def single_step_kernel(obs_out, max_cycles, neighbors, actions, agent_i32, agent_bool, agent_i8,
                       cell_i32, env_i32, env_bool, rewards, returns, weights, remove_on_goal,
                       pad_maps, tables, geom, wp, windows, window, cell_pattern, info_keys):
    """The PettingZoo env's step in one call: :func:`step_kernel` (one env, one goal per agent),
    then :func:`observe_kernel` into ``obs_out`` (``(N, 4, S, S)`` float32) for the agents live
    at the start of the step (``live_rows`` becomes ``active | reached``, the other rows are
    zeroed), then :func:`info_keys_kernel` (after a step) into ``info_keys``.

    The world's arrays come as the blocks they are views of (rows named by ``AGENT_I32`` ...
    ``ENV_BOOL``; ``pad_maps`` = blocked_pad, then agent_grid; ``tables`` = the row-major and
    the transposed distance tables): numba unboxes each array argument of each call (about
    50 ns), and one call with 22 arguments replaces three with 52, plus the Python around them.
    Returns what :func:`step_kernel` returns when an action is bad (its row; nothing changed),
    else ``-1 - status``, ``status`` bit 1: a row terminated, 2: a row truncated, 4: the
    episode ended, 8: an agent was removed.
    """
    positions, goals, targets = agent_i32[0], agent_i32[1], agent_i32[2]
    agent_mark, window_at, cursor, stack = agent_i32[3], agent_i32[4], agent_i32[5], agent_i32[7, 0]
    active, at_goal, invalid, collided = agent_bool[0], agent_bool[1], agent_bool[2], agent_bool[3]
    reached, terminated, truncated, rows = agent_bool[4], agent_bool[5], agent_bool[6], agent_bool[7]
    env_done, env_mask = env_bool[0], env_bool[1]
    bad = step_kernel(neighbors, actions, positions, goals, active, at_goal, cell_i32[0],
                      cell_i32[1], targets, agent_i8[1], stack, invalid, collided, agent_i8[0],
                      rewards, reached, terminated, truncated, env_i32[0], env_i32[1], returns,
                      weights, remove_on_goal, max_cycles, env_mask, env_done, None)
    if bad >= 0:
        return bad
    status = 4 if env_done[0] else 0
    for i in range(positions.shape[1]):
        rows[0, i] = active[0, i] or reached[0, i]
        if terminated[0, i]:
            status |= 1
        if truncated[0, i]:
            status |= 2
        if reached[0, i]:
            status |= 8
    n, c, h, w = obs_out.shape
    observe_kernel(pad_maps[0], pad_maps[1:], agent_mark, tables[0], tables[1], geom, wp,
                   positions, goals, active, rows, windows, window_at, window, env_mask, True,
                   obs_out.reshape((n, c * h * w)))
    info_keys_kernel(cell_pattern, positions, at_goal, collided, invalid, cursor, True,
                     info_keys)
    return -1 - status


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
