"""The PIBT step kernel: preferences + current cells -> one conflict-free next configuration.

PIBT (Okumura, Machida, Defago and Tamura, AIJ 2022) decides one time step for all agents at
once. Agents are visited in decreasing priority. An agent takes its most preferred free cell; if
that cell holds an agent that has not decided yet, that agent *inherits* the priority and must
move away first (recursively); if it cannot, the first agent backtracks to its next preference.
An agent that finds nothing stays where it is. The swap operation of lacam3 (Okumura, AAMAS
2024) is optional: when two agents face each other in a one-cell-wide corridor and both need to
pass, the first one steps back and *pulls* the other behind it, so that the pair can swap at the
next branching cell instead of pushing each other back and forth (plain PIBT's livelock).

Contract of :func:`pibt_step` (the one core that every user calls):

* **Preferences.** ``prefs`` is an ``(N, 5)`` float matrix, column = action (0 wait, 1 up
  (row-1), 2 down (row+1), 3 left (col-1), 4 right (col+1), :class:`mapf_env.types.Action`),
  higher = preferred. ``-inf`` forbids an action; actions into walls or off the map (-1 in the
  grid's neighbour table) are always forbidden. Waiting may be forbidden too, but an agent
  that finds no allowed free cell then still stays (the only safe fallback), so the output is
  always a configuration. Equal preferences are tried in action order (wait first): the kernel
  is deterministic; randomised tie-breaking belongs in the preferences (:func:`greedy_preferences`
  adds seeded noise below the distance resolution).
* **Priorities.** ``priorities`` ``(N,)`` float: higher goes first; equal priorities by agent id.
* **Result.** ``next_cells`` ``(N,)`` int32 with, for every agent, its current cell or a
  neighbour of it, no two agents on one cell (no vertex conflict) and no two agents exchanging
  cells (no swap conflict). Following an agent into the cell it leaves and rotations of three or
  more agents do occur: they are legal under the env's step rule (DESIGN.md), so
  ``MAPFParallelEnv.step`` with the actions of :func:`moves_to_actions` executes every move
  exactly (no move is cancelled, no collision is counted) and validate_solution accepts the
  resulting paths.
* **Swap** (``swap=True``) needs each agent's distances to its goal, given as ``goal_dist`` rows
  ``(R, cells)`` int and ``dist_row`` ``(N,)`` (agent ``i`` reads row ``dist_row[i]``; several
  agents may share a row, and a caller keeps only the rows it needs, e.g. one per distinct goal,
  refreshed when a goal changes). Callers without goals (a learned policy's scores) pass only
  preferences and leave ``swap=False``. The swap test follows lacam3's rules: it reads the
  distances of the agents involved along the corridor, a dead end counts as absent when the
  agent on it is at its goal, and the pulled agent is moved only into the cell the puller
  vacates when nobody reserved it. Under swap the preferences still rank the cells, but an agent
  that starts a swap walks its ranking backwards (lacam3's "reverse vertex scoring").
* **Constraints** (for LaCAM): ``next_cells`` may be preset (cell >= 0) for some agents; those
  moves are kept and the others planned around them. :func:`pibt_step` then returns
  ``ok=False`` when the preset moves conflict with each other or an unconstrained agent finds no
  cell (its only option would collide with a preset move); without presets it always succeeds.

Memory: the kernel itself uses O(cells + N) scratch; distances are whatever rows the caller
passes (the planner reuses the instance's per-agent tables, the policy keeps one row per agent
and refills it by BFS only when that agent's goal changes).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.core.distance import DistanceRows
from mapf_env.types import NUM_ACTIONS, UNREACHABLE

__all__ = ["PIBTScratch", "greedy_preferences", "init_priorities", "moves_to_actions",
           "pibt_step", "update_priorities"]

NO_AGENT = -1


@nb.njit(cache=True, nogil=True, inline="always")  # inlined: faster steps
def _degree(neighbors, cell):
    """Number of move neighbours (wait not counted)."""
    n = 0
    for a in range(1, neighbors.shape[1]):
        if neighbors[cell, a] >= 0:
            n += 1
    return n


@nb.njit(cache=True, nogil=True, inline="always")  # inlined: faster steps
def _dist(goal_dist, dist_row, agent, cell):
    return goal_dist[dist_row[agent], cell]


@nb.njit(cache=True, nogil=True)
def _corridor_step(neighbors, goal_dist, dist_row, occ_now, v_pusher, v_puller):
    """Neighbours of ``v_puller`` that still count (lacam3): not ``v_pusher``, and not a dead end
    whose occupant sits on its goal. Returns ``(count, the last such cell)``."""
    n = 0
    last = -1
    for a in range(1, neighbors.shape[1]):
        u = neighbors[v_puller, a]
        if u < 0:
            continue
        k = occ_now[u]
        if u == v_pusher or (k != NO_AGENT and _degree(neighbors, u) == 1
                             and _dist(goal_dist, dist_row, k, u) == 0):
            continue
        n += 1
        last = u
    return n, last


@nb.njit(cache=True, nogil=True)
def _swap_required(neighbors, goal_dist, dist_row, occ_now, pusher, puller, v_pusher, v_puller):
    """Whether ``pusher`` (at ``v_pusher``) and ``puller`` (at ``v_puller``) must exchange
    places along a corridor: walk the corridor while the pusher gets closer to its goal; at a
    branching cell they could pass, so no swap; at the end, a swap is needed when both gain."""
    steps = 0
    limit = neighbors.shape[0]
    while (_dist(goal_dist, dist_row, pusher, v_puller)
           < _dist(goal_dist, dist_row, pusher, v_pusher)) and steps < limit:
        n, nxt = _corridor_step(neighbors, goal_dist, dist_row, occ_now, v_pusher, v_puller)
        if n >= 2:
            return False
        if n <= 0:
            break
        v_pusher = v_puller
        v_puller = nxt
        steps += 1
    d_pusher_at_pusher = _dist(goal_dist, dist_row, pusher, v_pusher)
    return (_dist(goal_dist, dist_row, puller, v_pusher)
            < _dist(goal_dist, dist_row, puller, v_puller)) and (
        d_pusher_at_pusher == 0
        or _dist(goal_dist, dist_row, pusher, v_puller) < d_pusher_at_pusher)


@nb.njit(cache=True, nogil=True)
def _swap_possible(neighbors, goal_dist, dist_row, occ_now, v_pusher_origin, v_puller_origin):
    """Simulate pulling along the corridor: possible once a branching cell is reached."""
    v_pusher = v_pusher_origin
    v_puller = v_puller_origin
    steps = 0
    limit = neighbors.shape[0]
    while v_puller != v_pusher_origin and steps < limit:
        n, nxt = _corridor_step(neighbors, goal_dist, dist_row, occ_now, v_pusher, v_puller)
        if n >= 2:
            return True
        if n <= 0:
            return False
        v_pusher = v_puller
        v_puller = nxt
        steps += 1
    return False


@nb.njit(cache=True, nogil=True)
def _swap_partner(i, cells, cand, ncand, neighbors, goal_dist, dist_row, occ_now, nxt):
    """lacam3's ``is_swap_required_and_possible``: the agent that ``i`` should pull, or -1."""
    best = cand[i, 0]
    here = cells[i]
    j = occ_now[best]
    if (j != NO_AGENT and j != i and nxt[j] < 0
            and _swap_required(neighbors, goal_dist, dist_row, occ_now, i, j, here, cells[j])
            and _swap_possible(neighbors, goal_dist, dist_row, occ_now, cells[j], here)):
        return j
    if best != here:  # clearing: a neighbour that would have to back through i's way
        for a in range(1, neighbors.shape[1]):
            u = neighbors[here, a]
            if u < 0:
                continue
            k = occ_now[u]
            if (k != NO_AGENT and best != cells[k]
                    and _swap_required(neighbors, goal_dist, dist_row, occ_now, k, i, here, best)
                    and _swap_possible(neighbors, goal_dist, dist_row, occ_now, best, here)):
                return k
    return -1


@nb.njit(cache=True, nogil=True, inline="always")  # inlined: faster steps
def _prepare(i, cells, prefs, neighbors, cand, candp, ncand):
    """Agent ``i``'s allowed cells, most preferred first (ties in action order)."""
    here = cells[i]
    n = 0
    for a in range(NUM_ACTIONS):
        c = neighbors[here, a]
        p = prefs[i, a]
        if c < 0 or p == -np.inf:
            continue
        pos = n  # insertion sort, descending preference, stable
        while pos > 0 and candp[i, pos - 1] < p:
            cand[i, pos] = cand[i, pos - 1]
            candp[i, pos] = candp[i, pos - 1]
            pos -= 1
        cand[i, pos] = c
        candp[i, pos] = p
        n += 1
    ncand[i] = n


@nb.njit(cache=True, nogil=True)
def _pibt_kernel(neighbors, cells, prefs, order, goal_dist, dist_row, swap, nxt,
                 occ_now, occ_next, cand, candp, ncand, kidx, partner, stack):
    """Core of :func:`pibt_step` (module docstring). ``nxt`` holds presets (>= 0) or -1 and
    receives the result; ``occ_now``/``occ_next`` (cells,) must be -1 and are left -1."""
    num_agents = cells.shape[0]
    ok = True
    for i in range(num_agents):
        occ_now[cells[i]] = i
    for i in range(num_agents):
        v = nxt[i]
        if v >= 0:
            j = occ_now[v]
            if occ_next[v] != NO_AGENT or (j != NO_AGENT and j != i and nxt[j] == cells[i]):
                ok = False
            occ_next[v] = i
    if ok:
        for top in order:
            if nxt[top] >= 0:
                continue
            if not _run(top, cells, prefs, neighbors, goal_dist, dist_row, swap, nxt, occ_now,
                        occ_next, cand, candp, ncand, kidx, partner, stack):
                ok = False
                break
    for i in range(num_agents):
        occ_now[cells[i]] = NO_AGENT
        if nxt[i] >= 0:
            occ_next[nxt[i]] = NO_AGENT
    return ok


@nb.njit(cache=True, nogil=True, inline="always")  # inlined: faster steps
def _start(i, cells, prefs, neighbors, goal_dist, dist_row, swap, nxt, occ_now, cand, candp,
           ncand, kidx, partner):
    _prepare(i, cells, prefs, neighbors, cand, candp, ncand)
    kidx[i] = 0
    partner[i] = -1
    if swap and ncand[i] > 0:
        partner[i] = _swap_partner(i, cells, cand, ncand, neighbors, goal_dist, dist_row,
                                   occ_now, nxt)
        if partner[i] >= 0:  # walk the ranking backwards
            n = ncand[i]
            for a in range(n // 2):
                tmp = cand[i, a]
                cand[i, a] = cand[i, n - 1 - a]
                cand[i, n - 1 - a] = tmp


@nb.njit(cache=True, nogil=True)
def _run(top, cells, prefs, neighbors, goal_dist, dist_row, swap, nxt, occ_now, occ_next, cand,
         candp, ncand, kidx, partner, stack):
    """One top-level PIBT call, recursion unrolled onto ``stack`` (each agent is on it at most
    once: it is decided, ``nxt >= 0``, while its pushes run). Returns False when ``top`` found
    no cell (only possible with presets)."""
    stack[0] = top
    depth = 1
    _start(top, cells, prefs, neighbors, goal_dist, dist_row, swap, nxt, occ_now, cand, candp,
           ncand, kidx, partner)
    child = -1  # -1: no child returned; 0: child failed; 1: child succeeded
    while depth > 0:
        i = stack[depth - 1]
        if child == 1:
            _succeed(i, cells, swap, nxt, occ_next, kidx, partner)
            depth -= 1
            continue  # child stays 1 for the caller
        if child == 0:
            kidx[i] += 1
        child = -1
        here = cells[i]
        pushed = False
        while kidx[i] < ncand[i]:
            u = cand[i, kidx[i]]
            if occ_next[u] != NO_AGENT:
                kidx[i] += 1
                continue
            j = occ_now[u]
            if j != NO_AGENT and nxt[j] == here:
                kidx[i] += 1
                continue
            occ_next[u] = i
            nxt[i] = u
            if j != NO_AGENT and j != i and nxt[j] < 0:
                stack[depth] = j
                depth += 1
                _start(j, cells, prefs, neighbors, goal_dist, dist_row, swap, nxt, occ_now,
                       cand, candp, ncand, kidx, partner)
                pushed = True
                break
            child = 1
            break
        if pushed:
            continue
        if child == 1:
            _succeed(i, cells, swap, nxt, occ_next, kidx, partner)
            depth -= 1
            continue
        # no cell: stay (safe unless a preset move took this cell; then the caller sees False)
        failed_top = depth == 1 and occ_next[here] != NO_AGENT and occ_next[here] != i
        occ_next[here] = i
        nxt[i] = here
        depth -= 1
        child = 0
        if failed_top:
            return False
    return True


@nb.njit(cache=True, nogil=True, inline="always")  # inlined: faster steps
def _succeed(i, cells, swap, nxt, occ_next, kidx, partner):
    """``i`` secured its cell; with swap, after its first choice, pull its partner behind it."""
    if swap and kidx[i] == 0:
        j = partner[i]
        here = cells[i]
        if j >= 0 and nxt[j] < 0 and occ_next[here] == NO_AGENT:
            occ_next[here] = j
            nxt[j] = here


class PIBTScratch:
    """Reusable work arrays of the kernel for one grid and agent count (saves allocations in
    loops; :func:`pibt_step` makes one when none is given)."""

    __slots__ = ("occ_now", "occ_next", "cand", "candp", "ncand", "kidx", "partner", "stack")

    def __init__(self, num_cells: int, num_agents: int) -> None:
        self.occ_now = np.full(num_cells, NO_AGENT, dtype=np.int32)
        self.occ_next = np.full(num_cells, NO_AGENT, dtype=np.int32)
        self.cand = np.empty((num_agents, NUM_ACTIONS), dtype=np.int32)
        self.candp = np.empty((num_agents, NUM_ACTIONS), dtype=np.float64)
        self.ncand = np.empty(num_agents, dtype=np.int32)
        self.kidx = np.empty(num_agents, dtype=np.int32)
        self.partner = np.empty(num_agents, dtype=np.int32)
        self.stack = np.empty(num_agents, dtype=np.int32)

    def fits(self, num_cells: int, num_agents: int) -> bool:
        return self.occ_now.shape[0] == num_cells and self.cand.shape[0] == num_agents


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` read-only (a view, no copy; ``a`` itself when it is read-only already). numba
    compiles one specialisation per array type, and read-only is part of the type: cells and
    distance tables reach the kernels read-only from some callers (``GridMap.neighbors``, the
    env's positions, cached distance rows) and writable from others. Passing them read-only
    keeps it to one compile per dtype (a cold run compiled the kernel tree three times)."""
    if not a.flags.writeable:
        return a
    view = a.view()
    view.flags.writeable = False
    return view


_NO_DIST = _frozen(np.zeros((1, 1), dtype=np.int32))


def pibt_step(neighbors: np.ndarray, cells: np.ndarray, prefs: np.ndarray,
              priorities: np.ndarray, *, swap: bool = False,
              goal_dist: np.ndarray | DistanceRows | None = None,
              dist_row: np.ndarray | None = None,
              preset: np.ndarray | None = None, scratch: PIBTScratch | None = None,
              out: np.ndarray | None = None, order: np.ndarray | None = None,
              ) -> tuple[np.ndarray, bool]:
    """One PIBT step (module docstring): ``(next_cells, ok)``.

    Args:
        neighbors: ``GridMap.neighbors``, ``(cells, 5)`` int32.
        cells: current cell per agent ``(N,)`` (distinct).
        prefs: ``(N, 5)`` float64 preferences, higher = preferred, ``-inf`` = forbidden.
        priorities: ``(N,)`` float, higher decides first (ties by agent id).
        swap: lacam3's swap operation; needs ``goal_dist``.
        goal_dist: ``(R, cells)`` distances to the goals (any integer type, or a
            :class:`~mapf_env.core.distance.DistanceRows`); ``dist_row[i]`` picks agent ``i``'s
            row (default ``arange(N)``, one row per agent).
        preset: ``(N,)`` int32 fixed next cells (-1 = free), for LaCAM's constraints.
        scratch: reusable work arrays (:class:`PIBTScratch`).
        out: where to write the next cells (``(N,)`` int32); a fresh array when None.
        order: the agents by decreasing priority, ties by id (``np.argsort(-priorities,
            kind="stable")``, int64), when the caller has it already (LaCAM keeps one per node).
    """
    cells = np.ascontiguousarray(cells, dtype=np.int32)
    num_agents = cells.shape[0]
    if swap:
        if goal_dist is None:
            raise ValueError("expected goal_dist for swap=True (the swap test reads distances "
                             "to goals); pass swap=False for preferences alone")
        if dist_row is None:
            dist_row = np.arange(num_agents, dtype=np.int32)
        table = _frozen(_table(goal_dist)[0])
    else:
        table = _NO_DIST
        dist_row = np.zeros(num_agents, dtype=np.int32)
    if scratch is None or not scratch.fits(neighbors.shape[0], num_agents):
        scratch = PIBTScratch(neighbors.shape[0], num_agents)
    nxt = np.empty(num_agents, dtype=np.int32) if out is None else out
    if preset is None:
        nxt.fill(-1)
    else:
        nxt[:] = preset
    if order is None:
        order = np.argsort(-np.asarray(priorities, dtype=np.float64), kind="stable")
    ok = _pibt_kernel(_frozen(neighbors), _frozen(cells), np.asarray(prefs, dtype=np.float64),
                      np.asarray(order, dtype=np.int64), table,
                      np.asarray(dist_row, dtype=np.int32), bool(swap), nxt, scratch.occ_now,
                      scratch.occ_next, scratch.cand, scratch.candp, scratch.ncand, scratch.kidx,
                      scratch.partner, scratch.stack)
    return nxt, bool(ok)


def _table(goal_dist):
    """``(rows, sentinel)`` of a distance argument: a :class:`DistanceRows` store, or an array
    (int32/int64 rows use ``UNREACHABLE``; narrower types their largest value)."""
    if isinstance(goal_dist, DistanceRows):
        return goal_dist.table, goal_dist.unreachable
    table = np.asarray(goal_dist)
    if table.dtype.itemsize >= 4 and table.dtype.kind == "i":
        return table, int(UNREACHABLE)
    return table, int(np.iinfo(table.dtype).max)


@nb.njit(cache=True, nogil=True)
def _greedy_kernel(neighbors, cells, goal_dist, dist_row, noise, unreachable, out):
    for i in range(cells.shape[0]):
        row = dist_row[i]
        for a in range(NUM_ACTIONS):
            c = neighbors[cells[i], a]
            if c < 0:
                out[i, a] = -np.inf
                continue
            d = goal_dist[row, c]
            out[i, a] = -np.inf if d >= unreachable else -(d + noise[i, a])


def greedy_preferences(neighbors: np.ndarray, cells: np.ndarray,
                       goal_dist: np.ndarray | DistanceRows,
                       dist_row: np.ndarray | None = None, *,
                       rng: np.random.Generator | None = None,
                       out: np.ndarray | None = None) -> np.ndarray:
    """Distance-greedy preferences: ``-(distance to goal + u)`` with ``u`` uniform in [0, 1)
    drawn from ``rng`` (the tie-breaking of PIBT/lacam3; without ``rng`` no noise, ties in
    action order). A cell that is closer to the goal is always preferred; moves into walls and
    cells that cannot reach the goal are ``-inf``. ``goal_dist``: int32 rows with
    ``UNREACHABLE``, a compact :class:`~mapf_env.core.distance.DistanceRows` or its table."""
    cells = np.ascontiguousarray(cells, dtype=np.int32)
    num_agents = cells.shape[0]
    if dist_row is None:
        dist_row = np.arange(num_agents, dtype=np.int32)
    noise = (rng.random((num_agents, NUM_ACTIONS)) if rng is not None
             else np.zeros((num_agents, NUM_ACTIONS)))
    if out is None:
        out = np.empty((num_agents, NUM_ACTIONS), dtype=np.float64)
    table, unreachable = _table(goal_dist)
    _greedy_kernel(_frozen(neighbors), _frozen(cells), _frozen(table),
                   np.asarray(dist_row, dtype=np.int32), noise, unreachable, out)
    return out


def init_priorities(start_dist: np.ndarray, num_cells: int) -> np.ndarray:
    """PIBT's initial priorities: distance to goal / cells (in [0, 1): far agents first)."""
    return np.asarray(start_dist, dtype=np.float64) / float(max(1, num_cells))


def update_priorities(priorities: np.ndarray, at_goal: np.ndarray) -> None:
    """PIBT's dynamic priorities, in place: +1 for every agent not at its goal, and back to the
    fractional part (its initial tie-breaker) for an agent at its goal."""
    np.add(priorities, 1.0, out=priorities, where=~at_goal)
    np.subtract(priorities, np.floor(priorities), out=priorities, where=at_goal)


def moves_to_actions(neighbors: np.ndarray, cells: np.ndarray, next_cells: np.ndarray,
                     ) -> np.ndarray:
    """``(N,)`` int64 action that moves each agent from ``cells`` to ``next_cells``
    (0 when they are equal; a non-neighbour is a ValueError)."""
    table = neighbors[np.asarray(cells, dtype=np.int64)]
    hit = table == np.asarray(next_cells)[:, None]
    if not hit.any(axis=1).all():
        bad = int(np.flatnonzero(~hit.any(axis=1))[0])
        raise ValueError(f"expected next cell of agent {bad} to be its cell or a neighbour, "
                         f"found {int(next_cells[bad])} from {int(cells[bad])}")
    return np.argmax(hit, axis=1).astype(np.int64)

