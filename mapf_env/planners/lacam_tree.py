"""LaCAM's search tree: per-node storage and the three small kernels over configurations
(edge cost, heuristic, lacam3's dynamic priorities). Used by :mod:`mapf_env.planners.lacam`."""

from __future__ import annotations

from collections import deque

import numba as nb
import numpy as np

__all__ = ["SearchTree", "child_priorities", "edge_cost", "heuristic"]


@nb.njit(cache=True, nogil=True)
def edge_cost(a, b, goals):
    """Sum of loss of the transition ``a -> b``: agents not on their goal in both."""
    c = 0
    for i in range(goals.shape[0]):
        if a[i] != goals[i] or b[i] != goals[i]:
            c += 1
    return c


@nb.njit(cache=True, nogil=True)
def heuristic(cfg, dist):
    h = 0
    for i in range(cfg.shape[0]):
        h += dist[i, cfg[i]]
    return h


@nb.njit(cache=True, nogil=True)
def child_priorities(parent, cfg, dist, out):
    """lacam3's dynamic priorities: +1 away from the goal, fractional part on it."""
    for i in range(cfg.shape[0]):
        if dist[i, cfg[i]] != 0:
            out[i] = parent[i] + 1.0
        else:
            out[i] = parent[i] - np.floor(parent[i])


class SearchTree:
    """Growable per-node storage: configurations, priorities, g/h, parents, neighbours and
    constraint queues."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.configs = np.empty((64, n), dtype=np.int32)
        self.prios = np.empty((64, n), dtype=np.float64)
        self.parent: list[int] = []
        self.g: list[int] = []
        self.h: list[int] = []
        self.neighbors: list[set[int]] = []
        self.ll: list[deque] = []
        self.order: list[np.ndarray | None] = []

    def __len__(self) -> int:
        return len(self.g)

    def add(self, cfg: np.ndarray, prios: np.ndarray, parent: int, g: int, h: int) -> int:
        k = len(self.g)
        if k >= self.configs.shape[0]:
            self.configs = np.concatenate([self.configs, np.empty_like(self.configs)])
            self.prios = np.concatenate([self.prios, np.empty_like(self.prios)])
        self.configs[k] = cfg
        self.prios[k] = prios
        self.parent.append(parent)
        self.g.append(g)
        self.h.append(h)
        self.neighbors.append(set() if parent < 0 else {parent})
        if parent >= 0:
            self.neighbors[parent].add(k)
        self.ll.append(deque([((), ())]))
        self.order.append(None)
        return k

    def f(self, k: int) -> int:
        return self.g[k] + self.h[k]
