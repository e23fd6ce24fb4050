"""Large neighbourhood search on a solution (MAPF-LNS: Li, Chen, Harabor, Stuckey and Koenig,
IJCAI 2021; lacam3's "iterative refinement"), minimising the package's sum of costs.

One step removes the paths of a few agents (the neighbourhood), replans them one after another
in random order with SIPP (:mod:`mapf_env.planners.sipp`) against every other path as a hard
obstacle (agents resting on their goals included), and keeps the new paths only when their sum of
costs is lower; otherwise the old paths return. Every accepted state is therefore a valid
solution whose SOC never increases.

Neighbourhoods, alternated at random:

* *blocking*: a delayed agent (cost above its shortest path; drawn with probability proportional
  to the delay) together with agents whose current paths collide with one of its shortest
  single-agent paths - the agents that keep it from going straight;
* *random*: agents drawn uniformly.

Used by :class:`~mapf_env.planners.lacam.LaCAM` in anytime mode; it works on any solution.
"""

from __future__ import annotations

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.planners.reservation import ROLE_HARD, ROLE_IGNORE, PathTable
from mapf_env.planners.sipp import SIPP

__all__ = ["LNSRefiner"]


class LNSRefiner:
    """Improve a solution step by step (module docstring).

    Args:
        instance: the instance.
        paths: a valid solution (one path per agent, no trailing waits needed).
        rng: randomness of neighbourhoods and orders.
        size: agents per neighbourhood.
        max_nodes: SIPP node budget per call.
    """

    def __init__(self, instance: Instance, paths: list[np.ndarray], rng: np.random.Generator,
                 *, size: int = 8, max_nodes: int = 200_000) -> None:
        self.instance = instance
        self.rng = rng
        self.size = max(1, int(size))
        self.max_nodes = int(max_nodes)
        self.sipp = SIPP(instance, max_nodes=self.max_nodes)
        self.dist = instance.heuristics()
        self.shortest = instance.shortest_path_lengths()
        n = instance.num_agents
        self.table = PathTable(instance.grid.num_cells, n,
                               capacity=4 * sum(len(p) for p in paths) + 1024)
        self.role = np.full(n, ROLE_HARD, dtype=np.int8)
        self.paths: list[np.ndarray] = []
        self.costs = np.zeros(n, dtype=np.int64)
        self.reset(paths)
        self.steps = 0
        self.accepted = 0
        self._straight: dict[int, np.ndarray] = {}  # per agent, computed once (it never changes)

    def reset(self, paths: list[np.ndarray]) -> None:
        """Start from another solution."""
        self.paths = [np.ascontiguousarray(p, dtype=np.int32) for p in paths]
        self.costs = np.array([len(p) - 1 for p in self.paths], dtype=np.int64)
        self.table.sync(self.paths)

    @property
    def sum_of_costs(self) -> int:
        return int(self.costs.sum())

    def _straight_path(self, agent: int) -> np.ndarray:
        """A shortest path ignoring everybody (steepest descent of the distance table)."""
        cached = self._straight.get(agent)
        if cached is not None:
            return cached
        nb = self.instance.grid.neighbors
        dist = self.dist[agent]
        cell = int(self.instance.starts[agent])
        out = [cell]
        while dist[cell] > 0:
            row = nb[cell, 1:]
            row = row[row >= 0]
            cell = int(row[np.argmin(dist[row])])
            out.append(cell)
        path = np.array(out, dtype=np.int32)
        self._straight[agent] = path
        return path

    def _neighbourhood(self) -> np.ndarray:
        n = self.instance.num_agents
        k = min(self.size, n)
        delay = self.costs - self.shortest
        if self.rng.random() < 0.5 and delay.sum() > 0:
            a = int(self.rng.choice(n, p=delay / delay.sum()))
            mask = np.ones(n, dtype=np.bool_)
            mask[a] = False
            blockers = self.table.colliding(self._straight_path(a), mask)
            chosen = [a] + [int(b) for b in self.rng.permutation(blockers)[: k - 1]]
            if len(chosen) < k:
                rest = np.setdiff1d(np.arange(n), chosen)
                chosen += [int(b) for b in self.rng.choice(rest, k - len(chosen),
                                                           replace=False)]
            return np.array(chosen, dtype=np.int64)
        return self.rng.choice(n, k, replace=False)

    def step(self, deadline: float) -> bool:
        """One destroy-and-repair step; True when it lowered the sum of costs. ``deadline`` is
        an absolute ``time.perf_counter`` value (SIPP stops at it; the step is then undone)."""
        self.steps += 1
        agents = self._neighbourhood()
        old = {int(a): self.paths[a] for a in agents}
        old_cost = int(self.costs[agents].sum())
        for a in agents:
            self.table.set_path(int(a), None)
            self.role[a] = ROLE_IGNORE
        new: dict[int, np.ndarray] = {}
        ok = True
        for a in self.rng.permutation(agents).tolist():
            result = self.sipp.plan(a, self.table, self.role, deadline=deadline)
            path = result.path
            if path is None:
                ok = False
                break
            new[a] = path
            self.table.set_path(a, path)
            self.role[a] = ROLE_HARD
            if sum(len(p) - 1 for p in new.values()) >= old_cost:
                ok = False  # already no better: stop early
                break
        if ok and sum(len(p) - 1 for p in new.values()) < old_cost:
            for a, path in new.items():
                self.paths[a] = path
                self.costs[a] = len(path) - 1
            self.accepted += 1
            return True
        for a, path in old.items():
            self.table.set_path(a, path)
            self.role[a] = ROLE_HARD
        return False
