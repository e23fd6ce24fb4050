"""Conflict-based search (Sharon et al. 2015) with the ICBS improvements, optimal for sum of costs.

The high level is a best-first search over a constraint tree (CT). A CT node holds constraints
and one path per agent; its cost is the sum of the paths' costs (package definition: an agent's
cost is the time it reaches its goal for the last time). A node without conflicts is a solution;
otherwise one conflict is split into two children, each adding constraints and replanning the
affected agents with space-time A* (:mod:`mapf_env.planners.astar`).

Improvements (Boyarski et al. 2015, "ICBS"; Li et al. 2019/2021, "CBSH2-RTC"), each an option:

* conflict prioritisation (``prioritize_conflicts``): conflicts are classified with MDDs
  (:mod:`mapf_env.planners.mdd`) and split cardinal first, then semi-cardinal, then non-cardinal;
* bypassing (``bypass``): a child with the parent's cost and fewer conflicts gives its path to the
  parent instead of being added to the tree;
* low-level tie-breaking by a conflict-avoidance table of the other agents' paths (always on);
* admissible high-level heuristics (``heuristic="cg" | "dg" | "wdg"``,
  :mod:`mapf_env.planners.cbs_heuristics`), evaluated lazily when a node is first popped;
* symmetry reasoning (``target_reasoning``, ``corridor_reasoning``,
  ``corridor_target_reasoning``, ``rectangle_reasoning``; :mod:`mapf_env.planners.cbs_reasoning`,
  :mod:`mapf_env.planners.cbs_corridor`) and ``disjoint_splitting``: they only change the
  constraints of a conflict's two branches.

The default configuration (the fastest measured one) is the DG heuristic with all four
symmetry-reasoning techniques and disjoint splitting; ``heuristic="none"`` with reasoning and
disjoint splitting switched off is ICBS.

Memory: a CT node stores only the paths it replanned and a parent pointer; a node's full path set
is rebuilt by walking to the root when it is expanded.

Termination: CBS explores the CT until a conflict-free node is popped. On an unsolvable instance
this never happens, so before searching, instances small enough are checked exactly for
solvability (:func:`~mapf_env.planners.feasibility.joint_solvable`, ``feasibility_states``);
larger unsolvable instances end at the time limit (``"timeout"``) or at ``max_nodes``
(``"node_limit"``). ``"infeasible"`` is returned only when unsolvability is proven: by that check,
or when the CT runs out of nodes (possible with range constraints).

Determinism: no step of the search is random; ``seed`` is accepted for the planner protocol and
ignored. Ties are broken by node generation order (the newest node first).
"""

from __future__ import annotations

import heapq
import time
from typing import Any

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.astar import OccupancyTable, SpaceTimeAStar
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult
from mapf_env.planners.conflicts import all_conflicts, detect_conflicts
from mapf_env.planners.constraints import (
    CARDINAL,
    CONFLICT_EDGE,
    CONFLICT_TARGET,
    GLOBAL_KINDS,
    NON_CARDINAL,
    SEMI_CARDINAL,
    UNKNOWN,
    Conflict,
    Constraint,
    agent_constraint_rows,
    path_violates,
    standard_split,
)
from mapf_env.planners.feasibility import joint_solvable
from mapf_env.planners.mdd import MDD, build_mdd

HEURISTICS = ("none", "cg", "dg", "wdg")

#: Conflicts of the most urgent class offered to the symmetry reasoning per expansion.
REASONING_TRIES = 4


class _Timeout(Exception):
    """Raised inside the search when the deadline passes."""


class _NodeLimit(Exception):
    """Raised inside the search when a low-level search exceeds its node pool limit."""


class _Node:
    """A constraint-tree node (paths: only those replanned here; the rest come from ancestors)."""

    __slots__ = ("parent", "serial", "depth", "constraints", "paths", "changed", "g", "h", "f",
                 "conflicts", "evaluated", "card")

    def __init__(self, parent: _Node | None, serial: int, constraints: tuple[Constraint, ...],
                 paths: dict[int, np.ndarray], changed: tuple[int, ...], g: int) -> None:
        self.parent = parent
        self.serial = serial
        self.depth = 0 if parent is None else parent.depth + 1
        self.constraints = constraints
        self.paths = paths
        self.changed = changed
        self.g = g
        self.h = 0
        self.f = g
        self.conflicts: np.ndarray | None = None
        self.evaluated = False
        self.card: np.ndarray | None = None

    @property
    def num_conflicts(self) -> int:
        return 0 if self.conflicts is None else int(self.conflicts.shape[0])

    def ancestry(self):
        node = self
        while node is not None:
            yield node
            node = node.parent


class _View:
    """A node's full state, rebuilt for expansion: every path, cost and MDD version node."""

    __slots__ = ("node", "paths", "costs", "version", "_table", "num_cells")

    def __init__(self, node: _Node, num_agents: int, num_cells: int) -> None:
        paths: list[np.ndarray | None] = [None] * num_agents
        version: list[_Node | None] = [None] * num_agents
        for n in node.ancestry():
            for a, p in n.paths.items():
                if paths[a] is None:
                    paths[a] = p
            for a in n.changed:
                if version[a] is None:
                    version[a] = n
        self.node = node
        self.paths: list[np.ndarray] = paths  # type: ignore[assignment]
        self.costs = np.array([len(p) - 1 for p in paths], dtype=np.int64)
        self.version: list[_Node] = version  # type: ignore[assignment]
        self.num_cells = num_cells
        self._table: OccupancyTable | None = None

    @property
    def table(self) -> OccupancyTable:
        """The occupancy table of all paths, built on first use: a node whose bound rises
        when it is evaluated goes back to the open list without needing it."""
        if self._table is None:
            self._table = OccupancyTable.from_paths(self.paths, self.num_cells)
        return self._table


def _agents_at(table: OccupancyTable, cell: int) -> set[int]:
    """Every agent whose path occupies ``cell`` at some time (goal stays included)."""
    agents = set(table.data[table.start[cell]: table.start[cell + 1], 1].tolist())
    if table.goal_agent[cell] >= 0:
        agents.add(int(table.goal_agent[cell]))
    return agents


class CBS:
    """Optimal conflict-based search for sum of costs.

    The defaults are the fastest configuration measured on the warehouse benchmark (DG heuristic,
    target, corridor, corridor-target and rectangle reasoning, disjoint splitting; see
    ``docs/planners.md``).
    ``CBS(heuristic="none", symmetry=False, disjoint_splitting=False)`` is ICBS (prioritised
    conflicts and bypassing); with ``prioritize_conflicts=False, bypass=False`` too, plain CBS.

    Args:
        heuristic: high-level heuristic: ``"none"``, ``"cg"`` (cardinal conflict graph),
            ``"dg"`` (pairwise dependency graph) or ``"wdg"`` (weighted dependency graph).
        prioritize_conflicts: split cardinal conflicts first (MDD classification, ICBS).
        bypass: adopt a child's equal-cost path with fewer conflicts (ICBS).
        target_reasoning: split target conflicts by the agent's path length (CBSH2-RTC).
        corridor_reasoning: split head-on conflicts in a corridor by range constraints at its
            ends (:mod:`mapf_env.planners.cbs_corridor`).
        corridor_target_reasoning: split an agent passing another one's goal inside a corridor
            by a length constraint at the first time the passing is possible.
        rectangle_reasoning: split rectangle conflicts by barrier constraints.
        generalised_rectangles: with ``rectangle_reasoning``, also try rectangle corners where
            the agent's MDD is wider than one cell (the ends of the path's straight run through
            the conflict), when the singleton corners give no rectangle; off by default (it
            finds almost no extra rectangles on the warehouse benchmark, ``docs/planners.md``).
        disjoint_splitting: split with a positive and a negative constraint of one agent.
        symmetry: shorthand that sets the four reasoning options together.
        max_nodes: limit on generated CT nodes (status ``"node_limit"`` when reached).
        wdg_nodes: CT node budget of each two-agent search of the ``wdg`` heuristic.
        feasibility_states: largest joint configuration count of the exact solvability check
            (0 disables it).
    """

    name = "cbs"

    def __init__(self, *, heuristic: str = "dg", prioritize_conflicts: bool = True,
                 bypass: bool = True, target_reasoning: bool = True,
                 corridor_reasoning: bool = True, corridor_target_reasoning: bool = True,
                 rectangle_reasoning: bool = True, generalised_rectangles: bool = False,
                 disjoint_splitting: bool = True, symmetry: bool | None = None,
                 max_nodes: int = 1_000_000, wdg_nodes: int = 64,
                 feasibility_states: int = 1 << 20) -> None:
        heuristic = str(heuristic).lower()
        if heuristic not in HEURISTICS:
            raise PlannerError(f"expected heuristic in {HEURISTICS}, found {heuristic!r}")
        if int(max_nodes) < 1:
            raise PlannerError(f"expected max_nodes >= 1, found {max_nodes}")
        if symmetry is not None:
            target_reasoning = corridor_reasoning = rectangle_reasoning = bool(symmetry)
            corridor_target_reasoning = bool(symmetry)
        self.heuristic = heuristic
        self.prioritize_conflicts = bool(prioritize_conflicts)
        self.bypass = bool(bypass)
        self.target_reasoning = bool(target_reasoning)
        self.corridor_reasoning = bool(corridor_reasoning)
        self.corridor_target_reasoning = bool(corridor_target_reasoning)
        self.rectangle_reasoning = bool(rectangle_reasoning)
        self.generalised_rectangles = bool(generalised_rectangles)
        self.disjoint_splitting = bool(disjoint_splitting)
        self.max_nodes = int(max_nodes)
        self.wdg_nodes = int(wdg_nodes)
        self.feasibility_states = int(feasibility_states)

    def options(self) -> dict[str, Any]:
        """The configuration as keyword arguments."""
        return {
            "heuristic": self.heuristic,
            "prioritize_conflicts": self.prioritize_conflicts,
            "bypass": self.bypass,
            "target_reasoning": self.target_reasoning,
            "corridor_reasoning": self.corridor_reasoning,
            "corridor_target_reasoning": self.corridor_target_reasoning,
            "rectangle_reasoning": self.rectangle_reasoning,
            "generalised_rectangles": self.generalised_rectangles,
            "disjoint_splitting": self.disjoint_splitting,
            "max_nodes": self.max_nodes,
            "wdg_nodes": self.wdg_nodes,
            "feasibility_states": self.feasibility_states,
        }

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options().items())
        return f"CBS({opts})"

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Solve ``instance`` optimally within ``time_limit`` seconds (``seed`` is unused)."""
        del seed
        deadline = Deadline(time_limit)
        stats = PlannerStats(algorithm=self.name)
        search = _Search(self, instance, deadline, stats)
        status, paths = search.run()
        stats.runtime_s = deadline.elapsed()
        if status == "solved":
            costs = [len(p) - 1 for p in paths]
            stats.sum_of_costs = int(sum(costs))
            stats.makespan = int(max(costs, default=0))
        return PlanResult(status, paths if status == "solved" else [], stats)


class _Search:
    """The state of one CBS call.

    ``base_rows`` (one ``(k, 5)`` array per agent) are constraints every node starts from: the
    two-agent searches of the WDG heuristic inherit the main search's constraints this way, and
    pass the main search's paths as ``root_paths`` (shortest paths under ``base_rows``, so the
    root needs no search).
    """

    def __init__(self, cbs: CBS, instance: Instance, deadline: Deadline, stats: PlannerStats,
                 base_rows: list[np.ndarray] | None = None,
                 root_paths: list[np.ndarray] | None = None) -> None:
        self.cbs = cbs
        self.instance = instance
        self.deadline = deadline
        self.stats = stats
        self.base_rows = base_rows
        self.root_paths = root_paths
        self.num_agents = instance.num_agents
        self.num_cells = instance.grid.num_cells
        self.ll = SpaceTimeAStar(instance)
        self.mdds: dict[tuple[int, int], MDD] = {}
        self.open: list[tuple[int, int, int, int, _Node]] = []
        self.serial = 0
        self.phase = {"root": 0.0, "low_level": 0.0, "conflicts": 0.0, "classify": 0.0,
                      "heuristic": 0.0, "reasoning": 0.0}
        self.counts = {"bypass": 0, "cardinal": 0, "semi_cardinal": 0, "non_cardinal": 0,
                       "target": 0, "corridor": 0, "corridor_target": 0, "rectangle": 0, "reinserted": 0}
        self.heuristic = None
        if cbs.heuristic != "none":
            from mapf_env.planners.cbs_heuristics import make_heuristic

            self.heuristic = make_heuristic(cbs.heuristic, self)
        self.reasoner = None
        if (cbs.target_reasoning or cbs.corridor_reasoning or cbs.corridor_target_reasoning
                or cbs.rectangle_reasoning):
            from mapf_env.planners.cbs_reasoning import SymmetryReasoner

            self.reasoner = SymmetryReasoner(self)

    # -- main loop --------------------------------------------------------------------------
    def run(self) -> tuple[str, list[np.ndarray]]:
        stats = self.stats
        try:
            if (self.cbs.feasibility_states > 0
                    and joint_solvable(self.instance, self.cbs.feasibility_states) is False):
                return "infeasible", []
            root = self._root()
            if root is None:
                return "infeasible", []
            self._push(root)
            while self.open:
                if self.deadline.expired():
                    return "timeout", []
                node = heapq.heappop(self.open)[-1]
                stats.lower_bound = max(stats.lower_bound, node.f)
                if node.num_conflicts == 0:
                    view = _View(node, self.num_agents, self.num_cells)
                    return "solved", view.paths
                if stats.hl_generated >= self.cbs.max_nodes:
                    return "node_limit", []
                view = _View(node, self.num_agents, self.num_cells)
                if not node.evaluated:
                    self._evaluate(node, view)
                    if self.open and self._key(node) > self.open[0][:4]:
                        self.counts["reinserted"] += 1
                        self._push(node)
                        continue
                self._expand(node, view)
            return "infeasible", []
        except _Timeout:
            return "timeout", []
        except _NodeLimit:
            return "node_limit", []
        finally:
            stats.phase_s = dict(self.phase)
            stats.extra.update(self.counts)
            stats.extra["options"] = self.cbs.options()

    @staticmethod
    def _key(node: _Node) -> tuple[int, int, int, int]:
        # CBSH2-RTC's order: lower f, then fewer conflicts, then lower h; then the newest node:
        # depth first on the plateaus of equal f (measured: slightly fewer CT nodes at N = 120,
        # 150 than oldest first)
        return (node.f, node.num_conflicts, node.h, -node.serial)

    def _push(self, node: _Node) -> None:
        heapq.heappush(self.open, (*self._key(node), node))

    # -- root -------------------------------------------------------------------------------
    def _root(self) -> _Node | None:
        t0 = time.perf_counter()
        ll0 = self.phase["low_level"]
        paths: list[np.ndarray | None] = [None] * self.num_agents
        for a in range(self.num_agents):
            if self.root_paths is not None:  # given: shortest paths under base_rows
                paths[a] = self.root_paths[a]
                continue
            rows = self.base_rows[a] if self.base_rows is not None else np.zeros((0, 5), np.int64)
            table = OccupancyTable.from_paths(paths, self.num_cells)
            path = self._plan(a, rows, table)
            if path is None:
                return None
            paths[a] = path
        g = int(sum(len(p) - 1 for p in paths))
        root = _Node(None, self._next_serial(), (), dict(enumerate(paths)),
                     tuple(range(self.num_agents)), g)
        self.phase["root"] += time.perf_counter() - t0 - (self.phase["low_level"] - ll0)
        t1 = time.perf_counter()
        root.conflicts = all_conflicts(paths, self.num_cells)  # type: ignore[arg-type]
        self.phase["conflicts"] += time.perf_counter() - t1
        self.stats.hl_generated += 1
        self.stats.extra["root_soc"] = g
        return root

    def _next_serial(self) -> int:
        self.serial += 1
        return self.serial - 1

    def _plan(self, agent: int, rows: np.ndarray, table: OccupancyTable) -> np.ndarray | None:
        t0 = time.perf_counter()
        result = self.ll.plan(agent, rows, table, self.deadline)
        self.phase["low_level"] += time.perf_counter() - t0
        stats = self.stats
        stats.ll_calls += 1
        stats.ll_generated += result.generated
        stats.ll_expanded += result.expanded
        if result.status == "timeout":
            raise _Timeout
        if result.status == "node_limit":
            raise _NodeLimit
        return result.path

    def agent_rows(self, node: _Node, agent: int) -> np.ndarray:
        """The constraint rows of ``agent`` at ``node`` (its own and those derived from others')."""
        collected: list[Constraint] = []
        for n in node.ancestry():
            collected.extend(n.constraints)
        rows = agent_constraint_rows(collected, agent)
        if self.base_rows is not None and len(self.base_rows[agent]):
            rows = np.concatenate([self.base_rows[agent], rows]) if len(rows) else self.base_rows[agent]
        return rows

    def mdd(self, view: _View, agent: int) -> MDD:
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

    # -- evaluation: classification and heuristic -------------------------------------------
    def _evaluate(self, node: _Node, view: _View) -> None:
        if self.cbs.prioritize_conflicts or self.heuristic is not None:
            t0 = time.perf_counter()
            node.card = self.classify(view, node.conflicts)
            self.phase["classify"] += time.perf_counter() - t0
        if self.heuristic is not None:
            t0 = time.perf_counter()
            h = self.heuristic(node, view)
            self.phase["heuristic"] += time.perf_counter() - t0
            node.h = max(node.h, int(h))
            node.f = node.g + node.h
            if node.parent is None:
                self.stats.extra["root_h"] = node.h
        node.evaluated = True

    def classify(self, view: _View, conflicts: np.ndarray) -> np.ndarray:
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

    # -- expansion --------------------------------------------------------------------------
    def _choose(self, node: _Node, view: _View) -> Conflict:
        conflicts = node.conflicts
        card = node.card if node.card is not None else np.full(len(conflicts), UNKNOWN, np.int8)
        kind_rank = np.where(conflicts[:, 0] == CONFLICT_TARGET, 1, 2)
        lo = np.minimum(conflicts[:, 1], conflicts[:, 2])
        hi = np.maximum(conflicts[:, 1], conflicts[:, 2])
        order = np.lexsort((hi, lo, conflicts[:, 5], kind_rank, card))
        best = int(order[0])
        cardinality = int(card[best])
        self.counts[("cardinal", "semi_cardinal", "non_cardinal", "non_cardinal")[cardinality]] += 1
        if self.reasoner is not None:
            # the first conflicts of the most urgent class that a reasoning technique splits
            t0 = time.perf_counter()
            try:
                for idx in order[:REASONING_TRIES].tolist():
                    if card[idx] != cardinality:
                        break
                    kind, a1, a2, loc1, loc2, t = (int(x) for x in conflicts[idx])
                    conflict = self.reasoner.resolve(view, node, kind, a1, a2, loc1, loc2, t,
                                                     cardinality)
                    if conflict is not None:
                        return conflict
            finally:
                self.phase["reasoning"] += time.perf_counter() - t0
        kind, a1, a2, loc1, loc2, t = (int(x) for x in conflicts[best])
        b1, b2 = standard_split(kind, a1, a2, loc1, loc2, t)
        if self.cbs.disjoint_splitting:
            b1, b2 = self._disjoint(view, kind, a1, a2, loc1, loc2, t, cardinality, b1, b2)
        return Conflict(kind, a1, a2, loc1, loc2, t, cardinality, b1, b2)

    def _disjoint(self, view, kind, a1, a2, loc1, loc2, t, cardinality, b1, b2):
        """Disjoint splitting: the agent keeps out (negative) or must be there (positive)."""
        # split on the agent whose MDD is narrower at the conflict: its positive branch is
        # more likely to push the other agents' costs up
        agent = a1
        if kind != CONFLICT_TARGET and self.cbs.prioritize_conflicts:
            w1 = self.mdd(view, a1).width(t)
            w2 = self.mdd(view, a2).width(t)
            agent = a1 if w1 <= w2 else a2
        if kind == CONFLICT_TARGET:
            agent = a2  # a positive constraint on the finished agent is the length constraint
        if kind == CONFLICT_EDGE:
            src, dst = (loc1, loc2) if agent == a1 else (loc2, loc1)
            neg = (Constraint.edge(agent, src, dst, t),)
            pos = (Constraint.positive_edge(agent, src, dst, t),)
        else:
            neg = (Constraint.vertex(agent, loc1, t),)
            pos = (Constraint.positive(agent, loc1, t),)
        return neg, pos

    def _expand(self, node: _Node, view: _View) -> None:
        conflict = self._choose(node, view)
        self.stats.hl_expanded += 1
        children: list[_Node] = []
        for branch in (conflict.branch1, conflict.branch2):
            child = self._child(node, view, branch)
            if child is None:
                continue
            if (self.cbs.bypass and child.g == node.g
                    and child.num_conflicts < node.num_conflicts):
                self._adopt(node, child)
                return
            children.append(child)
        for child in children:
            child.h = max(0, node.f - child.g)  # path-max: the parent's bound holds below it
            child.f = child.g + child.h
            self._push(child)
        node.conflicts = None  # expanded nodes are never split again
        node.card = None

    def _adopt(self, node: _Node, child: _Node) -> None:
        """Bypass: take the child's paths into the node (they satisfy its constraints too)."""
        self.counts["bypass"] += 1
        node.paths = {**node.paths, **child.paths}
        node.conflicts = child.conflicts
        node.card = None
        node.evaluated = False
        self._push(node)

    def _child(self, parent: _Node, view: _View, branch: tuple[Constraint, ...]) -> _Node | None:
        owners = sorted({c.agent for c in branch})
        candidates = set(owners)
        for c in branch:  # constraints on everybody: only agents that use their cells can break them
            if c.kind in GLOBAL_KINDS:
                for cell in (c.loc, c.loc2):
                    if cell >= 0:
                        candidates.update(_agents_at(view.table, cell))
        replan = [a for a in sorted(candidates)
                  if path_violates(view.paths[a], agent_constraint_rows(branch, a))]
        if not replan:
            raise PlannerError("internal: a branch's constraints do not change any path")
        child = _Node(parent, self._next_serial(), branch, {}, tuple(sorted(set(owners) | set(replan))),
                      parent.g)
        self.stats.hl_generated += 1
        for a in replan:
            path = self._plan(a, self.agent_rows(child, a), view.table)
            if path is None:
                return None
            child.paths[a] = path
            child.g += len(path) - 1 - int(view.costs[a])
        t0 = time.perf_counter()
        child.conflicts = self._child_conflicts(parent, view, child, replan)
        self.phase["conflicts"] += time.perf_counter() - t0
        return child

    def _child_conflicts(self, parent: _Node, view: _View, child: _Node,
                         replan: list[int]) -> np.ndarray:
        old = parent.conflicts
        keep = np.ones(old.shape[0], dtype=bool)
        for a in replan:
            keep &= (old[:, 1] != a) & (old[:, 2] != a)
        if len(replan) == 1:
            fresh = detect_conflicts(child.paths, replan, view.table, self.num_agents)
        else:
            paths = list(view.paths)
            for a, p in child.paths.items():
                paths[a] = p
            table = OccupancyTable.from_paths(paths, self.num_cells)
            fresh = detect_conflicts(paths, replan, table, self.num_agents)
        return np.concatenate([old[keep], fresh]) if fresh.size else old[keep]
