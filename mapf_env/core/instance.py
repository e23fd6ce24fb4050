"""A one-shot MAPF instance: a grid, one start and one goal cell per agent.

This is all a planner ever receives. Agents are numbered ``0 .. num_agents - 1``; starts and goals
are flat cell ids (int32). Validation: every cell in bounds and passable, starts pairwise distinct,
goals pairwise distinct, and every goal reachable from its start. An agent may start on its goal,
and one agent's start may be another agent's goal.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mapf_env.core.distance import DistanceRows
from mapf_env.core.grid import GridMap
from mapf_env.errors import InstanceError


@dataclass(frozen=True, eq=False)
class Instance:
    """A validated MAPF instance (immutable).

    Args:
        grid: the map.
        starts: flat start cell per agent.
        goals: flat goal cell per agent.
        name: optional label (scenario and selection), used in records.
    """

    grid: GridMap
    starts: np.ndarray
    goals: np.ndarray
    name: str = ""
    _heuristics: list = field(default_factory=list, repr=False, compare=False)
    _rows: list = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        starts = _as_cells(self.starts, "starts")
        goals = _as_cells(self.goals, "goals")
        if starts.shape != goals.shape:
            raise InstanceError(
                f"expected as many goals as starts, found {starts.shape[0]} starts and "
                f"{goals.shape[0]} goals"
            )
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "goals", goals)
        self._validate()

    # -- validation ----------------------------------------------------------------------------
    def _validate(self) -> None:
        grid = self.grid
        for label, cells in (("start", self.starts), ("goal", self.goals)):
            bad = np.flatnonzero((cells < 0) | (cells >= grid.num_cells))
            if bad.size:
                k = int(bad[0])
                raise InstanceError(
                    f"expected agent {k}'s {label} inside the {grid.height}x{grid.width} map, "
                    f"found cell id {int(cells[k])}"
                )
            blocked = np.flatnonzero(~grid.passable.reshape(-1)[cells])
            if blocked.size:
                k = int(blocked[0])
                raise InstanceError(
                    f"expected agent {k}'s {label} on a passable cell, found blocked cell "
                    f"{grid.coord(int(cells[k]))} (row, col)"
                )
            _check_distinct(cells, label)
        # reachability by connected components: no distance table is built here (4,000 agents
        # on a 55,760-cell map would take 892 MB and seconds before any planner runs)
        labels = grid.components()
        unreachable = np.flatnonzero(labels[self.starts] != labels[self.goals])
        if unreachable.size:
            k = int(unreachable[0])
            raise InstanceError(
                f"expected agent {k}'s goal {grid.coord(int(self.goals[k]))} to be reachable "
                f"from its start {grid.coord(int(self.starts[k]))}, found no path"
            )

    @classmethod
    def trusted(cls, grid: GridMap, starts: np.ndarray, goals: np.ndarray,
                name: str = "") -> Instance:
        """An instance built without validation, for callers that keep its invariants
        themselves.

        The env uses it for :meth:`~mapf_env.envs.MAPFParallelEnv.instance` every step: its
        agents always stand on distinct passable cells (the step rule), goals were validated
        at reset, and a goal reachable from an agent's start stays reachable from wherever the
        agent moves (moves are reversible). Anything else should call ``Instance(...)``.
        """
        obj = object.__new__(cls)
        for attr, cells in (("starts", starts), ("goals", goals)):
            arr = np.array(cells, dtype=np.int32)
            arr.setflags(write=False)
            object.__setattr__(obj, attr, arr)
        object.__setattr__(obj, "grid", grid)
        object.__setattr__(obj, "name", name)
        object.__setattr__(obj, "_heuristics", [])
        object.__setattr__(obj, "_rows", [])
        return obj

    # -- accessors ------------------------------------------------------------------------------
    @property
    def num_agents(self) -> int:
        return int(self.starts.shape[0])

    def heuristics(self) -> np.ndarray:
        """``(num_agents, cells)`` int32: BFS distance to each agent's goal (read-only, cached;
        ``UNREACHABLE`` for blocked and unreachable cells)."""
        if not self._heuristics:
            rows = self._rows[0] if self._rows else None  # converting beats a second BFS
            self._heuristics.append(_goal_matrix(self.grid, self.goals, rows))
        return self._heuristics[0]

    def goal_distances(self) -> DistanceRows:
        """The same distances as :meth:`heuristics` in the compact store
        (:class:`~mapf_env.core.distance.DistanceRows`: uint16 rows on grids of at most 65,535
        cells, sentinel ``.unreachable``), for planners that scale to thousands of agents (PIBT,
        LaCAM). Cached like :meth:`heuristics`; its table is read-only (never ``assign`` it)."""
        if not self._rows:
            self._rows.append(_goal_rows(self.grid, self.goals))
        return self._rows[0]

    def shortest_path_lengths(self) -> np.ndarray:
        """Single-agent 4-connected shortest path length per agent (a lower bound on its cost).

        Read from whichever distance store the instance already holds (the compact one when
        neither is built yet)."""
        idx = np.arange(self.num_agents)
        if self._heuristics:
            return self._heuristics[0][idx, self.starts].copy()
        return self.goal_distances().lookup(idx, self.starts).astype(np.int32)

    def subset(self, agents: np.ndarray | list[int]) -> Instance:
        """The instance restricted to the given agents (in the given order)."""
        idx = np.asarray(agents, dtype=np.int64)
        return Instance(self.grid, self.starts[idx], self.goals[idx], name=self.name)

    def start_coords(self) -> np.ndarray:
        return self.grid.coords(self.starts)

    def goal_coords(self) -> np.ndarray:
        return self.grid.coords(self.goals)

    def __repr__(self) -> str:
        return f"Instance(name={self.name!r}, grid={self.grid.name!r}, num_agents={self.num_agents})"

    def __getstate__(self) -> dict:
        return {"grid": self.grid, "starts": self.starts, "goals": self.goals, "name": self.name}

    def __setstate__(self, state: dict) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "_heuristics", [])
        object.__setattr__(self, "_rows", [])


# Instances built step after step from an env's state (one per planner call) share their goals;
# a small LRU of read-only goal-distance matrices spares each a fresh (agents x cells) copy.
_MATRIX_CACHE: OrderedDict[tuple[str, int, bytes], tuple[GridMap, Any]] = OrderedDict()
_MATRIX_CACHE_ENTRIES = 8
_MATRIX_CACHE_BYTES = 64 * 2**20
_MATRIX_LOCK = threading.Lock()


def _cached(kind: str, grid: GridMap, goals: np.ndarray, build: Callable[[], Any]) -> Any:
    """LRU of read-only goal-distance stores, keyed by the grid's identity (hashing a GridMap
    hashes its whole terrain) and the goals; the entry keeps the grid alive, so an id is never
    reused while its entry exists. The newest entry is kept even when it exceeds the byte
    budget (the caller holds it anyway)."""
    key = (kind, id(grid), goals.tobytes())
    with _MATRIX_LOCK:
        entry = _MATRIX_CACHE.get(key)
        if entry is not None and entry[0] is grid:
            _MATRIX_CACHE.move_to_end(key)
            return entry[1]
    table = build()
    with _MATRIX_LOCK:
        _MATRIX_CACHE[key] = (grid, table)
        while len(_MATRIX_CACHE) > _MATRIX_CACHE_ENTRIES or (
                len(_MATRIX_CACHE) > 1
                and sum(t.nbytes for _, t in _MATRIX_CACHE.values()) > _MATRIX_CACHE_BYTES):
            _MATRIX_CACHE.popitem(last=False)
    return table


def _goal_matrix(grid: GridMap, goals: np.ndarray, rows: DistanceRows | None = None,
                 ) -> np.ndarray:
    """Read-only ``(agents, cells)`` int32 BFS distances to ``goals`` on ``grid`` (LRU-cached;
    converted from ``rows``, the same distances in the compact store, when given)."""
    def build() -> np.ndarray:
        table = grid.distance_matrix(goals) if rows is None else rows.as_int32()
        table.setflags(write=False)
        return table
    return _cached("int32", grid, goals, build)


def _goal_rows(grid: GridMap, goals: np.ndarray) -> DistanceRows:
    """Read-only compact :class:`DistanceRows` to ``goals`` on ``grid`` (LRU-cached)."""
    def build() -> DistanceRows:
        rows = grid.distance_rows(goals)
        rows.table.setflags(write=False)
        return rows
    return _cached("rows", grid, goals, build)


def _as_cells(values: np.ndarray, label: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise InstanceError(f"expected {label} as a 1-D array of integer cell ids, found {arr.dtype} {arr.shape}")
    out = arr.astype(np.int32, copy=True)
    out.setflags(write=False)
    return out


def _check_distinct(cells: np.ndarray, label: str) -> None:
    order = np.argsort(cells, kind="stable")
    sorted_cells = cells[order]
    dup = np.flatnonzero(sorted_cells[1:] == sorted_cells[:-1])
    if dup.size:
        a, b = int(order[dup[0]]), int(order[dup[0] + 1])
        raise InstanceError(
            f"expected distinct {label}s, found agents {a} and {b} both at cell id {int(cells[a])}"
        )
