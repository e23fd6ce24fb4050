"""The two kinds of pluggable CBS parts.

A part is built once per search from the :class:`~mapf_env.planners.cbs.context.SearchContext`
(instance, MDDs, constraint rows, deadline, counters) and is then called with the node it
works on. It never sees the search strategy, so CBS and EECBS share every part.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from mapf_env.planners.cbs.node import CTNode, NodeView
from mapf_env.planners.constraints import Conflict


class ConflictRow(NamedTuple):
    """One row of a node's conflict table (:func:`~mapf_env.planners.conflicts.all_conflicts`)."""

    kind: int
    a1: int
    a2: int
    loc1: int
    loc2: int
    t: int


@runtime_checkable
class ConflictReasoner(Protocol):
    """A conflict-reasoning technique: a split of ``row`` whose two branches still cover every
    solution of ``node`` (so the search stays optimal) and exclude both current paths, or None
    where the technique does not apply. ``cardinality`` is recorded in the split."""

    name: str

    def resolve(self, view: NodeView, node: CTNode, row: ConflictRow,
                cardinality: int) -> Conflict | None: ...


@runtime_checkable
class Heuristic(Protocol):
    """An admissible high-level heuristic: a lower bound on how much the sum of costs of
    ``node`` (whose conflicts are classified, ``node.card``) must still rise."""

    def __call__(self, node: CTNode, view: NodeView) -> int: ...
