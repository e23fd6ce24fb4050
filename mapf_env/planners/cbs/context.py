"""The search context every CBS part receives: the instance, the options, the low level, the
constraint rows and MDDs of a node's agents, the deadline and the counters.

Heuristics and conflict reasoners see only this object and the node they work on (never the
search strategy), so a second strategy (EECBS) reuses them unchanged.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.astar import OccupancyTable, SpaceTimeAStar
from mapf_env.planners.base import Deadline, PlannerStats
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.constraints import (
    CARDINAL,
    CONFLICT_EDGE,
    CONFLICT_TARGET,
    NON_CARDINAL,
    SEMI_CARDINAL,
    Constraint,
    agent_constraint_rows,
)
from mapf_env.planners.mdd import MDD, build_mdd

#: The conflict-reasoning techniques, by name (``CBS(reasoning=...)``).
REASONING = ("target", "corridor", "corridor_target", "rectangle")
#: The admissible high-level heuristics, by name (``CBS(heuristic=...)``).
HEURISTICS = ("none", "cg", "dg", "wdg")


class SearchTimeout(Exception):
    """Raised inside a search when the deadline passes."""


class SearchNodeLimit(Exception):
    """Raised inside a search when a low-level search exceeds its node pool limit."""


def parse_reasoning(value: object) -> tuple[str, ...]:
    """``reasoning`` as a tuple of names in :data:`REASONING` order.

    Accepts a sequence of names, or one string with names joined by ``+`` or ``,``
    (``"target+corridor"``), ``"all"`` or ``"none"`` (also ``""``).
    """
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "all":
            return REASONING
        names = [] if text in ("", "none") else text.replace(",", "+").split("+")
    elif value is None:
        names = []
    else:
        try:
            names = [str(v) for v in value]  # type: ignore[attr-defined]
        except TypeError:
            raise PlannerError(f"expected reasoning as names from {REASONING}, "
                               f"'all' or 'none', found {value!r}") from None
    names = [n.strip().lower().replace("-", "_") for n in names if n.strip()]
    unknown = [n for n in names if n not in REASONING]
    if unknown:
        raise PlannerError(f"expected reasoning names from {REASONING}, found {unknown[0]!r}")
    return tuple(n for n in REASONING if n in names)


@dataclass(frozen=True)
class SearchOptions:
    """The options of one CBS search (see :class:`~mapf_env.planners.cbs.CBS`)."""

    heuristic: str = "dg"
    prioritize_conflicts: bool = True
    bypass: bool = True
    reasoning: tuple[str, ...] = REASONING
    disjoint_splitting: bool = True
    max_nodes: int = 1_000_000
    wdg_nodes: int = 64
    feasibility_states: int = 1 << 20


class SearchContext:
    """What the parts of one search share.

    ``base_rows`` (one ``(k, 5)`` array per agent) are constraints every node starts from: the
    two-agent searches of the WDG heuristic inherit the main search's constraints this way.
    ``counts`` are the technique counters reported in ``stats.extra``; ``phase`` the seconds
    spent per phase (``stats.phase_s``).
    """

    def __init__(self, instance: Instance, options: SearchOptions, deadline: Deadline,
                 stats: PlannerStats, base_rows: list[np.ndarray] | None = None) -> None:
        self.instance = instance
        self.options = options
        self.deadline = deadline
        self.stats = stats
        self.base_rows = base_rows
        self.num_agents = instance.num_agents
        self.num_cells = instance.grid.num_cells
        self.ll = SpaceTimeAStar(instance)
        self.mdds: dict[tuple[int, int], MDD] = {}
        self.serial = 0
        self.phase = {"root": 0.0, "low_level": 0.0, "conflicts": 0.0, "classify": 0.0,
                      "heuristic": 0.0, "reasoning": 0.0}
        self.counts: dict[str, int] = {
            "bypass": 0, "cardinal": 0, "semi_cardinal": 0, "non_cardinal": 0, "target": 0,
            "corridor": 0, "corridor_target": 0, "rectangle": 0, "reinserted": 0}
        #: the low-level planner: ``(agent, rows, table, lower) -> (path, lower bound) | None``,
        #: where ``lower`` is a lower bound on the agent's cost known already (the parent's)
        self.low_level: Callable[[int, np.ndarray, OccupancyTable, int],
                                 tuple[np.ndarray, int] | None] = self.plan_optimal

    def next_serial(self) -> int:
        self.serial += 1
        return self.serial - 1

    def count(self, key: str, by: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + by

    def view(self, node: CTNode) -> NodeView:
        return NodeView(node, self.num_agents, self.num_cells)

    # -- low level ----------------------------------------------------------------------------
    def plan_optimal(self, agent: int, rows: np.ndarray, table: OccupancyTable,
                     lower: int = 0) -> tuple[np.ndarray, int] | None:
        """A shortest path under ``rows`` (ties towards fewer collisions with ``table``) and
        its cost as the lower bound; None if there is none (``lower`` is not needed). Raises
        :class:`SearchTimeout` or :class:`SearchNodeLimit`."""
        t0 = time.perf_counter()
        result = self.ll.plan(agent, rows, table, self.deadline)
        self.phase["low_level"] += time.perf_counter() - t0
        self.record_low_level(result.generated, result.expanded, result.status)
        if result.path is None:
            return None
        return result.path, len(result.path) - 1

    def record_low_level(self, generated: int, expanded: int, status: str) -> None:
        stats = self.stats
        stats.ll_calls += 1
        stats.ll_generated += generated
        stats.ll_expanded += expanded
        if status == "timeout":
            raise SearchTimeout
        if status == "node_limit":
            raise SearchNodeLimit

    # -- constraints and MDDs -----------------------------------------------------------------
    def agent_rows(self, node: CTNode, agent: int) -> np.ndarray:
        """The constraint rows of ``agent`` at ``node`` (its own and those derived from others')."""
        collected: list[Constraint] = []
        for n in node.ancestry():
            collected.extend(n.constraints)
        rows = agent_constraint_rows(collected, agent)
        if self.base_rows is not None and len(self.base_rows[agent]):
            rows = np.concatenate([self.base_rows[agent], rows]) if len(rows) else self.base_rows[agent]
        return rows

    def mdd(self, view: NodeView, agent: int) -> MDD:
        """The agent's MDD at the view's node (cached per agent and constraint version)."""
        version = view.version[agent]
        key = (agent, version.serial)
        found = self.mdds.get(key)
        if found is None:
            if len(self.mdds) > 200_000:
                self.mdds.clear()
            rows = self.agent_rows(version, agent)
            found = build_mdd(self.instance.grid.neighbors, self.ll.heuristics[agent],
                              int(self.instance.starts[agent]), int(self.instance.goals[agent]),
                              int(view.costs[agent]), rows)
            if found.empty:
                raise PlannerError(f"internal: empty MDD for agent {agent} at its own path cost")
            self.mdds[key] = found
        return found

    def classify(self, view: NodeView, conflicts: np.ndarray) -> np.ndarray:
        """Cardinality of every conflict row (CARDINAL, SEMI_CARDINAL or NON_CARDINAL)."""
        out = np.empty(conflicts.shape[0], dtype=np.int8)
        for i, (kind, a1, a2, loc1, loc2, t) in enumerate(conflicts.tolist()):
            m2 = self.mdd(view, a2)
            if kind == CONFLICT_TARGET:
                c1 = True  # a1 has finished by t: finishing after t costs it more
                c2 = m2.only(t) == loc1
            elif kind == CONFLICT_EDGE:
                m1 = self.mdd(view, a1)
                c1 = m1.only(t - 1) == loc1 and m1.only(t) == loc2
                c2 = m2.only(t - 1) == loc2 and m2.only(t) == loc1
            else:
                m1 = self.mdd(view, a1)
                c1 = m1.only(t) == loc1
                c2 = m2.only(t) == loc1
            out[i] = CARDINAL if (c1 and c2) else SEMI_CARDINAL if (c1 or c2) else NON_CARDINAL
        return out
