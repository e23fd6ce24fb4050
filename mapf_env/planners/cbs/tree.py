"""Growing the constraint tree: the root, a child for one branch of a split, and the bypass.

Shared by the search strategies (:mod:`.search` for CBS, :mod:`.eecbs`): the strategy decides
which node to expand and in what order, these functions decide what a node holds. The low
level is ``ctx.low_level`` (optimal space-time A* for CBS, a focal search for EECBS); every
replanned path records its lower bound with it (``CTNode.lower``).
"""

from __future__ import annotations

import time

import numpy as np

from mapf_env.errors import PlannerError
from mapf_env.planners.astar import OccupancyTable
from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.node import CTNode, NodeView, agents_at
from mapf_env.planners.conflicts import all_conflicts, detect_conflicts
from mapf_env.planners.constraints import (
    GLOBAL_KINDS,
    Constraint,
    agent_constraint_rows,
    path_violates,
)


def make_root(ctx: SearchContext, root_paths: list[np.ndarray] | None = None) -> CTNode | None:
    """The root: each agent planned in turn under its base rows, ties broken against the
    agents planned before it; None if an agent has no path. ``root_paths`` are used as given
    (shortest paths under the base rows, so the root needs no search)."""
    t0 = time.perf_counter()
    ll0 = ctx.phase["low_level"]
    paths: list[np.ndarray | None] = [None] * ctx.num_agents
    lower = [0] * ctx.num_agents
    for a in range(ctx.num_agents):
        if root_paths is not None:
            paths[a] = root_paths[a]
            lower[a] = len(root_paths[a]) - 1
            continue
        rows = ctx.base_rows[a] if ctx.base_rows is not None else np.zeros((0, 5), np.int64)
        table = OccupancyTable.from_paths(paths, ctx.num_cells)
        found = ctx.low_level(a, rows, table, 0)
        if found is None:
            return None
        paths[a], lower[a] = found
    g = sum(len(p) - 1 for p in paths if p is not None)
    root = CTNode(None, ctx.next_serial(), (), dict(enumerate(paths)),  # type: ignore[arg-type]
                  tuple(range(ctx.num_agents)), g, int(sum(lower)))
    root.lower = dict(enumerate(lower))
    ctx.phase["root"] += time.perf_counter() - t0 - (ctx.phase["low_level"] - ll0)
    t1 = time.perf_counter()
    root.conflicts = all_conflicts(paths, ctx.num_cells)  # type: ignore[arg-type]
    ctx.phase["conflicts"] += time.perf_counter() - t1
    ctx.stats.hl_generated += 1
    ctx.stats.extra["root_soc"] = g
    return root


def make_child(ctx: SearchContext, parent: CTNode, view: NodeView,
               branch: tuple[Constraint, ...]) -> CTNode | None:
    """The child of ``parent`` for one branch: the agents whose paths break the branch's
    constraints are replanned (ties against the parent's other paths); None if one has no
    path. The child's ``g`` and ``lb`` are updated; ``h`` and ``f`` are the strategy's."""
    owners = sorted({c.agent for c in branch})
    candidates = set(owners)
    for c in branch:  # constraints on everybody: only agents that use their cells can break them
        if c.kind in GLOBAL_KINDS:
            for cell in (c.loc, c.loc2):
                if cell >= 0:
                    candidates.update(agents_at(view.table, cell))
    replan = [a for a in sorted(candidates)
              if path_violates(view.paths[a], agent_constraint_rows(branch, a))]
    if not replan:
        raise PlannerError("internal: a branch's constraints do not change any path")
    child = CTNode(parent, ctx.next_serial(), branch, {}, tuple(sorted(set(owners) | set(replan))),
                   parent.g, parent.lb)
    ctx.stats.hl_generated += 1
    lower = view.lower
    for a in replan:
        found = ctx.low_level(a, ctx.agent_rows(child, a), view.table, int(lower[a]))
        if found is None:
            return None
        path, lb = found
        child.paths[a] = path
        child.lower[a] = lb
        child.g += len(path) - 1 - int(view.costs[a])
        child.lb += lb - int(lower[a])
    t0 = time.perf_counter()
    child.conflicts = _child_conflicts(ctx, parent, view, child, replan)
    ctx.phase["conflicts"] += time.perf_counter() - t0
    return child


def adopt(ctx: SearchContext, node: CTNode, child: CTNode) -> None:
    """Bypass: take the child's paths into the node (they satisfy its constraints too); the
    node is then evaluated again. The node keeps its lower bounds: the child's hold under the
    child's larger constraint set only."""
    ctx.count("bypass")
    node.paths = {**node.paths, **child.paths}
    node.g = child.g
    node.conflicts = child.conflicts
    node.card = None
    node.evaluated = False


def _child_conflicts(ctx: SearchContext, parent: CTNode, view: NodeView, child: CTNode,
                     replan: list[int]) -> np.ndarray:
    old = parent.conflicts
    assert old is not None
    keep = np.ones(old.shape[0], dtype=bool)
    for a in replan:
        keep &= (old[:, 1] != a) & (old[:, 2] != a)
    if len(replan) == 1:
        fresh = detect_conflicts(child.paths, replan, view.table, ctx.num_agents)  # type: ignore[arg-type]
    else:
        paths = list(view.paths)
        for a, p in child.paths.items():
            paths[a] = p
        table = OccupancyTable.from_paths(paths, ctx.num_cells)
        fresh = detect_conflicts(paths, replan, table, ctx.num_agents)
    return np.concatenate([old[keep], fresh]) if fresh.size else old[keep]
