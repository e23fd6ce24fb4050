"""Prioritized planning (Erdmann & Lozano-Perez 1987; Silver 2005): the simple baseline.

Agents are planned one after another in a total priority order; each agent takes a shortest path
(SIPP) that avoids all agents planned before it, which then stay fixed (including resting on their
goals forever). If some agent has no such path the attempt fails; with ``restarts=k`` up to ``k``
more attempts follow, each with a fresh random order drawn from the solve's ``seed``.

Orders: ``"given"`` (agent 0 first), ``"random"``, ``"shortest_first"`` / ``"longest_first"``
(by single-agent shortest path length, ties by agent id), or an explicit sequence of agent ids.

Status semantics: prioritized planning is incomplete. ``"infeasible"`` means *no tried order
succeeded* (``stats.extra["proof"]`` says so), not that the instance has no solution.
``hl_generated``/``hl_expanded`` count attempts (orders tried).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult, Status
from mapf_env.planners.reservation import ROLE_HARD, ROLE_IGNORE, PathTable
from mapf_env.planners.sipp import SIPP

__all__ = ["PrioritizedPlanner"]

ORDERS = ("given", "random", "shortest_first", "longest_first")


class PrioritizedPlanner:
    """Prioritized planning with a SIPP low level and optional random restarts.

    Args:
        order: one of :data:`ORDERS`, or a permutation of the agent ids.
        restarts: extra attempts with random orders after a failed one (0: a single attempt).
        max_ll_nodes: generated-node budget of each SIPP call.

    Deterministic for a given ``seed`` (used by ``order="random"`` and by restarts).
    """

    name = "pp"

    def __init__(self, *, order: str | Sequence[int] = "given", restarts: int = 0,
                 max_ll_nodes: int = 10_000_000) -> None:
        if isinstance(order, str):
            if order not in ORDERS:
                raise PlannerError(f"expected order in {ORDERS} or a sequence of agent ids, "
                                   f"found {order!r}")
            self.order: str | tuple[int, ...] = order
        else:
            self.order = tuple(int(a) for a in order)
        if int(restarts) < 0:
            raise PlannerError(f"expected restarts >= 0, found {restarts}")
        if int(max_ll_nodes) < 1:
            raise PlannerError(f"expected max_ll_nodes >= 1, found {max_ll_nodes}")
        self.restarts = int(restarts)
        self.max_ll_nodes = int(max_ll_nodes)

    def __repr__(self) -> str:
        order = self.order if isinstance(self.order, str) else "explicit"
        return f"PrioritizedPlanner(order={order!r}, restarts={self.restarts})"

    def initial_order(self, instance: Instance, rng: np.random.Generator) -> np.ndarray:
        """The first attempt's order (agent ids, highest priority first)."""
        n = instance.num_agents
        if not isinstance(self.order, str):
            order = np.asarray(self.order, dtype=np.int64)
            if order.shape != (n,) or not np.array_equal(np.sort(order), np.arange(n)):
                raise PlannerError(f"expected a permutation of the {n} agent ids as order, "
                                   f"found {list(self.order)[:10]}...")
            return order
        if self.order == "given":
            return np.arange(n)
        if self.order == "random":
            return rng.permutation(n)
        lengths = instance.shortest_path_lengths()
        key = lengths if self.order == "shortest_first" else -lengths
        return np.argsort(key, kind="stable")

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Plan the agents in order; see the module docstring for the status semantics."""
        if not time_limit > 0:
            raise PlannerError(f"expected time_limit > 0 seconds, found {time_limit}")
        deadline = Deadline(time_limit)
        rng = np.random.default_rng(seed)
        stats = PlannerStats(algorithm="pp")
        stats.lower_bound = int(instance.shortest_path_lengths().sum())
        sipp = SIPP(instance, max_nodes=self.max_ll_nodes)
        order = self.initial_order(instance, rng)
        status: Status = "infeasible"
        paths: list[np.ndarray] = []
        for attempt in range(self.restarts + 1):
            if attempt > 0:
                if deadline.expired():
                    status = "timeout"
                    break
                order = rng.permutation(instance.num_agents)
            stats.hl_generated += 1
            stats.hl_expanded += 1
            status, paths, failed = _attempt(instance, sipp, order, deadline, stats)
            if failed >= 0:
                stats.extra.setdefault("failed_agents", []).append(failed)
            if status != "infeasible":
                break
        stats.extra["attempts"] = stats.hl_expanded
        stats.runtime_s = deadline.elapsed()
        stats.phase_s["path_finding"] = stats.runtime_s
        if status != "solved":
            if status == "infeasible":
                stats.extra["proof"] = "no tried agent order succeeded"
            return PlanResult(status, [], stats)
        stats.sum_of_costs = sum(len(p) - 1 for p in paths)
        stats.makespan = max((len(p) - 1 for p in paths), default=0)
        stats.extra["order"] = [int(a) for a in order]
        return PlanResult("solved", paths, stats)


def _attempt(instance: Instance, sipp: SIPP, order: np.ndarray, deadline: Deadline,
             stats: PlannerStats) -> tuple[Status, list[np.ndarray], int]:
    """One pass in ``order``: ``(status, paths, failed agent or -1)``."""
    n = instance.num_agents
    table = PathTable(instance.grid.num_cells, n,
                      capacity=4 * int(instance.shortest_path_lengths().sum()) + 1024)
    role = np.full(n, ROLE_IGNORE, dtype=np.int8)
    paths: list[np.ndarray | None] = [None] * n
    for agent in order.tolist():
        result = sipp.plan(agent, table, role, deadline=deadline)   # looks at the deadline first
        stats.ll_calls += 1
        stats.ll_generated += result.generated
        stats.ll_expanded += result.expanded
        if result.status == "timeout":
            return "timeout", [], agent
        if result.status == "node_limit":
            return "node_limit", [], agent
        if result.path is None:
            return "infeasible", [], agent
        paths[agent] = result.path
        table.set_path(agent, result.path)
        role[agent] = ROLE_HARD
    return "solved", [p for p in paths if p is not None], -1   # every agent planned
