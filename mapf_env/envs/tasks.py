"""Checkpoint sequences and goal sources: the task part of the env's world.

Every agent has an ordered sequence of checkpoints (flat cell ids); its *current goal* is the
first one it has not visited, and ``MAPFWorld.goals`` always holds that current goal, so
observations, distance tables, ``env.unwrapped.instance()`` and every planner read the current
goal and need to know nothing else. The rules (pinned by ``tests/test_tasks.py``):

* **Visiting.** After each step, an agent that stands on its current goal has visited it; its
  cursor moves to the next checkpoint (and on past any following checkpoints on the same cell,
  which are visited in the same step). Positions at reset visit nothing: an agent that starts on
  its first checkpoint visits it at the end of step 1 if it is still there.
* **Last checkpoint.** Once the last checkpoint is visited the cursor equals the sequence length
  and the current goal stays the last checkpoint. In ``task_mode="one_shot"`` the episode ends
  (every agent terminated) after the first step at which every agent has visited all its
  checkpoints and stands on its last one; with one checkpoint per agent this is exactly the
  one-goal rule. In ``task_mode="lifelong"`` a goal source appends a new checkpoint whenever an
  agent visits its last one; an explicit sequence has no source, so its agent keeps its last
  goal (it stays a waiting obstacle and reaches no further goals). Lifelong episodes end only by
  truncation at ``max_cycles``.
* **Goal sources.** ``"explicit"``: given sequences (``goals=[[(r, c), ...], ...]`` with
  ``starts=``, or a task file). ``"random"``: uniform over the free cells of the starts'
  component. ``"warehouse"``: alternately a pick cell (a free cell beside a shelf, above or below
  it) and a drop cell (a station: a free cell of the side areas next to the left or right outer
  wall), starting with a pick. A generated goal never equals the agent's previous goal (for its
  first goal: its start), so it cannot be visited in the step it appears.
* **Reproducibility.** Generated goal ``k`` of agent ``i`` is a pure function of a 64-bit key,
  ``i``, ``k`` and the agent's previous goal (a counter-based hash, :func:`draw_goal`). The key
  is drawn from the env's reset RNG, so the goal sequences depend only on ``reset(seed=...)``,
  never on the policy or on how fast agents reach their goals. Goals of different agents are
  independent and may coincide (as in POGEMA's lifelong generator).

Storage (struct of arrays, per env ``e``): ``cells[e]`` holds every agent's checkpoints, agent
``i``'s in ``cells[e, start[e, i] : start[e, i] + length[e, i]]`` (capacity ``cap[e, i]``);
``cursor[e, i]`` is the index of its current goal (``== length`` when all are visited).
Explicit sequences are packed exactly; generated ones get a uniform capacity per agent that
doubles when an agent's slice is full (:meth:`MAPFWorld._grow_tasks`). :class:`TaskState`
is the packed public snapshot (the renderer's and GUI's contract).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import EnvConfigError

TASK_MODES = ("one_shot", "lifelong")
GOAL_SOURCES = ("explicit", "random", "warehouse")

#: Initial capacity per agent of generated sequences (doubled as needed).
GENERATED_CAPACITY = 16
#: Draws per generated goal before a goal equal to the previous one is accepted anyway.
MAX_DRAWS = 64


@dataclass(frozen=True)
class TaskState:
    """Every agent's checkpoints, packed agent-major (a snapshot; arrays are copies).

    Attributes:
        cells: int32 flat cell ids of all checkpoints; agent ``i``'s are
            ``cells[offsets[i]:offsets[i + 1]]``.
        offsets: int32, ``N + 1``.
        cursor: int32, ``N``: index of each agent's current goal in its slice; the checkpoints
            before it are visited (``cursor[i] == offsets[i+1] - offsets[i]``: all visited, the
            current goal is the last one). In lifelong mode the slices grow as goals are
            generated.
        mode: ``"one_shot"`` or ``"lifelong"``.
        source: ``"explicit"``, ``"random"`` or ``"warehouse"``.
    """

    cells: np.ndarray
    offsets: np.ndarray
    cursor: np.ndarray
    mode: str = "one_shot"
    source: str = "explicit"

    @property
    def num_agents(self) -> int:
        return int(self.cursor.shape[0])

    def checkpoints(self, agent: int) -> np.ndarray:
        """Agent ``agent``'s checkpoint cells, in order."""
        return self.cells[self.offsets[agent]:self.offsets[agent + 1]]

    def visited(self, agent: int) -> np.ndarray:
        """Bool per checkpoint of ``agent``: visited already."""
        n = int(self.offsets[agent + 1] - self.offsets[agent])
        return np.arange(n) < self.cursor[agent]

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    @property
    def goals_reached(self) -> np.ndarray:
        """Checkpoints visited per agent (the cursor)."""
        return self.cursor.copy()


# -------------------------------------------------------------------------------------------
# goal sources
# -------------------------------------------------------------------------------------------
def component_of(grid: GridMap, starts: np.ndarray) -> np.ndarray:
    """Flat ids of the free cells in the component of ``starts`` (all must share one)."""
    labels = grid.components()
    own = np.unique(labels[starts])
    if own.size != 1:
        raise EnvConfigError(
            "expected every start in one connected component for generated goals, found "
            f"starts in {own.size} components")
    return np.flatnonzero(labels == own[0]).astype(np.int32)


def random_pools(grid: GridMap, component: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One pool: every free cell of the component."""
    return component.astype(np.int32), np.array([0, component.shape[0]], dtype=np.int64)


def warehouse_cells(grid: GridMap) -> tuple[np.ndarray, np.ndarray]:
    """``(pick cells, station cells)`` of a warehouse map (module docstring).

    Picks: free cells directly above or below a blocked cell that is not on the outer border
    (a shelf). Stations: free cells in the column next to the left or right border. Works for
    any map with that shape (the MovingAI warehouses and POGEMA's wfi map alike).
    """
    free = grid.passable
    height, width = free.shape
    blocked_inner = ~free
    blocked_inner[[0, -1], :] = False
    blocked_inner[:, [0, -1]] = False
    pick = np.zeros_like(free)
    pick[:-1, :] |= blocked_inner[1:, :]
    pick[1:, :] |= blocked_inner[:-1, :]
    pick &= free
    # the station columns: first and last column holding a free cell
    cols = np.flatnonzero(free.any(axis=0))
    station = np.zeros_like(free)
    if cols.size:
        station[:, [cols[0], cols[-1]]] = True
    station &= free & ~pick
    return (np.flatnonzero(pick.reshape(-1)).astype(np.int32),
            np.flatnonzero(station.reshape(-1)).astype(np.int32))


def warehouse_pools(grid: GridMap, component: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two pools (picks, then stations) restricted to ``component``."""
    pick, station = warehouse_cells(grid)
    pick = np.intersect1d(pick, component).astype(np.int32)
    station = np.intersect1d(station, component).astype(np.int32)
    if pick.size == 0 or station.size == 0:
        raise EnvConfigError(
            f"expected a warehouse map (shelves with free cells above or below, free side "
            f"columns) for goals='warehouse', found {pick.size} pick and {station.size} "
            f"station cells on {grid.name or 'the map'}")
    return (np.concatenate([pick, station]),
            np.array([0, pick.size, pick.size + station.size], dtype=np.int64))


def explicit_sequences(grid: GridMap, starts: object, goals: object,
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate ``starts=[(r, c), ...]`` and ``goals=[[(r, c), ...], ...]``.

    Returns ``(starts, cells, offsets)`` as flat ids (int32, int32, int64). Every checkpoint
    must be a passable cell in its agent's start component; starts distinct; at least one
    checkpoint per agent. Checkpoints of different agents may coincide.

    Raises:
        EnvConfigError: naming the agent and checkpoint at fault.
    """
    start_rc = _coords("starts", starts)
    if not isinstance(goals, (list, tuple)) or len(goals) != start_rc.shape[0]:
        raise EnvConfigError(f"expected goals= as one checkpoint list per start "
                             f"({start_rc.shape[0]}), found {_describe(goals)}")
    start_ids = _cell_ids(grid, start_rc, "start")
    order = np.argsort(start_ids, kind="stable")
    dup = np.flatnonzero(np.diff(start_ids[order]) == 0)
    if dup.size:
        a, b = int(order[dup[0]]), int(order[dup[0] + 1])
        raise EnvConfigError(f"expected distinct starts, found agents {a} and {b} both at "
                             f"{tuple(start_rc[a])}")
    labels = grid.components()
    cells: list[np.ndarray] = []
    for i, seq in enumerate(goals):
        rc = _coords(f"goals[{i}]", seq)
        if rc.shape[0] == 0:
            raise EnvConfigError(f"expected at least one checkpoint for agent {i}, found none")
        ids = _cell_ids(grid, rc, f"agent {i}'s checkpoint")
        away = np.flatnonzero(labels[ids] != labels[start_ids[i]])
        if away.size:
            k = int(away[0])
            raise EnvConfigError(f"expected agent {i}'s checkpoint {k} {tuple(rc[k])} to be "
                                 f"reachable from its start {tuple(start_rc[i])}, found no path")
        cells.append(ids)
    lengths = np.array([c.shape[0] for c in cells], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    flat = np.concatenate(cells).astype(np.int32) if cells else np.zeros(0, np.int32)
    return start_ids, flat, offsets


def _describe(value: object) -> str:
    return f"{type(value).__name__} of {len(value)}" if hasattr(value, "__len__") else repr(value)


def _coords(label: str, value: object) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.int64)
    except (TypeError, ValueError):
        raise EnvConfigError(f"expected {label} as (row, col) pairs, found {value!r}") from None
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise EnvConfigError(f"expected {label} as (row, col) pairs, found shape {arr.shape}")
    return arr


def _cell_ids(grid: GridMap, rc: np.ndarray, label: str) -> np.ndarray:
    inside = ((rc[:, 0] >= 0) & (rc[:, 0] < grid.height) & (rc[:, 1] >= 0)
              & (rc[:, 1] < grid.width))
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        raise EnvConfigError(f"expected {label} {tuple(rc[k])} inside the {grid.height}x"
                             f"{grid.width} map, found it outside")
    ids = (rc[:, 0] * grid.width + rc[:, 1]).astype(np.int32)
    blocked = np.flatnonzero(~grid.passable.reshape(-1)[ids])
    if blocked.size:
        k = int(blocked[0])
        raise EnvConfigError(f"expected {label} {tuple(rc[k])} on a free cell, found a "
                             f"blocked one")
    return ids


# -------------------------------------------------------------------------------------------
# counter-based generation (numba): goal k of agent i from (key, i, k, previous goal)
# -------------------------------------------------------------------------------------------
@nb.njit(cache=True, nogil=True, inline="always")
def _mix(z):
    """splitmix64's finaliser (uint64 -> uint64)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@nb.njit(cache=True, nogil=True)
def draw_goal(key, agent, k, previous, pool_cells, pool_offsets):
    """Goal ``k`` of ``agent``: from pool ``k % pools``, uniform, redrawn (up to MAX_DRAWS times)
    while it equals ``previous``."""
    pools = pool_offsets.shape[0] - 1
    p = k % pools
    lo = pool_offsets[p]
    size = np.uint64(pool_offsets[p + 1] - lo)
    base = _mix(np.uint64(key) + _mix(np.uint64(agent) + np.uint64(0x9E3779B97F4A7C15)))
    base = _mix(base ^ (np.uint64(k) * np.uint64(0xD1B54A32D192ED03)))
    cell = pool_cells[lo]
    for attempt in range(MAX_DRAWS):
        h = _mix(base + np.uint64(attempt))
        cell = pool_cells[lo + np.int64(h % size)]
        if cell != previous:
            return cell
    return cell


@nb.njit(cache=True, nogil=True)
def first_goals_kernel(key, starts, pool_cells, pool_offsets, out):
    """Goal 0 of every agent (previous cell: its start)."""
    for i in range(starts.shape[0]):
        out[i] = draw_goal(key, i, 0, starts[i], pool_cells, pool_offsets)


@nb.njit(cache=True, nogil=True)
def fill_generated_kernel(key, first, count, cap, pool_cells, pool_offsets, cells):
    """Agent ``i``'s slice ``cells[i*cap : i*cap+count]``: ``first[i]``, then goals 1..count-1."""
    for i in range(first.shape[0]):
        at = i * cap
        prev = first[i]
        cells[at] = prev
        for k in range(1, count):
            prev = draw_goal(key, i, k, prev, pool_cells, pool_offsets)
            cells[at + k] = prev


@nb.njit(cache=True, nogil=True)
def advance_env(pos, goals, active, cells, start, length, cap, cursor, visits, key,
                pool_cells, pool_offsets, generate):
    """The visiting rule of the module docstring for one env after its moves.

    ``visits[i]`` becomes the number of checkpoints agent ``i`` visited in this step; a
    visited last checkpoint gets a generated successor when ``generate`` (lifelong with a goal
    source), or leaves the cursor at ``length``. Returns bit 1 when some agent's slice is now
    full (the caller grows the capacity before the next step), bit 2 when a goal changed.
    """
    full = False
    changed = False
    for i in range(pos.shape[0]):
        visits[i] = 0
        if not active[i]:
            continue
        p = pos[i]
        c = cursor[i]
        n = length[i]
        if p != goals[i] or c >= n:
            continue
        s = start[i]
        c += 1
        while c < n and cells[s + c] == p:
            c += 1
        if c == n and generate and n < cap[i]:
            cells[s + n] = draw_goal(key, i, n, p, pool_cells, pool_offsets)
            n += 1
            length[i] = n
        visits[i] = c - cursor[i]
        cursor[i] = c
        if c < n:
            goals[i] = cells[s + c]
            changed = True
        if generate and n >= cap[i]:
            full = True
    return (1 if full else 0) | (2 if changed else 0)




@nb.njit(cache=True, nogil=True)
def _extend_kernel(key, cells, offsets, new_offsets, pool_cells, pool_offsets, out):
    """Agent ``i``'s known goals, then generated goals up to ``new_offsets[i + 1]``: goal ``k``
    drawn from goal ``k - 1`` exactly as :func:`advance_env` draws it (the agent stands on
    goal ``k - 1`` when goal ``k`` is drawn)."""
    for i in range(offsets.shape[0] - 1):
        lo = offsets[i]
        n = offsets[i + 1] - lo
        at = new_offsets[i]
        for k in range(n):
            out[at + k] = cells[lo + k]
        prev = cells[lo + n - 1]
        for k in range(n, new_offsets[i + 1] - at):
            prev = draw_goal(key, i, k, prev, pool_cells, pool_offsets)
            out[at + k] = prev


def extend_generated(state: TaskState, count: int, key: int, pool_cells: np.ndarray,
                     pool_offsets: np.ndarray) -> TaskState:
    """``state`` with every agent's sequence extended to at least ``count`` goals from its
    current one, by the draws a lifelong goal source will make (generated goal ``k`` depends
    only on the key, the agent, ``k`` and goal ``k - 1``; module docstring)."""
    if int(count) < 1:
        raise EnvConfigError(f"expected count >= 1, found {count}")
    lengths = np.diff(state.offsets).astype(np.int64)
    wanted = np.maximum(lengths, state.cursor.astype(np.int64) + int(count))
    new_offsets = np.zeros(lengths.shape[0] + 1, dtype=np.int64)
    np.cumsum(wanted, out=new_offsets[1:])
    out = np.empty(int(new_offsets[-1]), dtype=np.int32)
    _extend_kernel(np.uint64(key), state.cells, state.offsets.astype(np.int64), new_offsets,
                   pool_cells, pool_offsets, out)
    return TaskState(out, new_offsets.astype(np.int32), state.cursor.copy(), mode=state.mode,
                     source=state.source)


def generate_tasks(grid: GridMap, num_agents: int, num_checkpoints: int, *,
                   source: str = "random", seed: int | None = None, name: str = ""):
    """A :class:`~mapf_env.maps.taskfile.TaskSet` of generated starts and checkpoints.

    Starts are drawn like the env's (uniform without replacement over the largest component,
    ``numpy.random.default_rng(seed)``), and each agent's ``num_checkpoints`` goals come from
    ``source`` (``"random"`` or ``"warehouse"``) with the rules of the module docstring, so
    ``parallel_env(grid, None, tasks=generate_tasks(..., seed=s))`` replays what
    ``parallel_env(grid, None, num_agents=..., goals=source, num_checkpoints=...)`` draws at
    ``reset(seed=s)``.
    """
    from mapf_env.maps.taskfile import TaskSet

    if source not in ("random", "warehouse"):
        raise EnvConfigError(f"expected source 'random' or 'warehouse', found {source!r}")
    labels = grid.components()
    counts = np.bincount(labels[labels >= 0])
    component = np.flatnonzero(labels == int(np.argmax(counts))).astype(np.int32)
    if not 1 <= int(num_agents) <= component.size:
        raise EnvConfigError(f"expected 1 to {component.size} agents, found {num_agents}")
    if int(num_checkpoints) < 1:
        raise EnvConfigError(f"expected num_checkpoints >= 1, found {num_checkpoints}")
    pools = (random_pools(grid, component) if source == "random"
             else warehouse_pools(grid, component))
    rng = np.random.default_rng(seed)
    starts = rng.choice(component, size=int(num_agents), replace=False).astype(np.int32)
    key = int(rng.integers(0, 2**63, dtype=np.int64))
    first = np.empty(int(num_agents), dtype=np.int32)
    first_goals_kernel(np.uint64(key), starts, pools[0], pools[1], first)
    cap = int(num_checkpoints)
    cells = np.empty(int(num_agents) * cap, dtype=np.int32)
    fill_generated_kernel(np.uint64(key), first, cap, cap, pools[0], pools[1], cells)
    coords = grid.coords(cells).reshape(int(num_agents), cap, 2).astype(np.int64)
    return TaskSet(map_name=(grid.name or "map") + ".map", height=grid.height,
                   width=grid.width, starts=grid.coords(starts).astype(np.int64),
                   sequences=list(coords), name=name or f"{grid.name or 'map'}-{source}")


__all__ = ["GENERATED_CAPACITY", "GOAL_SOURCES", "TASK_MODES", "TaskState", "advance_env",
           "component_of", "draw_goal", "explicit_sequences", "generate_tasks", "random_pools",
           "warehouse_cells",
           "warehouse_pools"]
