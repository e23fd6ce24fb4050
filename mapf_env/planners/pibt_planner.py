"""PIBT as a planner: repeat the PIBT step (:mod:`mapf_env.planners.pibt`) until every agent
stands on its goal at the same time.

Preferences are distance-greedy (BFS distance to the goal, ties broken by seeded noise, as in
pypibt and lacam3); priorities follow PIBT: initially distance / cells, +1 per step away from the
goal, reset to the fractional part on the goal. With ``swap=True`` (default: it solves every
first-N warehouse instance where plain PIBT livelocks, see docs/planners.md) lacam3's swap
operation runs in every step.

Status semantics: PIBT is incomplete. ``"solved"`` when all agents are on their goals;
``"node_limit"`` when ``max_steps`` steps passed first (``stats.extra["reason"] ==
"max_steps"``, ``stats.extra["at_goal"]`` counts the agents on their goals then), ``"timeout"``
at the time limit. It never reports ``"infeasible"``. ``hl_expanded`` counts steps.
"""

from __future__ import annotations

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult, strip_trailing_waits
from mapf_env.planners.pibt import (
    PIBTScratch,
    greedy_preferences,
    init_priorities,
    pibt_step,
    update_priorities,
)

__all__ = ["PIBTPlanner"]


class PIBTPlanner:
    """PIBT with distance-greedy preferences.

    Args:
        swap: lacam3's swap operation (default True).
        max_steps: step limit; None means ``max(1000, 4 * longest shortest path)``.

    Deterministic for a given ``seed`` (tie-breaking noise).
    """

    name = "pibt"

    def __init__(self, *, swap: bool = True, max_steps: int | None = None) -> None:
        if max_steps is not None and int(max_steps) < 1:
            raise PlannerError(f"expected max_steps >= 1 or None, found {max_steps}")
        self.swap = bool(swap)
        self.max_steps = None if max_steps is None else int(max_steps)

    def __repr__(self) -> str:
        return f"PIBTPlanner(swap={self.swap}, max_steps={self.max_steps})"

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Run PIBT steps (module docstring for statuses)."""
        if not time_limit > 0:
            raise PlannerError(f"expected time_limit > 0 seconds, found {time_limit}")
        deadline = Deadline(time_limit)
        stats = PlannerStats(algorithm="pibt")
        rng = np.random.default_rng(seed)
        grid = instance.grid
        n = instance.num_agents
        dist = instance.goal_distances()
        lengths = instance.shortest_path_lengths()
        stats.lower_bound = int(lengths.sum())
        limit = self.max_steps if self.max_steps is not None else max(
            1000, 4 * int(lengths.max(initial=0)))
        history = np.empty((min(limit, 256) + 1, n), dtype=np.int32)
        history[0] = instance.starts
        priorities = init_priorities(lengths, grid.num_cells)
        scratch = PIBTScratch(grid.num_cells, n)
        prefs = np.empty((n, 5), dtype=np.float64)
        goals = instance.goals
        status = "node_limit"
        t = 0
        while True:
            cells = history[t]
            at_goal = cells == goals
            if at_goal.all():
                status = "solved"
                break
            if t >= limit:
                break
            if (t & 15) == 0 and deadline.expired():
                status = "timeout"
                break
            update_priorities(priorities, at_goal)
            greedy_preferences(grid.neighbors, cells, dist, rng=rng, out=prefs)
            if t + 1 >= history.shape[0]:
                history = np.concatenate([history, np.empty_like(history)])
            pibt_step(grid.neighbors, cells, prefs, priorities, swap=self.swap, goal_dist=dist,
                      scratch=scratch, out=history[t + 1])
            t += 1
        stats.hl_expanded = stats.hl_generated = t
        stats.runtime_s = deadline.elapsed()
        stats.extra["steps"] = t
        stats.extra["at_goal"] = int((history[t] == goals).sum())
        if status != "solved":
            if status == "node_limit":
                stats.extra["reason"] = "max_steps"
            return PlanResult(status, [], stats)  # type: ignore[arg-type]
        paths = [strip_trailing_waits(history[: t + 1, i]) for i in range(n)]
        stats.sum_of_costs = int(sum(len(p) - 1 for p in paths))
        stats.makespan = int(max((len(p) - 1 for p in paths), default=0))
        return PlanResult("solved", paths, stats)
