"""PIBTPolicy: one PIBT step per env step, priorities kept across steps.

Each ``act`` reads the env's state (``env.unwrapped.instance()``: current cells and current
goals), builds distance-greedy preferences and runs the PIBT step kernel
(:mod:`mapf_env.planners.pibt`) once. The kernel's output has no vertex and no swap conflicts,
so the env executes every move exactly. Priorities follow PIBT (+1 per step away from the goal,
back to the initial fractional tie-breaker on the goal) and live per agent name for the whole
episode, which is what PIBT's progress argument needs and what lifelong operation needs: when an
agent's goal changes it simply gets new preferences (its distance row is refilled by BFS);
nothing is replanned.

Memory: one compact distance row per agent (:class:`~mapf_env.core.distance.DistanceRows`,
``agents x cells`` uint16 on grids of at most 65,535 cells), refilled only for agents whose goal
changed, all of a step's changed rows in one numba call. ``needs_observations = False``: the
policy never reads observation windows.

Row budget (``fill_budget=k``, default None: unbounded): at most ``k`` rows are refilled in one
step, the agents with changed goals taken in agent order; an agent still waiting for its row
ranks its moves by a zero row (every move equally good, PIBT's random tie-break decides) and
keeps counting as away from its goal, so its priority rises until its row is filled, at most
``ceil(changed / k)`` steps later. At 4,000 agents the first step fills 4,000 rows (several
seconds); ``"pibt:fill_budget=500"`` spreads them over 8 steps. With the default every step
fills every changed row, which is plain PIBT.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mapf_env.core.distance import DistanceRows
from mapf_env.errors import MapfEnvError
from mapf_env.planners.pibt import (
    PIBTScratch,
    greedy_preferences,
    init_priorities,
    moves_to_actions,
    pibt_step,
    update_priorities,
)
from mapf_env.policies.base import instance_agents

__all__ = ["PIBTPolicy"]


class PIBTPolicy:
    """PIBT as a one-step policy for the env loop.

    Args:
        swap: lacam3's swap operation (default True, as the PIBT planner).
        seed: tie-breaking seed for every episode; None takes the episode seed of :meth:`reset`.
        name: label in records and plots.
        fill_budget: distance rows refilled per step at most (module docstring; None: all).
    """

    needs_observations = False

    def __init__(self, *, swap: bool = True, seed: int | None = None,
                 name: str | None = None, fill_budget: int | None = None) -> None:
        if fill_budget is not None and (isinstance(fill_budget, bool) or int(fill_budget) < 1):
            raise MapfEnvError(f"expected fill_budget >= 1 or None, found {fill_budget!r}")
        self.fill_budget = None if fill_budget is None else int(fill_budget)
        self.swap = bool(swap)
        self.seed = seed
        self.name = name or ("pibt" if swap else "pibt:swap=false")
        self.last_info = None
        self._rng = np.random.default_rng(seed)
        self._agents: list[str] = []
        self._index: dict[str, int] = {}
        self._dist: DistanceRows | None = None
        self._priorities = np.zeros(0, dtype=np.float64)
        self._grid: Any = None
        self._scratch: PIBTScratch | None = None
        self._fresh = np.zeros(0, dtype=bool)

    def reset(self, env: Any, seed: int | None = None) -> None:
        """Forget priorities and distance rows; reseed the tie-breaking."""
        self._rng = np.random.default_rng(self.seed if self.seed is not None else seed)
        self._agents = []
        self._index = {}
        self._grid = None

    def _setup(self, env: Any, instance: Any) -> None:
        base = env.unwrapped
        self._agents = list(base.possible_agents)
        self._index = {a: i for i, a in enumerate(self._agents)}
        self._grid = instance.grid
        n = len(self._agents)
        # slot n: the zero row of agents waiting for theirs (fill_budget)
        self._dist = DistanceRows(instance.grid.neighbors, n + 1)
        self._dist.table[n] = 0
        self._priorities = np.zeros(n, dtype=np.float64)
        self._fresh = np.ones(n, dtype=bool)

    def _refresh(self, rows: np.ndarray, goals: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Distance rows and initial priorities for agents whose goal changed; returns the row
        each agent ranks its moves by (its own, or the zero row while it waits for it)."""
        assert self._dist is not None
        use = rows
        stale = np.flatnonzero(self._dist.sources[rows] != goals)
        if self.fill_budget is not None and stale.size > self.fill_budget:
            waiting = stale[self.fill_budget:]
            keep = np.ones(rows.shape[0], dtype=bool)
            keep[waiting] = False
            changed = np.flatnonzero(keep)[self._dist.assign(goals[keep], rows[keep])]
            use = rows.copy()
            use[waiting] = self._dist.num_rows - 1
        else:
            changed = self._dist.assign(goals, rows)  # positions k whose slot rows[k] changed
        fresh = changed[self._fresh[rows[changed]]]
        if fresh.size:  # PIBT's initial tie-breaker: distance / cells
            slots = rows[fresh]
            d = self._dist.lookup(slots, cells[fresh])
            # + what it gained while waiting for its row (0 without a fill_budget)
            self._priorities[slots] += init_priorities(d, self._grid.num_cells)
            self._fresh[slots] = False
        return use

    def _rank(self, rows: np.ndarray, cells: np.ndarray,
              goals: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray]:
        """``(prefs, goal_dist, dist_rows)`` of this step: each agent's move preferences
        (``(N, 5)``, higher first) and the distance table PIBT's swap reads, with each agent's
        row in it (subclasses rank by another cost-to-go)."""
        dist_rows = self._refresh(rows, goals, cells)
        assert self._dist is not None
        prefs = greedy_preferences(self._grid.neighbors, cells, self._dist, dist_rows,
                                   rng=self._rng)
        return prefs, self._dist, dist_rows

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        """One action per agent in ``observations`` (agents no longer on the map wait)."""
        instance = env.unwrapped.instance()
        if self._grid is None or instance.grid is not self._grid:
            self._setup(env, instance)
        agents = instance_agents(env, instance)
        rows = np.fromiter((self._index[a] for a in agents), dtype=np.int32, count=len(agents))
        cells = instance.starts
        prefs, goal_dist, dist_rows = self._rank(rows, cells, instance.goals)
        priorities = self._priorities[rows]
        update_priorities(priorities, cells == instance.goals)
        self._priorities[rows] = priorities
        neighbors = instance.grid.neighbors
        if self._scratch is None or not self._scratch.fits(neighbors.shape[0], len(agents)):
            self._scratch = PIBTScratch(neighbors.shape[0], len(agents))
        nxt, _ = pibt_step(neighbors, cells, prefs, priorities, swap=self.swap,
                           goal_dist=goal_dist, dist_row=dist_rows, scratch=self._scratch)
        values = moves_to_actions(neighbors, cells, nxt).tolist()
        if list(observations) == agents:
            return dict(zip(agents, values, strict=True))
        row = {agent: i for i, agent in enumerate(agents)}
        return {agent: values[row[agent]] if agent in row else 0 for agent in observations}

