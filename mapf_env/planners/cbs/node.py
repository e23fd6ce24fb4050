"""The constraint-tree node and the full state rebuilt from it for expansion.

Memory: a node stores only the paths it replanned (with their low-level lower bounds) and a
parent pointer; :class:`NodeView` rebuilds the full path set by walking to the root.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mapf_env.planners.astar import OccupancyTable
from mapf_env.planners.constraints import Constraint


class CTNode:
    """A constraint-tree node.

    Attributes:
        parent: the parent node (None at the root).
        serial: generation number, unique in one search (ties: newest first).
        constraints: the constraints added at this node (the branch of its parent's split).
        paths: the paths replanned here, by agent; the others come from the ancestors.
        lower: the low-level lower bound on each replanned agent's cost (the path's own cost
            for an optimal low level; smaller for a focal one).
        changed: the agents whose constraints or paths changed here (MDD cache versions).
        g: sum of costs of the node's paths.
        lb: sum of the agents' low-level lower bounds (``g`` for an optimal low level).
        h: admissible heuristic (set when evaluated; path-max from the parent before that).
        f: ``g + h`` for CBS, ``lb + h`` for bounded-suboptimal strategies.
        conflicts: ``(k, 6)`` conflict rows (:func:`~mapf_env.planners.conflicts.all_conflicts`).
        card: cardinality of each conflict row, once classified.
        evaluated: whether the heuristic and classification ran.
        data: room for a search strategy's own keys (EECBS's inadmissible estimates).
    """

    __slots__ = ("parent", "serial", "depth", "constraints", "paths", "lower", "changed", "g",
                 "lb", "h", "f", "conflicts", "evaluated", "card", "data")

    def __init__(self, parent: CTNode | None, serial: int, constraints: tuple[Constraint, ...],
                 paths: dict[int, np.ndarray], changed: tuple[int, ...], g: int,
                 lb: int | None = None) -> None:
        self.parent = parent
        self.serial = serial
        self.depth: int = 0 if parent is None else parent.depth + 1
        self.constraints = constraints
        self.paths = paths
        self.lower: dict[int, int] = {}
        self.changed = changed
        self.g = g
        self.lb = g if lb is None else lb
        self.h = 0
        self.f = g
        self.conflicts: np.ndarray | None = None
        self.evaluated = False
        self.card: np.ndarray | None = None
        self.data: dict = {}

    @property
    def num_conflicts(self) -> int:
        return 0 if self.conflicts is None else int(self.conflicts.shape[0])

    def ancestry(self) -> Iterator[CTNode]:
        """The node, its parent, ..., the root."""
        node: CTNode | None = self
        while node is not None:
            yield node
            node = node.parent


class NodeView:
    """A node's full state, rebuilt for expansion: every path, cost, lower bound and the node
    that last changed each agent (its MDD cache version)."""

    __slots__ = ("node", "paths", "costs", "version", "_table", "_lower", "num_cells")

    def __init__(self, node: CTNode, num_agents: int, num_cells: int) -> None:
        paths: list[np.ndarray | None] = [None] * num_agents
        version: list[CTNode | None] = [None] * num_agents
        for n in node.ancestry():
            for a, p in n.paths.items():
                if paths[a] is None:
                    paths[a] = p
            for a in n.changed:
                if version[a] is None:
                    version[a] = n
        self.node = node
        self.paths: list[np.ndarray] = paths  # type: ignore[assignment]
        self.costs = np.array([len(p) - 1 for p in self.paths], dtype=np.int64)
        self.version: list[CTNode] = version  # type: ignore[assignment]
        self.num_cells = num_cells
        self._table: OccupancyTable | None = None
        self._lower: np.ndarray | None = None

    @property
    def table(self) -> OccupancyTable:
        """The occupancy table of all paths, built on first use: a node whose bound rises
        when it is evaluated goes back to the open list without needing it."""
        if self._table is None:
            self._table = OccupancyTable.from_paths(self.paths, self.num_cells)
        return self._table

    @property
    def lower(self) -> np.ndarray:
        """Each agent's low-level lower bound (its path cost where no node recorded one)."""
        if self._lower is None:
            lower = np.full(len(self.paths), -1, dtype=np.int64)
            for n in self.node.ancestry():
                for a, lb in n.lower.items():
                    if lower[a] < 0:
                        lower[a] = lb
            self._lower = np.where(lower < 0, self.costs, lower)
        return self._lower


def agents_at(table: OccupancyTable, cell: int) -> set[int]:
    """Every agent whose path occupies ``cell`` at some time (goal stays included)."""
    agents = set(table.data[table.start[cell]: table.start[cell + 1], 1].tolist())
    if table.goal_agent[cell] >= 0:
        agents.add(int(table.goal_agent[cell]))
    return agents
