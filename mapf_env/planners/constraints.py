"""Constraints and conflicts of the conflict-based search family, as plain data.

A *constraint* restricts one agent (and, for the kinds that say so, every other agent too); a
*conflict* is a collision between two agents' current paths together with the two sets of
constraints that split it (the two children of a constraint-tree node). Reasoning techniques
(target, rectangle, corridor reasoning, disjoint splitting) differ only in which constraints
they put into the two branches, so they all plug into the search through :class:`Conflict`.

Time convention: ``t`` is the time step at which the agent *is* at a cell; an edge constraint
with time ``t`` forbids the move that leaves ``loc`` at ``t - 1`` and arrives at ``loc2`` at ``t``.

Constraint kinds (the ``kind`` field):

* ``VERTEX``: the agent is not at ``loc`` at any time in ``[t_lo, t_hi]`` (``t_hi`` may be
  :data:`INF_TIME`: from ``t_lo`` on, forever). A vertex constraint at the agent's own goal at
  time ``t`` means the agent finishes after ``t``.
* ``EDGE``: the agent does not move ``loc -> loc2`` arriving at any time in ``[t_lo, t_hi]``
  (CBS's own edge constraints have ``t_lo == t_hi``).
* ``POSITIVE``: the agent is at ``loc`` at time ``t_lo``; every other agent gets the vertex
  constraint ``(loc, t_lo)`` (disjoint splitting).
* ``POSITIVE_EDGE``: the agent moves ``loc -> loc2`` arriving at ``t_lo``; every other agent is
  kept off ``loc`` at ``t_lo - 1``, off ``loc2`` at ``t_lo`` and off the reverse move.
* ``LENGTH_MAX``: the agent reaches its goal ``loc`` by ``t_lo`` and stays; every other agent is
  kept off ``loc`` from ``t_lo`` on (the second branch of target reasoning).
* ``LENGTH_MIN``: the agent's final arrival at its goal ``loc`` is after ``t_lo`` (the first branch
  of target reasoning; weaker than a vertex constraint at the goal, which would also forbid
  passing the goal at ``t_lo``).

The low level receives, per agent, an ``(k, 5)`` int64 array of rows
``(kind, loc, loc2, t_lo, t_hi)`` in which the kinds that act on other agents have already been
turned into that agent's own ``VERTEX``/``EDGE`` rows (:func:`agent_constraint_rows`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

VERTEX = 0
EDGE = 1
POSITIVE = 2
POSITIVE_EDGE = 3
LENGTH_MAX = 4
LENGTH_MIN = 5
CONSTRAINT_KINDS = ("vertex", "edge", "positive", "positive_edge", "length_max", "length_min")

#: "Forever" in time-range constraints (large, but far from int32 overflow when added to).
INF_TIME = 1 << 30

#: Constraint kinds that also restrict every agent other than their owner.
GLOBAL_KINDS = frozenset((POSITIVE, POSITIVE_EDGE, LENGTH_MAX))

# Conflict kinds, in the order CBSH2-RTC gives them priority among equally cardinal conflicts.
CONFLICT_VERTEX = 0
CONFLICT_EDGE = 1
CONFLICT_TARGET = 2
CONFLICT_RECTANGLE = 3
CONFLICT_CORRIDOR = 4
CONFLICT_KINDS = ("vertex", "edge", "target", "rectangle", "corridor")

# Cardinality classes (lower is more urgent to split).
CARDINAL = 0
SEMI_CARDINAL = 1
NON_CARDINAL = 2
UNKNOWN = 3
CARDINALITY_NAMES = ("cardinal", "semi-cardinal", "non-cardinal", "unknown")


class Constraint(NamedTuple):
    """One constraint on ``agent`` (see the module docstring for the kinds)."""

    agent: int
    kind: int
    loc: int
    loc2: int
    t_lo: int
    t_hi: int

    @classmethod
    def vertex(cls, agent: int, loc: int, t: int, t_hi: int | None = None) -> Constraint:
        return cls(int(agent), VERTEX, int(loc), -1, int(t), int(t if t_hi is None else t_hi))

    @classmethod
    def edge(cls, agent: int, src: int, dst: int, t: int) -> Constraint:
        return cls(int(agent), EDGE, int(src), int(dst), int(t), int(t))

    @classmethod
    def positive(cls, agent: int, loc: int, t: int) -> Constraint:
        return cls(int(agent), POSITIVE, int(loc), -1, int(t), int(t))

    @classmethod
    def positive_edge(cls, agent: int, src: int, dst: int, t: int) -> Constraint:
        return cls(int(agent), POSITIVE_EDGE, int(src), int(dst), int(t), int(t))

    @classmethod
    def length_max(cls, agent: int, goal: int, t: int) -> Constraint:
        return cls(int(agent), LENGTH_MAX, int(goal), -1, int(t), int(t))

    @classmethod
    def length_min(cls, agent: int, goal: int, t: int) -> Constraint:
        return cls(int(agent), LENGTH_MIN, int(goal), -1, int(t), int(t))

    def __repr__(self) -> str:
        hi = "inf" if self.t_hi >= INF_TIME else str(self.t_hi)
        return (f"Constraint({CONSTRAINT_KINDS[self.kind]}, agent={self.agent}, loc={self.loc}, "
                f"loc2={self.loc2}, t=[{self.t_lo}, {hi}])")


class Conflict(NamedTuple):
    """A conflict between agents ``a1`` and ``a2`` and the constraints of its two branches.

    Attributes:
        kind: one of the ``CONFLICT_*`` codes.
        a1, a2: the agents. For a target conflict ``a1`` is the agent that has finished at its
            goal ``loc1`` and ``a2`` the agent passing through it.
        loc1, loc2: the conflict's cells (``loc2`` is the other end of an edge conflict, -1 for
            vertex and target conflicts; reasoning techniques may use them for corners).
        t: the time step (arrival time for an edge conflict).
        cardinality: ``CARDINAL``, ``SEMI_CARDINAL``, ``NON_CARDINAL`` or ``UNKNOWN``.
        branch1, branch2: constraints added to the first and the second child.
    """

    kind: int
    a1: int
    a2: int
    loc1: int
    loc2: int
    t: int
    cardinality: int
    branch1: tuple[Constraint, ...]
    branch2: tuple[Constraint, ...]

    def __repr__(self) -> str:
        return (f"Conflict({CONFLICT_KINDS[self.kind]}, {CARDINALITY_NAMES[self.cardinality]}, "
                f"a1={self.a1}, a2={self.a2}, loc1={self.loc1}, loc2={self.loc2}, t={self.t})")


def standard_split(kind: int, a1: int, a2: int, loc1: int, loc2: int,
                   t: int) -> tuple[tuple[Constraint, ...], tuple[Constraint, ...]]:
    """The branches of plain CBS (Sharon et al. 2015).

    Vertex (and target) conflict at ``(loc1, t)``: each agent in turn is kept off the cell at
    ``t``. Edge conflict (``a1`` moves ``loc1 -> loc2``, ``a2`` the reverse, arriving at ``t``):
    each agent in turn is forbidden its move.
    """
    if kind == CONFLICT_EDGE:
        return ((Constraint.edge(a1, loc1, loc2, t),), (Constraint.edge(a2, loc2, loc1, t),))
    return ((Constraint.vertex(a1, loc1, t),), (Constraint.vertex(a2, loc1, t),))


def derived_rows(constraint: Constraint) -> list[tuple[int, int, int, int, int]]:
    """Rows that a global constraint of another agent imposes on every agent but its owner."""
    kind = constraint.kind
    if kind == POSITIVE:
        return [(VERTEX, constraint.loc, -1, constraint.t_lo, constraint.t_lo)]
    if kind == POSITIVE_EDGE:
        t = constraint.t_lo
        return [
            (VERTEX, constraint.loc, -1, t - 1, t - 1),
            (VERTEX, constraint.loc2, -1, t, t),
            (EDGE, constraint.loc2, constraint.loc, t, t),
        ]
    if kind == LENGTH_MAX:
        return [(VERTEX, constraint.loc, -1, constraint.t_lo, INF_TIME)]
    return []


def own_rows(constraint: Constraint) -> list[tuple[int, int, int, int, int]]:
    """Rows that a constraint imposes on its owner."""
    if constraint.kind == POSITIVE_EDGE:
        t = constraint.t_lo
        return [(POSITIVE, constraint.loc, -1, t - 1, t - 1),
                (POSITIVE, constraint.loc2, -1, t, t)]
    return [(constraint.kind, constraint.loc, constraint.loc2, constraint.t_lo, constraint.t_hi)]


def agent_constraint_rows(constraints: Iterable[Constraint], agent: int) -> np.ndarray:
    """The low-level ``(k, 5)`` int64 rows of ``agent`` from a collection of constraints."""
    rows: list[tuple[int, int, int, int, int]] = []
    for c in constraints:
        if c.agent == agent:
            rows.extend(own_rows(c))
        elif c.kind in GLOBAL_KINDS:
            rows.extend(derived_rows(c))
    if not rows:
        return np.zeros((0, 5), dtype=np.int64)
    return np.asarray(rows, dtype=np.int64)


def path_violates(path: np.ndarray, rows: np.ndarray) -> bool:
    """Whether a goal-terminated path (the agent stays at ``path[-1]`` forever) breaks any row."""
    last = len(path) - 1
    goal = int(path[-1])

    def at(t: int) -> int:
        return int(path[t]) if t <= last else goal

    for kind, loc, loc2, t_lo, t_hi in rows.tolist():
        if kind == VERTEX:
            if t_hi > last and goal == loc:
                return True
            if any(int(path[t]) == loc for t in range(max(t_lo, 0), min(t_hi, last) + 1)):
                return True
        elif kind == EDGE:
            if any(int(path[t - 1]) == loc and int(path[t]) == loc2
                   for t in range(max(t_lo, 1), min(t_hi, last) + 1)):
                return True
        elif kind == POSITIVE:
            if at(t_lo) != loc:
                return True
        elif (kind == LENGTH_MAX and last > t_lo) or (kind == LENGTH_MIN and last <= t_lo):
            return True
    return False
