"""PIBTPolicy: one PIBT step per env step, priorities kept across steps.

Each ``act`` reads the env's state (``env.unwrapped.instance()``: current cells and current
goals), builds distance-greedy preferences and runs the PIBT step kernel
(:mod:`mapf_env.planners.pibt`) once. The kernel's output has no vertex and no swap conflicts,
so the env executes every move exactly. Priorities follow PIBT (+1 per step away from the goal,
back to the initial fractional tie-breaker on the goal) and live per agent name for the whole
episode, which is what PIBT's progress argument needs and what lifelong operation needs: when an
agent's goal changes it simply gets new preferences (its distance row is refilled by BFS);
nothing is replanned.

Memory: compact distance rows shared by goal (:class:`~mapf_env.core.distance.GoalRows`: one
uint16 row per distinct goal on grids of at most 65,535 cells, a released row kept as a cache
until it is recycled, least recently released first), filled only for goals that have no row,
all of a step's fills in one numba call. ``needs_observations = False``: the policy never reads
observation windows.

Row budget (``fill_budget``): how many rows one step may fill.

* ``"auto"`` (the default): ``max(1, AUTO_FILL_CELLS // cells)`` rows (2**25 cells: 64 MiB of
  uint16 rows; 601 rows on the 55,760-cell warehouse-20-40-10-2-2, about 0.1 s of BFS plus, on
  this project's VM, about as much again for touching fresh memory). With fewer new goals in a
  step (every step of the package's tests, and of maps up to 33,554 cells with fewer than 1,000
  new goals per step) it is plain PIBT, move for move.
* ``"all"`` (or None): every row every step, plain PIBT at any scale (4,000 agents on the map
  above: a first step of about 2 s).
* an integer ``k``: at most ``k`` rows.

Goals that need a row beyond the budget are taken in agent order. An agent still waiting for its
row ranks its moves by the Manhattan distance from each neighbour cell to its goal (PIBT's
random tie-break below it, the same noise draw as plain PIBT), reads an all-zero row in the swap
test (it starts no swap), and keeps counting as away from its goal, so its priority rises until
its row is filled, ``ceil(new goals / k)`` steps later at most; its initial tie-breaker
(distance / cells) is added then.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded

from mapf_env.core.distance import GoalRows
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

__all__ = ["AUTO_FILL_CELLS", "PIBTPolicy", "current_instance"]

#: Cells of distance rows that ``fill_budget="auto"`` fills per step at most (2**25).
AUTO_FILL_CELLS = 1 << 25


class PIBTPolicy:
    """PIBT as a one-step policy for the env loop.

    Args:
        swap: lacam3's swap operation (default True, as the PIBT planner).
        seed: tie-breaking seed for every episode; None takes the episode seed of :meth:`reset`.
        name: label in records and plots.
        fill_budget: rows filled per step at most: ``"auto"`` (default), ``"all"``/None
            (unbounded) or an int >= 1 (module docstring).
    """

    needs_observations = False

    def __init__(self, *, swap: bool = True, seed: int | None = None,
                 name: str | None = None, fill_budget: int | str | None = "auto") -> None:
        self.fill_budget = _budget(fill_budget)
        self.swap = bool(swap)
        self.seed = seed
        self.name = name or ("pibt" if swap else "pibt:swap=false")
        self.last_info = None
        self._rng = np.random.default_rng(seed)
        self._agents: list[str] = []
        self._index: dict[str, int] = {}
        self._dist: GoalRows | None = None
        self._priorities = np.zeros(0, dtype=np.float64)
        self._grid: Any = None
        self._scratch: PIBTScratch | None = None
        self._fresh = np.zeros(0, dtype=bool)
        self._max_fills: int | None = None

    def reset(self, env: Any, seed: int | None = None) -> None:
        """Forget priorities and distance rows; reseed the tie-breaking."""
        self._rng = np.random.default_rng(self.seed if self.seed is not None else seed)
        self._agents = []
        self._index = {}
        self._grid = None
        self.prepare(env)

    def prepare(self, env: Any) -> None:
        """Per-episode setup that no decision depends on, run by :meth:`reset` (after the
        env's reset): the distance rows of the agents' current goals when the first step's
        fill budget would fill them all anyway (so the moves are the same as without it; with
        more new goals than the budget nothing is filled here)."""
        if current_instance(env) is None:
            return
        instance, _, rows = self._live(env)
        if self._dist is None:   # subclasses with another store (lanes) set none
            return
        goals = np.unique(np.asarray(instance.goals))
        if self._max_fills is None or goals.size <= self._max_fills:
            self._dist.update(rows, instance.goals, None)

    def _setup_agents(self, env: Any, instance: Any) -> int:
        """Per-agent state for a new map (agents, their rows, priorities); returns their count.
        Shared by subclasses with another cost-to-go store (``LanePIBTPolicy``)."""
        self._agents = list(env.unwrapped.possible_agents)
        self._index = {a: i for i, a in enumerate(self._agents)}
        self._grid = instance.grid
        n = len(self._agents)
        self._priorities = np.zeros(n, dtype=np.float64)
        self._fresh = np.ones(n, dtype=bool)
        return n

    def _setup(self, env: Any, instance: Any) -> None:
        n = self._setup_agents(env, instance)
        self._dist = GoalRows(instance.grid.neighbors, n)
        budget = self.fill_budget
        self._max_fills = (max(1, AUTO_FILL_CELLS // instance.grid.num_cells)
                           if isinstance(budget, str) else budget)

    def _refresh(self, rows: np.ndarray, goals: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Distance rows and initial priorities for agents whose goal changed; returns the row
        each agent ranks its moves by (its goal's, or the zero row while it waits for it)."""
        assert self._dist is not None
        use, _ = self._dist.update(rows, goals, self._max_fills)
        # an agent's first step with a row (filled now, at reset by prepare, or earlier)
        fresh = np.flatnonzero(self._fresh[rows] & (use >= 0))
        if fresh.size:  # PIBT's initial tie-breaker: distance / cells
            d = self._dist.lookup(use[fresh], cells[fresh])
            # + what it gained while waiting for its row (0 when it did not wait)
            self._priorities[rows[fresh]] += init_priorities(d, self._grid.num_cells)
            self._fresh[rows[fresh]] = False
        use[use < 0] = self._dist.zero_row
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
        waiting = np.flatnonzero(dist_rows == self._dist.zero_row)
        if waiting.size:   # no row yet: Manhattan distance, below it the same noise
            nxt = self._grid.neighbors[np.asarray(cells)[waiting]].astype(np.int64)
            goal = np.asarray(goals, dtype=np.int64)[waiting, None]
            width = self._grid.width
            manhattan = (np.abs(nxt // width - goal // width)
                         + np.abs(nxt % width - goal % width))
            prefs[waiting] -= manhattan   # walls stay -inf
        return prefs, self._dist, dist_rows

    def _live(self, env: Any) -> tuple[Any, list[str], np.ndarray]:
        """The env's current instance, its agents and their rows in this policy's tables (set
        up again when the map changed)."""
        instance = env.unwrapped.instance()
        if self._grid is None or instance.grid is not self._grid:
            self._setup(env, instance)
        agents = instance_agents(env, instance)
        rows = np.fromiter((self._index[a] for a in agents), dtype=np.int32, count=len(agents))
        return instance, agents, rows

    def _step_priorities(self, rows: np.ndarray, on_goal: np.ndarray) -> np.ndarray:
        """PIBT's priority update for this step (kept per agent over the episode)."""
        priorities = self._priorities[rows]
        update_priorities(priorities, on_goal)
        self._priorities[rows] = priorities
        return priorities

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        """One action per agent in ``observations`` (agents no longer on the map wait)."""
        instance, agents, rows = self._live(env)
        cells = instance.starts
        prefs, goal_dist, dist_rows = self._rank(rows, cells, instance.goals)
        priorities = self._step_priorities(rows, cells == instance.goals)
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



def current_instance(env: Any) -> Any:
    """The env's current instance, None before its first reset (a policy may be reset first;
    then its :meth:`~PIBTPolicy.prepare` has nothing to read and the first step does it all)."""
    try:
        return env.unwrapped.instance()
    except ResetNeeded:
        return None


def _budget(fill_budget: Any) -> int | str | None:
    """``fill_budget`` checked: ``"auto"``, None (``"all"``) or an int >= 1."""
    if fill_budget is None or (isinstance(fill_budget, str) and fill_budget.lower() == "all"):
        return None
    if isinstance(fill_budget, str) and fill_budget.lower() == "auto":
        return "auto"
    if isinstance(fill_budget, bool) or not isinstance(fill_budget, (int, np.integer)) \
            or int(fill_budget) < 1:
        raise MapfEnvError(f"expected fill_budget 'auto', 'all' or an int >= 1, "
                           f"found {fill_budget!r}")
    return int(fill_budget)
