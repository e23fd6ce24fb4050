"""Conflict-based search as a search core plus pluggable parts.

* :mod:`.planner`: :class:`CBS`, the optimal planner (``make_planner("cbs")``);
* :mod:`.node`: :class:`CTNode` (a constraint-tree node) and :class:`NodeView` (its full state);
* :mod:`.context`: :class:`SearchContext` (instance, options, low level, constraint rows, MDDs,
  deadline, counters), :class:`SearchOptions`, the technique names;
* :mod:`.protocols`: the :class:`ConflictReasoner` and :class:`Heuristic` protocols;
* reasoners :mod:`.target`, :mod:`.corridor`, :mod:`.corridor_target`, :mod:`.rectangle`;
  heuristics :mod:`.cg`, :mod:`.dg`, :mod:`.wdg` (with :mod:`.cover`); :mod:`.parts` builds
  them by name;
* :mod:`.split` (conflict choice and branches), :mod:`.tree` (root, children, bypass);
* strategies: :mod:`.search` (CBS's best-first search, :func:`pair_search` for WDG's two-agent
  searches).
"""

from mapf_env.planners.cbs.context import (
    HEURISTICS,
    REASONING,
    SearchContext,
    SearchOptions,
    parse_reasoning,
)
from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.cbs.planner import CBS
from mapf_env.planners.cbs.protocols import ConflictReasoner, ConflictRow, Heuristic
from mapf_env.planners.cbs.search import CBSSearch, pair_search

__all__ = [
    "CBS",
    "HEURISTICS",
    "REASONING",
    "CBSSearch",
    "CTNode",
    "ConflictReasoner",
    "ConflictRow",
    "Heuristic",
    "NodeView",
    "SearchContext",
    "SearchOptions",
    "pair_search",
    "parse_reasoning",
]
