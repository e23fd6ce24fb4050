"""EECBS (Li, Ruml and Koenig, AAAI 2021): bounded-suboptimal CBS, a second search strategy over
the parts of this package.

**Low level**: focal space-time A* (:mod:`mapf_env.planners.focal`) with ``w``: each path costs at
most ``w`` times its lower bound ``lb_i`` (the low level's smallest open ``f``), and among those
it prefers fewer collisions with the other agents' paths.

**High level**: explicit estimation search over the CT. A node ``N`` has

* ``g(N)``: its sum of costs; ``lb(N) = sum_i lb_i``; ``f(N) = lb(N) + h(N)``, a lower bound on
  the cost of every solution below ``N`` (``h`` is the admissible path-max from the parent);
* ``d(N)``: its number of agent pairs in conflict (distance to go);
* ``f^(N) = g(N) + h^(N)``: the inadmissible estimate, ``h^ = d * c`` with ``c`` learned online
  (global errors, as EECBS's default): after each expansion with children, the best child (by
  ``f^``, then ``d``) gives a cost error ``g(child) - g(N)`` and a distance error
  ``1 + d(child) - d(N)``; ``c`` is the mean cost error divided by one minus the mean distance
  error (ten times the mean cost error when that mean is at least one). ``f^ >= f`` always.

Three lists: CLEANUP by ``f``, OPEN by ``f^``, FOCAL (the nodes of OPEN with
``f^ <= w * min f^``) by ``d``; ties as in the authors' code: CLEANUP by ``(f, d, f^, h)``, OPEN
by ``(f^, f, d, h)``, FOCAL by ``(d, f, f^, h)``, then the newest node. (FOCAL by ``(d, f^, f)``
took 46 CPU s and 13,321 generated CT nodes on even-5 at N = 400, against 10 s and 2,185.) With ``LB`` the smallest ``f`` in CLEANUP: expand FOCAL's best if
its ``g <= w * LB``, else OPEN's best if its ``g <= w * LB``, else CLEANUP's best (which raises
``LB``). **Guarantee**: every node has ``g <= w * lb`` (each path within ``w`` of its own bound;
bypassed paths are checked against the node's bounds), so whichever node is chosen has
``g <= w * LB <= w * optimal``; a chosen node without conflicts is returned, and the result's
``stats.lower_bound`` is ``LB`` (``stats.extra["suboptimality_bound"] = SOC / LB <= w``).

**Bypass** (nodes chosen from FOCAL or OPEN): a child with ``g <= w * LB``, fewer conflicting pairs and
every new path within ``w`` of the node's bound for that agent gives its paths to the node, which
is split again at once. **Conflicts** are classified with MDDs only where one of the two paths is
at its lower bound (elsewhere the class is unknown), and rectangle reasoning is used only where
both are (EECBS's rules); the other reasoning techniques apply as in CBS: their splits keep every
solution, so the bound argument above is unaffected. Admissible heuristics beyond path-max (WDG
in the authors' code) are not implemented.
"""

from __future__ import annotations

import heapq
import math
import time
from typing import Any

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.astar import OccupancyTable
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult, Status
from mapf_env.planners.cbs.context import (
    SearchContext,
    SearchNodeLimit,
    SearchOptions,
    SearchTimeout,
    parse_reasoning,
)
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.parts import make_reasoners
from mapf_env.planners.cbs.protocols import ConflictReasoner, ConflictRow
from mapf_env.planners.cbs.split import Splitter
from mapf_env.planners.cbs.tree import adopt, make_child, make_root
from mapf_env.planners.constraints import LENGTH_MIN, UNKNOWN, Conflict
from mapf_env.planners.feasibility import joint_solvable
from mapf_env.planners.focal import FocalSpaceTimeAStar

_CLEANUP, _OPEN, _FOCAL = 0, 1, 2


class ShortestPathsOnly:
    """A reasoner applied only where both agents' paths are at their lower bounds."""

    def __init__(self, inner: ConflictReasoner) -> None:
        self.inner = inner
        self.name = inner.name

    def resolve(self, view: NodeView, node: CTNode, row: ConflictRow,
                cardinality: int) -> Conflict | None:
        lower = view.lower
        if view.costs[row.a1] != lower[row.a1] or view.costs[row.a2] != lower[row.a2]:
            return None
        return self.inner.resolve(view, node, row, cardinality)


class EECBSSearch:
    """One EECBS call (module docstring)."""

    def __init__(self, options: SearchOptions, w: float, instance: Instance, deadline: Deadline,
                 stats: PlannerStats, conflict_budget: int | None = None) -> None:
        self.options = options
        self.w = float(w)
        ctx = self.ctx = SearchContext(instance, options, deadline, stats)
        self.focal = FocalSpaceTimeAStar(instance, self.w, conflict_budget=conflict_budget)
        ctx.low_level = self._plan
        chain = make_reasoners(options.reasoning, ctx)
        chain = [ShortestPathsOnly(r) if r.name == "rectangle" else r for r in chain]
        self.splitter = Splitter(ctx, chain, disjoint=options.disjoint_splitting,
                                 use_mdds=options.prioritize_conflicts)
        self.lists: list[list[tuple]] = [[], [], []]
        self.lb = 0  # the proven lower bound: the largest CLEANUP minimum seen
        self.fhat_min = -1
        self.errors = [0, 0.0, 0.0]  # count, sum of cost errors, sum of distance errors
        self.chosen = {"cleanup": 0, "open": 0, "focal": 0}
        self.pushed = 0  # CT nodes put on the lists (bypass children are not)

    # -- low level ----------------------------------------------------------------------------
    def _plan(self, agent: int, rows: np.ndarray, table: OccupancyTable,
              lower: int) -> tuple[np.ndarray, int] | None:
        t0 = time.perf_counter()
        result, lb = self.focal.plan_focal(agent, rows, table, self.ctx.deadline, lower)
        self.ctx.phase["low_level"] += time.perf_counter() - t0
        self.ctx.record_low_level(result.generated, result.expanded, result.status)
        return None if result.path is None else (result.path, lb)

    # -- lists --------------------------------------------------------------------------------
    def _distance(self, node: CTNode) -> int:
        """``d(N)``: the number of agent pairs in conflict (the authors' distance to go)."""
        c = node.conflicts
        if c is None or not len(c):
            return 0
        cached = node.data.get("d")
        if cached is not None and cached[0] is c:
            return cached[1]
        lo = np.minimum(c[:, 1], c[:, 2]).astype(np.int64)
        hi = np.maximum(c[:, 1], c[:, 2]).astype(np.int64)
        d = int(np.unique(lo * self.ctx.num_agents + hi).size)
        node.data["d"] = (c, d)
        return d

    def _fhat(self, node: CTNode) -> int:
        return node.g + node.data["hhat"]

    def _estimate(self, node: CTNode) -> None:
        """``h^`` from the online errors, raised so that ``f^ >= f``."""
        count, cost, dist = self.errors
        d = self._distance(node)
        if count < 1:
            hhat = 0
        elif count <= dist:
            hhat = int(d * cost / count * 10)
        else:
            hhat = int(d * cost / (count - dist))
        hhat = max(hhat, 0)
        node.data["hhat"] = max(hhat, node.f - node.g)

    def _push(self, node: CTNode) -> None:
        self.pushed += 1
        node.data["closed"] = False
        ver = node.data["ver"] = node.data.get("ver", 0) + 1
        d, f, fhat, h, tie = self._distance(node), node.f, self._fhat(node), node.h, -node.serial
        heapq.heappush(self.lists[_CLEANUP], (f, d, fhat, h, tie, ver, node))
        heapq.heappush(self.lists[_OPEN], (fhat, f, d, h, tie, ver, node))
        if self.fhat_min >= 0 and fhat <= self.w * self.fhat_min:
            heapq.heappush(self.lists[_FOCAL], (d, f, fhat, h, tie, ver, node))

    def _top(self, which: int) -> tuple | None:
        """The first live entry of a list (stale ones are dropped)."""
        heap = self.lists[which]
        while heap:
            node, ver = heap[0][-1], heap[0][-2]
            if not node.data["closed"] and node.data["ver"] == ver:
                return heap[0]
            heapq.heappop(heap)
        return None

    def _select(self) -> tuple[CTNode, str] | None:
        top_open = self._top(_OPEN)
        if top_open is None:
            return None
        fhat, best_open = top_open[0], top_open[-1]
        if fhat != self.fhat_min:  # FOCAL's threshold moved: rebuild it from OPEN
            self.fhat_min = fhat
            limit = self.w * fhat
            focal = [(e[2], e[1], e[0], e[3], e[4], e[5], e[6]) for e in self.lists[_OPEN]
                     if e[0] <= limit and not e[6].data["closed"] and e[6].data["ver"] == e[5]]
            heapq.heapify(focal)
            self.lists[_FOCAL] = focal
        top_f = self._top(_CLEANUP)
        assert top_f is not None
        best_f = top_f[-1]
        self.lb = max(self.lb, best_f.f)
        bound = self.w * self.lb
        top_d = self._top(_FOCAL)
        best_d = None if top_d is None else top_d[-1]
        if best_d is not None and best_d.g <= bound:
            node, source = best_d, "focal"
        elif best_open.g <= bound:
            node, source = best_open, "open"
        else:
            node, source = best_f, "cleanup"
        node.data["closed"] = True
        self.chosen[source] += 1
        return node, source

    # -- main loop ----------------------------------------------------------------------------
    def run(self) -> tuple[Status, list[np.ndarray]]:
        ctx, stats = self.ctx, self.ctx.stats
        try:
            if (self.options.feasibility_states > 0
                    and joint_solvable(ctx.instance, self.options.feasibility_states) is False):
                return "infeasible", []
            root = make_root(ctx)
            if root is None:
                return "infeasible", []
            root.f = root.lb
            self._estimate(root)
            self._push(root)
            while True:
                if ctx.deadline.expired():
                    return "timeout", []
                picked = self._select()
                if picked is None:
                    return "infeasible", []
                node, source = picked
                stats.lower_bound = max(stats.lower_bound, self.lb)
                if node.num_conflicts == 0:
                    return "solved", self._solution(node)
                if stats.hl_generated >= self.options.max_nodes:
                    return "node_limit", []
                solved = self._expand(node, source)
                if solved is not None:
                    return "solved", solved
        except SearchTimeout:
            return "timeout", []
        except SearchNodeLimit:
            return "node_limit", []
        finally:
            stats.phase_s = dict(ctx.phase)
            stats.extra.update(ctx.counts)
            stats.extra["chosen_from"] = dict(self.chosen)
            stats.extra["ct_nodes"] = self.pushed

    def _solution(self, node: CTNode) -> list[np.ndarray]:
        if node.g > self.w * self.lb + 1e-9:
            raise PlannerError(f"internal: EECBS solution {node.g} above w x bound {self.lb}")
        return self.ctx.view(node).paths

    # -- expansion ----------------------------------------------------------------------------
    def _classify(self, node: CTNode, view: NodeView) -> None:
        conflicts = node.conflicts
        assert conflicts is not None
        card = np.full(len(conflicts), UNKNOWN, dtype=np.int8)
        if self.options.prioritize_conflicts and len(conflicts):
            at_bound = view.costs == view.lower
            rows = np.flatnonzero(at_bound[conflicts[:, 1]] | at_bound[conflicts[:, 2]])
            if rows.size:
                t0 = time.perf_counter()
                card[rows] = self.ctx.classify(view, conflicts[rows])
                self.ctx.phase["classify"] += time.perf_counter() - t0
        node.card = card

    def _expand(self, node: CTNode, source: str) -> list[np.ndarray] | None:
        """Split ``node`` (again after each bypass); the paths if a bypass solved it."""
        ctx = self.ctx
        while True:
            if ctx.deadline.expired():
                raise SearchTimeout
            view = ctx.view(node)
            self._classify(node, view)
            conflict = self.splitter.choose(node, view)
            ctx.stats.hl_expanded += 1
            children: list[CTNode] = []
            bypassed = False
            for branch in _branch_order(conflict):
                child = make_child(ctx, node, view, branch)
                if child is None:
                    continue
                if source != "cleanup" and self.options.bypass and self._bypasses(node, view, child):
                    adopt(ctx, node, child)
                    bypassed = True
                    break
                children.append(child)
            if not bypassed:
                break
            if node.num_conflicts == 0:
                return self._solution(node)
        for child in children:
            child.h = max(0, node.f - child.lb)  # path-max
            child.f = child.lb + child.h
            self._estimate(child)
            self._push(child)
        if children:
            best = min(children, key=lambda c: (self._fhat(c), self._distance(c)))
            self.errors[0] += 1
            self.errors[1] += best.g - node.g
            self.errors[2] += 1 + self._distance(best) - self._distance(node)
        node.conflicts = None
        node.card = None
        return None

    def _bypasses(self, node: CTNode, view: NodeView, child: CTNode) -> bool:
        if child.g > self.w * self.lb or self._distance(child) >= self._distance(node):
            return False
        lower = view.lower
        return all(len(p) - 1 <= self.w * lower[a] for a, p in child.paths.items())


def _branch_order(conflict: Conflict) -> tuple:
    """The branches in the order they are generated (and offered to the bypass): a target
    split's branch that keeps the finished agent's arrival (the others keep off its goal)
    first, as in the authors' EECBS. The other order makes the finished agent wait until
    after the conflict first, and a bypass then often takes that costlier child: measured on
    even-1..5 at N = 100, 34-69 SOC above the root's after the bypasses, against 11-25 for
    the C++ (which takes this order)."""
    first, second = conflict.branch1, conflict.branch2
    if any(c.kind == LENGTH_MIN for c in first):
        return second, first
    return first, second


class EECBS:
    """Bounded-suboptimal CBS: a solution of sum of costs at most ``suboptimality`` times the
    optimum, with the bound it proved (module docstring).

    Args:
        suboptimality: ``w >= 1``.
        prioritize_conflicts: classify conflicts with MDDs where a path is at its bound.
        bypass: EECBS's bypass (nodes chosen from FOCAL or OPEN).
        reasoning: as for :class:`~mapf_env.planners.cbs.CBS` (rectangle only where both
            paths are at their bounds).
        disjoint_splitting: off by default, as in the authors' EECBS.
        max_nodes: limit on generated CT nodes (status ``"node_limit"``).
        feasibility_states: as for CBS.
        conflict_budget: low-level expansions that prefer fewer collisions before FOCAL is
            ordered by ``f``; None (the default): never
            (:class:`~mapf_env.planners.focal.FocalSpaceTimeAStar`).
    """

    name = "eecbs"

    def __init__(self, *, suboptimality: float = 1.2, prioritize_conflicts: bool = True,
                 bypass: bool = True, reasoning: Any = "all", disjoint_splitting: bool = False,
                 max_nodes: int = 1_000_000, feasibility_states: int = 1 << 20,
                 conflict_budget: int | None = None) -> None:
        w = float(suboptimality)
        if not (w >= 1.0 and math.isfinite(w)):
            raise PlannerError(f"expected suboptimality >= 1, found {suboptimality!r}")
        if int(max_nodes) < 1:
            raise PlannerError(f"expected max_nodes >= 1, found {max_nodes}")
        self.suboptimality = w
        self.conflict_budget = None if conflict_budget is None else int(conflict_budget)
        self.config = SearchOptions(
            heuristic="none", prioritize_conflicts=bool(prioritize_conflicts), bypass=bool(bypass),
            reasoning=parse_reasoning(reasoning), disjoint_splitting=bool(disjoint_splitting),
            max_nodes=int(max_nodes), feasibility_states=int(feasibility_states))

    def options(self) -> dict[str, Any]:
        c = self.config
        return {"suboptimality": self.suboptimality, "prioritize_conflicts": c.prioritize_conflicts,
                "bypass": c.bypass, "reasoning": c.reasoning,
                "disjoint_splitting": c.disjoint_splitting, "max_nodes": c.max_nodes,
                "feasibility_states": c.feasibility_states, "conflict_budget": self.conflict_budget}

    def __repr__(self) -> str:
        return "EECBS(" + ", ".join(f"{k}={v!r}" for k, v in self.options().items()) + ")"

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Solve ``instance`` within ``suboptimality`` x optimal (``seed`` is unused)."""
        del seed
        deadline = Deadline(time_limit)
        stats = PlannerStats(algorithm=self.name)
        status: Status
        status, paths = EECBSSearch(self.config, self.suboptimality, instance, deadline, stats,
                                    self.conflict_budget).run()
        stats.extra["options"] = self.options()
        stats.extra["suboptimality"] = self.suboptimality
        stats.runtime_s = deadline.elapsed()
        if status == "solved":
            costs = [len(p) - 1 for p in paths]
            stats.sum_of_costs = int(sum(costs))
            stats.makespan = int(max(costs, default=0))
            lb = max(stats.lower_bound, 1)
            stats.extra["suboptimality_bound"] = stats.sum_of_costs / lb if stats.sum_of_costs else 1.0
        return PlanResult(status, paths if status == "solved" else [], stats)
