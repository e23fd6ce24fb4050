"""CBS's search strategy: best-first over the constraint tree by ``f = g + h``.

A node is evaluated lazily when it is first popped (conflict classification, then the
heuristic); if its bound rose above the next node's, it goes back to the open list. Order:
lower ``f``, then fewer conflicts, then lower ``h``, then the newest node (CBSH2-RTC's order;
newest first is depth first on the plateaus of equal ``f``: measured slightly fewer CT nodes at
N = 120, 150 than oldest first).
"""

from __future__ import annotations

import heapq
import time
from dataclasses import replace

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.planners.base import Deadline, PlannerStats, Status
from mapf_env.planners.cbs.context import (
    SearchContext,
    SearchNodeLimit,
    SearchOptions,
    SearchTimeout,
)
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.parts import make_heuristic, make_reasoners
from mapf_env.planners.cbs.split import Splitter
from mapf_env.planners.cbs.tree import adopt, make_child, make_root
from mapf_env.planners.feasibility import joint_solvable


class CBSSearch:
    """One CBS call.

    ``base_rows`` (one ``(k, 5)`` array per agent) are constraints every node starts from, and
    ``root_paths`` shortest paths under them (the root then needs no search): that is how the
    two-agent searches of the WDG heuristic inherit the main search's state (:func:`pair_search`).
    """

    def __init__(self, options: SearchOptions, instance: Instance, deadline: Deadline,
                 stats: PlannerStats, base_rows: list[np.ndarray] | None = None,
                 root_paths: list[np.ndarray] | None = None) -> None:
        self.options = options
        self.ctx = SearchContext(instance, options, deadline, stats, base_rows)
        self.root_paths = root_paths
        self.open: list[tuple[int, int, int, int, CTNode]] = []
        self.heuristic = make_heuristic(options.heuristic, self.ctx, self._solve_pair)
        self.splitter = Splitter(self.ctx, make_reasoners(options.reasoning, self.ctx),
                                 disjoint=options.disjoint_splitting,
                                 use_mdds=options.prioritize_conflicts)

    # -- main loop --------------------------------------------------------------------------
    def run(self) -> tuple[Status, list[np.ndarray]]:
        """``(status, paths)``; paths only when solved."""
        ctx, stats = self.ctx, self.ctx.stats
        try:
            if (self.options.feasibility_states > 0
                    and joint_solvable(ctx.instance, self.options.feasibility_states) is False):
                return "infeasible", []
            root = make_root(ctx, self.root_paths)
            if root is None:
                return "infeasible", []
            self._push(root)
            while self.open:
                if ctx.deadline.expired():
                    return "timeout", []
                node = heapq.heappop(self.open)[-1]
                stats.lower_bound = max(stats.lower_bound, node.f)
                if node.num_conflicts == 0:
                    return "solved", ctx.view(node).paths
                if stats.hl_generated >= self.options.max_nodes:
                    return "node_limit", []
                view = ctx.view(node)
                if not node.evaluated:
                    self._evaluate(node, view)
                    if self.open and self._key(node) > self.open[0][:4]:
                        ctx.count("reinserted")
                        self._push(node)
                        continue
                self._expand(node, view)
            return "infeasible", []
        except SearchTimeout:
            return "timeout", []
        except SearchNodeLimit:
            return "node_limit", []
        finally:
            stats.phase_s = dict(ctx.phase)
            stats.extra.update(ctx.counts)

    @staticmethod
    def _key(node: CTNode) -> tuple[int, int, int, int]:
        return (node.f, node.num_conflicts, node.h, -node.serial)

    def _push(self, node: CTNode) -> None:
        heapq.heappush(self.open, (*self._key(node), node))

    # -- evaluation: classification and heuristic -------------------------------------------
    def _evaluate(self, node: CTNode, view: NodeView) -> None:
        ctx = self.ctx
        if self.options.prioritize_conflicts or self.heuristic is not None:
            t0 = time.perf_counter()
            node.card = ctx.classify(view, node.conflicts)  # type: ignore[arg-type]
            ctx.phase["classify"] += time.perf_counter() - t0
        if self.heuristic is not None:
            t0 = time.perf_counter()
            h = self.heuristic(node, view)
            ctx.phase["heuristic"] += time.perf_counter() - t0
            node.h = max(node.h, int(h))
            node.f = node.g + node.h
            if node.parent is None:
                ctx.stats.extra["root_h"] = node.h
        node.evaluated = True

    # -- expansion --------------------------------------------------------------------------
    def _expand(self, node: CTNode, view: NodeView) -> None:
        conflict = self.splitter.choose(node, view)
        self.ctx.stats.hl_expanded += 1
        children: list[CTNode] = []
        for branch in (conflict.branch1, conflict.branch2):
            child = make_child(self.ctx, node, view, branch)
            if child is None:
                continue
            if (self.options.bypass and child.g == node.g
                    and child.num_conflicts < node.num_conflicts):
                adopt(self.ctx, node, child)
                self._push(node)
                return
            children.append(child)
        for child in children:
            child.h = max(0, node.f - child.g)  # path-max: the parent's bound holds below it
            child.f = child.g + child.h
            self._push(child)
        node.conflicts = None  # expanded nodes are never split again
        node.card = None

    def _solve_pair(self, view: NodeView, a: int, b: int) -> tuple[str, list[np.ndarray], PlannerStats]:
        stats = PlannerStats(algorithm="cbs")
        status, paths = pair_search(self.ctx, view, a, b, stats).run()
        return status, paths, stats


def pair_search(ctx: SearchContext, view: NodeView, a: int, b: int,
                stats: PlannerStats) -> CBSSearch:
    """The two-agent CBS search of agents ``a`` and ``b`` of ``ctx``'s instance under their
    constraints at the view's node, starting from their current paths (the WDG heuristic's
    edge weight; its statistics go to ``stats``).

    Its options: no heuristic, prioritisation and bypassing, the parent's reasoning, disjoint
    splitting, ``max_nodes = wdg_nodes`` and no solvability check. It shares the deadline.
    """
    parent = ctx.options
    options = replace(SearchOptions(), heuristic="none", prioritize_conflicts=True, bypass=True,
                      reasoning=parent.reasoning, max_nodes=parent.wdg_nodes,
                      feasibility_states=0)
    rows = [ctx.agent_rows(view.version[a], a), ctx.agent_rows(view.version[b], b)]
    return CBSSearch(options, ctx.instance.subset([a, b]), ctx.deadline, stats, base_rows=rows,
                     root_paths=[view.paths[a], view.paths[b]])
