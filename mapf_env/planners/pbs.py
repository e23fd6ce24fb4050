"""Priority-based search (PBS; Ma, Harabor, Stuckey, Li and Koenig, AAAI 2019).

PBS searches the space of *partial priority orderings*. A node of the priority tree holds a set of
pairs "``j`` has higher priority than ``i``" (a DAG), and one path per agent such that every agent
avoids all agents of higher priority (transitively). The root has no priorities: every agent takes
a shortest path, preferring few collisions with the agents planned before it. Expanding a node
picks one collision between agents ``i`` and ``j`` (no priority between them yet) and creates two
children, one with ``i`` below ``j`` and one with ``j`` below ``i``. In a child, the newly lowered
agent - and every agent below it that collides with an agent now above it - is replanned with SIPP
against all its higher-priority agents (the others' paths serve as a conflict-avoidance table);
then every lower-priority agent whose path collides with a replanned agent is replanned too, in
topological order of the priorities. A child in which some agent has no path is discarded. The
search is depth-first: of the two children, the one with the smaller sum of costs is expanded
first. Every node's collision list is exactly the set of colliding pairs, none of them ordered.

Conflict choice and node order follow the authors' C++ code (github.com/Jiaoyang-Li/PBS): the
collisions of a node are kept in a list; the root lists all colliding pairs in agent order, and
every replanned agent appends its new collisions; PBS expands the *last* one (option
``conflict_selection="latest"``). ``"earliest"`` picks the collision that happens first in time;
``"first"`` the front of the list (the oldest collision still unresolved), as the PBS inside the
authors' RHCR code (``PBS::choose_conflict``, also in POGEMA-benchmark's copy) does.

Completeness and status semantics: PBS is incomplete - some solvable instances have no solution
that a (partial) priority ordering reaches, e.g. two agents that must make room for each other.
``status == "infeasible"`` therefore means *the priority tree was exhausted without a solution*
(``stats.extra["proof"]`` is ``"priority tree exhausted"``), not that the instance has no
solution. ``"timeout"`` and ``"node_limit"`` mean the search stopped early.

Statistics: ``hl_generated`` counts priority-tree nodes created (root included, discarded children
excluded), ``hl_expanded`` the nodes popped from the depth-first stack (the solution node
included, as in the C++ code); ``ll_*`` are SIPP node counts summed over ``ll_calls`` SIPP calls.
``phase_s``: ``path_finding`` (all SIPP calls), ``conflicts`` (collision detection),
``high_level`` (the rest), and ``root`` (building the root, overlapping the first two).
``lower_bound`` is the sum of single-agent shortest path lengths.

Implementation: the high level is Python (profiling shows SIPP dominates); priorities are kept
transitively closed as Python-int bitmasks, and the current paths live in one
:class:`~mapf_env.planners.reservation.PathTable` that is re-synchronised (only the agents whose
path object changed) before each SIPP call.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult, Status
from mapf_env.planners.reservation import ROLE_HARD, ROLE_IGNORE, ROLE_SOFT, PathTable
from mapf_env.planners.sipp import SIPP, SippResult
from mapf_env.planners.sipp_chain import ChainSIPP

__all__ = ["PBS"]

_SELECTIONS = ("latest", "earliest", "first")


class PBS:
    """Priority-based search with a SIPP low level.

    Args:
        conflict_selection: ``"latest"`` (the collision found last, as the C++ code) or
            ``"earliest"`` (the one earliest in time) or ``"first"`` (the oldest in the list).
        max_hl_nodes: expand at most this many priority-tree nodes, then stop with
            ``"node_limit"`` (None: no limit besides time).
        max_ll_nodes: generated-node budget of each SIPP call (bounds memory).
        window: None (classic PBS), or ``w >= 1``: resolve collisions only at steps ``t <= w``
            (windowed PBS, the planner of RHCR, :mod:`mapf_env.planners.rhcr`): higher-priority
            paths are avoided only within the window, and a node with no collision at
            ``t <= w`` is a solution. Paths still run to the goals.

    ``solve`` is deterministic: ``seed`` is accepted for the planner protocol and not used.
    """

    name = "pbs"

    def __init__(self, *, conflict_selection: str = "latest", max_hl_nodes: int | None = None,
                 max_ll_nodes: int = 10_000_000, window: int | None = None) -> None:
        if conflict_selection not in _SELECTIONS:
            raise PlannerError(f"expected conflict_selection in {_SELECTIONS}, "
                               f"found {conflict_selection!r}")
        if max_hl_nodes is not None and int(max_hl_nodes) < 1:
            raise PlannerError(f"expected max_hl_nodes >= 1 or None, found {max_hl_nodes}")
        if int(max_ll_nodes) < 1:
            raise PlannerError(f"expected max_ll_nodes >= 1, found {max_ll_nodes}")
        self.conflict_selection = conflict_selection
        self.max_hl_nodes = None if max_hl_nodes is None else int(max_hl_nodes)
        self.max_ll_nodes = int(max_ll_nodes)
        if window is not None and (isinstance(window, bool) or int(window) < 1):
            raise PlannerError(f"expected window >= 1 or None, found {window!r}")
        self.window = None if window is None else int(window)

    def __repr__(self) -> str:
        return (f"PBS(conflict_selection={self.conflict_selection!r}, "
                f"max_hl_nodes={self.max_hl_nodes}, max_ll_nodes={self.max_ll_nodes})")

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Find collision-free paths; see the module docstring for the status semantics."""
        if not time_limit > 0:
            raise PlannerError(f"expected time_limit > 0 seconds, found {time_limit}")
        return _Search(self, instance, Deadline(time_limit)).run()

    def _solve_with(self, instance: Instance, low_level: SIPP | ChainSIPP, *,
                    time_limit: float) -> PlanResult:
        """``solve`` with a given single-agent search (RHCR's goal sequences)."""
        if not time_limit > 0:
            raise PlannerError(f"expected time_limit > 0 seconds, found {time_limit}")
        return _Search(self, instance, Deadline(time_limit), low_level).run()


@dataclass(eq=False)
class _Node:
    """A priority-tree node. ``paths``/``conflicts``/``order`` are dropped once it is expanded."""

    paths: list[np.ndarray] | None
    conflicts: list[tuple[int, int]] | None
    order: _Order | None
    cost: int
    depth: int = 0

    def live(self) -> tuple[list[np.ndarray], list[tuple[int, int]], _Order]:
        """``(paths, conflicts, order)`` of a node not yet expanded."""
        assert self.paths is not None and self.conflicts is not None and self.order is not None, \
            "an expanded node has dropped its paths"
        return self.paths, self.conflicts, self.order


class _Failed(Exception):
    """A SIPP call stopped the whole search (timeout or node budget)."""

    def __init__(self, status: Status) -> None:
        super().__init__(status)
        self.status: Status = status


class _Order:
    """A partial priority order, transitively closed, as Python-int bitmasks.

    Bit ``j`` of ``above[i]`` is set iff agent ``j`` has (transitively) higher priority than agent
    ``i``; ``below`` is the transpose. Adding a pair touches only the agents it orders.
    """

    __slots__ = ("above", "below")

    def __init__(self, above: list[int], below: list[int]) -> None:
        self.above = above
        self.below = below

    @classmethod
    def empty(cls, num_agents: int) -> _Order:
        return cls([0] * num_agents, [0] * num_agents)

    def with_pair(self, low: int, high: int) -> _Order:
        """A copy with "``low`` below ``high``" added (and everything it implies)."""
        assert not (self.above[high] >> low) & 1, "the priorities must stay acyclic"
        above, below = list(self.above), list(self.below)
        raised = above[high] | (1 << high)  # now above low and all agents below low
        lowered = below[low] | (1 << low)  # now below high and all agents above high
        for agent in _bits(lowered):
            above[agent] |= raised
        for agent in _bits(raised):
            below[agent] |= lowered
        return _Order(above, below)

    def rank(self, agent: int) -> tuple[int, int]:
        """A topological key: agents above ``agent`` have strictly fewer agents above them."""
        return (self.above[agent].bit_count(), agent)


def _bits(mask: int):
    """Indices of the set bits of ``mask``, ascending."""
    while mask:
        lowest = mask & -mask
        yield lowest.bit_length() - 1
        mask ^= lowest


def _mask_array(mask: int, size: int) -> np.ndarray:
    """A bool array with ``out[k] = bit k of mask``."""
    raw = np.frombuffer(mask.to_bytes((size + 7) // 8, "little"), dtype=np.uint8)
    return np.unpackbits(raw, count=size, bitorder="little").astype(np.bool_)


class _Search:
    def __init__(self, planner: PBS, instance: Instance, deadline: Deadline,
                 low_level: SIPP | ChainSIPP | None = None) -> None:
        self.planner = planner
        self.instance = instance
        self.deadline = deadline
        self.num_agents = instance.num_agents
        self.sipp = low_level or SIPP(instance, max_nodes=planner.max_ll_nodes)
        self.table = PathTable(instance.grid.num_cells, self.num_agents,
                               capacity=4 * int(instance.shortest_path_lengths().sum()) + 1024,
                               window=planner.window)
        self.stats = PlannerStats(algorithm=str(planner.name))
        self.time_sipp = 0.0
        self.time_conflicts = 0.0

    # -- low level ------------------------------------------------------------------------------
    def _plan(self, agent: int, role: np.ndarray) -> SippResult:
        started = time.perf_counter()
        # SIPP looks at the deadline (and its cancel scope) before it starts and between chunks
        result = self.sipp.plan(agent, self.table, role, deadline=self.deadline)
        self.time_sipp += time.perf_counter() - started
        self.stats.ll_calls += 1
        self.stats.ll_generated += result.generated
        self.stats.ll_expanded += result.expanded
        if result.status == "timeout":
            raise _Failed("timeout")
        if result.status == "node_limit":
            raise _Failed("node_limit")
        return result

    # -- high level ----------------------------------------------------------------------------
    def _root(self) -> _Node:
        paths: list[np.ndarray] = []
        role = np.full(self.num_agents, ROLE_IGNORE, dtype=np.int8)
        for agent in range(self.num_agents):
            # no priorities yet: agents planned earlier are only avoided where it costs nothing
            result = self._plan(agent, role)
            assert result.path is not None, "a single agent without obstacles always has a path"
            paths.append(result.path)
            self.table.set_path(agent, result.path)
            role[agent] = ROLE_SOFT
        started = time.perf_counter()
        conflicts = self.table.colliding_pairs()
        self.time_conflicts += time.perf_counter() - started
        self.stats.extra["root_conflicts"] = len(conflicts)
        return _Node(paths, conflicts, _Order.empty(self.num_agents), _cost(paths))

    def _child(self, parent: _Node, low: int, high: int) -> _Node | None:
        """Add "``low`` below ``high``" and replan; None if some agent has no path."""
        parent_paths, parent_conflicts, parent_order = parent.live()
        order = parent_order.with_pair(low, high)
        paths = list(parent_paths)
        cost = parent.cost
        conflicts = list(parent_conflicts)
        queued = self._newly_ordered(order, low, high, conflicts)
        queue = [order.rank(a) for a in queued]
        heapq.heapify(queue)
        while queue:
            _, agent = heapq.heappop(queue)
            queued.discard(agent)
            role = np.full(self.num_agents, ROLE_SOFT, dtype=np.int8)
            role[_mask_array(order.above[agent], self.num_agents)] = ROLE_HARD
            role[agent] = ROLE_IGNORE
            self.table.sync(paths)
            result = self._plan(agent, role)
            if result.path is None:
                return None
            cost += len(result.path) - len(paths[agent])
            paths[agent] = result.path
            started = time.perf_counter()
            conflicts = [c for c in conflicts if agent not in c]
            mask = role == ROLE_SOFT  # neither the agent itself nor its higher-priority agents
            mask[list(queued)] = False
            lower = order.below[agent]
            for other in self.table.colliding(result.path, mask).tolist():
                conflicts.append((agent, other))
                if (lower >> other) & 1:
                    heapq.heappush(queue, order.rank(other))
                    queued.add(other)
            self.time_conflicts += time.perf_counter() - started
        self.stats.hl_generated += 1
        return _Node(paths, conflicts, order, cost, parent.depth + 1)

    @staticmethod
    def _newly_ordered(order: _Order, low: int, high: int,
                       conflicts: list[tuple[int, int]]) -> set[int]:
        """The agents to replan first: ``low``, and every agent at or below ``low`` whose
        recorded collision partner is now (transitively) above it.

        Invariant: a node's conflict list only holds pairs without a priority between them. The
        new pair orders every agent at or below ``low`` under every agent at or above ``high``;
        collisions between such agents must be repaired too (the C++ code only repairs the
        collisions of agents it replans, and can later pick a conflict between agents that
        already have a priority, creating a cycle).
        """
        below = order.below[low] | (1 << low)
        above = order.above[high] | (1 << high)
        replan = {low}
        for a, b in conflicts:
            if (below >> a) & 1 and (above >> b) & 1:
                replan.add(a)
            elif (below >> b) & 1 and (above >> a) & 1:
                replan.add(b)
        return replan

    def _choose(self, node: _Node) -> tuple[int, int]:
        paths, conflicts, _ = node.live()
        if self.planner.conflict_selection == "latest":
            return conflicts[-1]
        if self.planner.conflict_selection == "first":
            return conflicts[0]
        return min(conflicts, key=lambda c: _first_collision(paths[c[0]], paths[c[1]]))

    def run(self) -> PlanResult:
        stats = self.stats
        stats.lower_bound = int(self.instance.shortest_path_lengths().sum())
        status: Status = "infeasible"
        solution: _Node | None = None
        try:
            started = time.perf_counter()
            root = self._root()
            stats.phase_s["root"] = time.perf_counter() - started
            stats.hl_generated = 1
            stats.extra["root_soc"] = root.cost
            stack = [root]
            while stack:
                node = stack.pop()
                stats.hl_expanded += 1
                if not node.conflicts:
                    status, solution = "solved", node
                    break
                if self.deadline.expired():
                    status = "timeout"
                    break
                if (self.planner.max_hl_nodes is not None
                        and stats.hl_expanded > self.planner.max_hl_nodes):
                    status = "node_limit"
                    break
                a, b = self._choose(node)
                first = self._child(node, a, b)
                second = self._child(node, b, a)
                node.paths = node.conflicts = node.order = None  # the children have their own
                # depth first; the cheaper child on top (ties: the second child, as the C++ code)
                children = [c for c in (first, second) if c is not None]
                if first is not None and second is not None and first.cost < second.cost:
                    children.reverse()
                stack.extend(children)
        except _Failed as stop:
            status = stop.status
        return self._result(status, solution)

    def _result(self, status: Status, solution: _Node | None) -> PlanResult:
        stats = self.stats
        stats.runtime_s = self.deadline.elapsed()
        stats.phase_s["path_finding"] = self.time_sipp
        stats.phase_s["conflicts"] = self.time_conflicts
        stats.phase_s["high_level"] = max(
            0.0, stats.runtime_s - self.time_sipp - self.time_conflicts)
        stats.extra["conflict_selection"] = self.planner.conflict_selection
        if self.planner.window is not None:
            stats.extra["window"] = self.planner.window
        if status == "infeasible":
            stats.extra["proof"] = "priority tree exhausted"
        if solution is None:
            return PlanResult(status, [], stats)
        paths = [np.asarray(p, dtype=np.int32) for p in solution.live()[0]]
        stats.sum_of_costs = _cost(paths)
        stats.makespan = max((len(p) - 1 for p in paths), default=0)
        stats.extra["depth"] = solution.depth
        return PlanResult("solved", paths, stats)


def _cost(paths: list[np.ndarray]) -> int:
    return sum(len(p) - 1 for p in paths)


def _first_collision(a: np.ndarray, b: np.ndarray) -> int:
    """Earliest step at which paths ``a`` and ``b`` collide (vertex or swap), goals held."""
    horizon = max(len(a), len(b))
    ext_a = np.concatenate([a, np.full(horizon - len(a), a[-1], dtype=a.dtype)])
    ext_b = np.concatenate([b, np.full(horizon - len(b), b[-1], dtype=b.dtype)])
    vertex = ext_a == ext_b
    swap = np.zeros(horizon, dtype=bool)
    swap[:-1] = (ext_a[:-1] == ext_b[1:]) & (ext_b[:-1] == ext_a[1:])
    hits = np.flatnonzero(vertex | swap)
    return int(hits[0]) if hits.size else horizon
