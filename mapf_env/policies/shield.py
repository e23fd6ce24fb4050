"""The collision shield: PIBT with a policy's own action preferences (CS-PIBT).

Veerapaneni et al. (ICAPS 2024, "Improving Learnt Local MAPF Policies with Heuristic Search")
run a learned one-step policy through PIBT: each agent's actions are tried in the order of the
policy's scores instead of by distance to the goal, and PIBT's priorities and priority
inheritance decide who yields. :class:`ShieldedPolicy` does exactly that with the PIBT step
kernel of :mod:`mapf_env.planners.pibt`:

* **Scores.** The wrapped policy implements :class:`ScoringPolicy`: ``action_scores(env,
  observations) -> (B, 5)`` for the agents in ``observations`` (in that order), higher =
  preferred, ``-inf`` = forbidden (moves into walls are forbidden whatever the scores say).
  Optionally ``heuristic_weight = w > 0`` ranks by ``log_softmax(scores) - w * d(cell)`` (``d``
  the distance of each move's cell to the agent's goal): with ``w`` large the distance ranks and
  the model breaks ties, with ``w`` small the model ranks and the distance breaks near-ties.
  ``fallback_after = k``: an agent off its goal whose distance to the goal has not reached a new
  minimum for ``k`` steps ranks by distance from then until it reaches its goal (the model only
  breaks ties among equally close cells). Waiting and oscillating both count as no progress, so
  a deadlock or livelock of the model's preferences turns back into PIBT's own dynamics.
  ``team_fallback_after = K``: the same test for the team. When the sum of the distances of
  all agents on the map to their goals has not reached a new minimum for ``K`` steps, every
  agent that was off its goal at some step since that minimum ranks by distance until its goal
  changes, and the count starts again. This catches what the agent's own count cannot: two agents that keep pushing
  each other off their goals each reach distance 0 every few steps, so neither ever stalls
  (measured on POGEMA's map, docs/rl.md). A goal change anywhere restarts the team's count.
* **Priorities** (as PIBT, kept per agent for the episode): initially ``d(start) / cells``; +1
  every step an agent is off its goal, back to the fractional part on its goal. The agent that
  has waited longest away from its goal decides first; when its chosen cell holds an agent
  that has not decided yet, that agent inherits the priority and moves away first, or the
  first one backtracks to its next preference.
* **Guide paths** (``guide=True``; default off): every agent gets a guide path (lacam3's
  "scatter", :mod:`mapf_env.policies.guide`) at the first step and whenever its goal changes;
  an agent standing on its guide path has its guide move raised after all of the above (the
  distance term and both fallbacks): to the top with ``guide_weight = inf`` (default), by
  ``guide_weight`` otherwise. Off the path the ranking is unchanged, so the fallbacks act on
  the agents off their paths. ``guide_release = R``: an agent that has not come closer to its
  goal than ever before for ``R`` steps loses its guide move until its goal changes.
* **Swap** (``swap=True``, default): lacam3's swap operation for head-on meetings in one-cell
  corridors (the kernel's docstring); it reads the agents' distances to their goals, which the
  shield keeps one BFS row per agent (refilled when a goal changes).

The result has no vertex and no swap conflict, so the env executes every proposed move exactly
(no move cancelled, no collision counted; tested against the env's step rule). With greedy
preferences the shield is the PIBT policy (:class:`GreedyScores`; tested step by step).
``last_info`` stays None; ``last_timing`` holds the seconds of the last scoring and shield call.
"""

from __future__ import annotations

import time
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mapf_env.core.distance import bfs_fill_rows
from mapf_env.planners.pibt import (
    PIBTScratch,
    greedy_preferences,
    init_priorities,
    moves_to_actions,
    pibt_step,
    update_priorities,
)
from mapf_env.policies.base import instance_agents, needs_observations, reset_policy
from mapf_env.policies.guide import GuidePaths, RollingGuidePaths, apply_guide, make_guide_paths
from mapf_env.policies.pibt import current_instance
from mapf_env.types import UNREACHABLE


@runtime_checkable
class ScoringPolicy(Protocol):
    """A policy that scores the five actions of each agent (module docstring)."""

    name: str

    def reset(self, env: Any, seed: int | None = None) -> None: ...

    def action_scores(self, env: Any, observations: dict[str, Any]) -> np.ndarray: ...


class GreedyScores:
    """Distance-greedy scores ``-(d(cell) + u)``, ``u`` seeded uniform noise in [0, 1): PIBT's
    own preferences as a :class:`ScoringPolicy` (the shield around it is plain PIBT)."""

    needs_observations = False

    def __init__(self, seed: int | None = None, name: str = "greedy") -> None:
        self.seed = seed
        self.name = name
        self._rng = np.random.default_rng(seed)

    def reset(self, env: Any, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(self.seed if self.seed is not None else seed)

    def action_scores(self, env: Any, observations: dict[str, Any]) -> np.ndarray:
        base = env.unwrapped
        grid = base.grid
        rows = np.fromiter((base.agent_index(a) for a in observations), dtype=np.int64,
                           count=len(observations))
        cells = base.positions[rows]
        dist = grid.distance_matrix(base.goals[rows])
        return greedy_preferences(grid.neighbors, cells, dist, rng=self._rng)


class ShieldedPolicy:
    """Run a :class:`ScoringPolicy` through the PIBT kernel (module docstring).

    Args:
        scorer: the policy whose scores rank each agent's actions.
        swap: lacam3's swap operation (default True).
        heuristic_weight: weight of the distance term added to the scores (default 0).
        fallback_after: with ``k > 0``, an agent off its goal that has not come closer to it
            than ever before for ``k`` steps ranks by distance (PIBT's own preferences, the
            scores only break ties) until it reaches its goal (default 0: never).
        team_fallback_after: with ``K > 0``, when the team's summed distance to go has not
            reached a new minimum for ``K`` steps, the agents off their goals in that time
            rank by distance until their goals change (default 0: never).
        guide: guide paths (module docstring; default False).
        guide_weight: how much an agent's guide move is raised (default inf: to the top).
        guide_margin: guide paths are at most this much longer than shortest (default 10).
        guide_release: an agent whose distance has not reached a new minimum for this many
            steps loses its guide move until its goal changes (default 0: never;
            :class:`~mapf_env.policies.guide.GuidePaths`).
        guide_budget: 0 (default): every guide path is planned in the step its goal changes;
            ``K >= 1``: shortest paths at once, then at most ``K`` Scatter searches per step
            refine them (:class:`~mapf_env.policies.guide.RollingGuidePaths`).
        guide_cells: with ``C >= 1`` (alone or with ``guide_budget``) no search starts in a
            step once that step expanded ``C`` cells per agent on the map.
        name: label in records; default ``"<scorer name>+shield"``.
    """

    def __init__(self, scorer: Any, *, swap: bool = True, heuristic_weight: float = 0.0,
                 fallback_after: int = 0, team_fallback_after: int = 0,
                 guide: bool = False, guide_weight: float = float("inf"),
                 guide_margin: int = 10, guide_release: int = 0, guide_budget: int = 0,
                 guide_cells: int = 0, name: str | None = None) -> None:
        self.scorer = scorer
        self.swap = bool(swap)
        self.heuristic_weight = float(heuristic_weight)
        self.fallback_after = int(fallback_after)
        self.team_fallback_after = int(team_fallback_after)
        self.guide = bool(guide)
        self.guide_weight = float(guide_weight)
        self.guide_margin = int(guide_margin)
        self.guide_release = int(guide_release)
        self.guide_budget = int(guide_budget)
        self.guide_cells = int(guide_cells)
        make_guide_paths(1, 1, budget=self.guide_budget, cells=self.guide_cells)   # checks
        self.guide_paths: GuidePaths | None = None
        base_name = str(getattr(scorer, "name", "policy"))
        self.name = name or f"{base_name.split(':')[0]}+shield" + ("" if swap else ":swap=false")
        self.needs_observations = needs_observations(scorer)
        self.last_info = None
        self.last_timing: dict[str, float] = {}
        self._grid: Any = None
        self._index: dict[str, int] = {}
        self._scratch: PIBTScratch | None = None
        self._rng = np.random.default_rng()
        self._seed: int | None = None

    @property
    def obs_radius(self) -> int:
        return int(getattr(self.scorer, "obs_radius", 5))

    def reset(self, env: Any, seed: int | None = None) -> None:
        reset_policy(self.scorer, env, seed)
        self._rng = np.random.default_rng(seed)
        self._seed = seed
        self._grid = None
        self.prepare(env)

    def _setup(self, env: Any, grid: Any) -> None:
        agents = list(env.unwrapped.possible_agents)
        self._index = {a: i for i, a in enumerate(agents)}
        self._grid = grid
        n = len(agents)
        self._goals = np.full(n, -1, dtype=np.int32)
        self._dist = np.empty((n, grid.num_cells), dtype=np.int32)
        self._queue = np.empty(grid.num_cells, dtype=np.int32)
        self._priorities = np.zeros(n, dtype=np.float64)
        self._fresh = np.ones(n, dtype=bool)
        self._best = np.full(n, np.iinfo(np.int64).max, dtype=np.int64)
        self._stalled = np.zeros(n, dtype=np.int64)
        self._fallen = np.zeros(n, dtype=bool)
        self._held = np.zeros(n, dtype=bool)
        self._strayed = np.zeros(n, dtype=bool)
        self._team_best = np.iinfo(np.int64).max
        self._team_stalled = 0
        self.guide_paths = (make_guide_paths(n, grid.num_cells, budget=self.guide_budget,
                                             cells=self.guide_cells,
                                             margin=self.guide_margin, seed=self._seed,
                                             release_after=self.guide_release)
                            if self.guide else None)

    def _refresh(self, rows: np.ndarray, goals: np.ndarray, cells: np.ndarray) -> None:
        """Distance rows and progress counts for the agents whose goal changed (one BFS call
        for all of them), and the initial priority of each agent seen for the first time."""
        changed = np.flatnonzero(self._goals[rows] != goals)
        if changed.size:  # the team's distance to go jumps: its progress is counted afresh
            self._team_best = np.iinfo(np.int64).max
            self._team_stalled = 0
            r = rows[changed].astype(np.int64)
            self._held[r] = False
            if self.fallback_after > 0:  # a new goal: progress is counted afresh
                self._best[r] = np.iinfo(np.int64).max
                self._stalled[r] = 0
                self._fallen[r] = False
            self._fill_rows(r, np.asarray(goals)[changed])
        fresh = np.flatnonzero(self._fresh[rows])
        if fresh.size:   # PIBT's initial tie-breaker, at the agent's first step
            r = rows[fresh]
            self._priorities[r] = init_priorities(self._dist[r, cells[fresh]],
                                                  self._grid.num_cells)
            self._fresh[r] = False

    def _fill_rows(self, rows: np.ndarray, goals: np.ndarray) -> None:
        """The distance rows of ``rows`` towards ``goals`` (one BFS call for all)."""
        bfs_fill_rows(self._grid.neighbors, np.asarray(goals, dtype=np.int64), rows,
                      self._dist, int(UNREACHABLE), self._queue)
        self._goals[rows] = goals

    def prepare(self, env: Any) -> None:
        """Per-episode setup that no decision depends on, run by :meth:`reset` (after the
        env's reset): the distance rows of the agents' current goals, the scorer's own (its
        ``prepare(env)``, e.g. a dense observer's rows), and with ``guide_budget`` the guide
        planner's memory. The moves are the same as without it (the first step fills only
        what is missing)."""
        instance = current_instance(env)
        if instance is None:
            return
        prepare = getattr(self.scorer, "prepare", None)
        if callable(prepare):
            prepare(env)
        if self._grid is None or instance.grid is not self._grid:
            self._setup(env, instance.grid)
        agents = instance_agents(env, instance)
        if not agents:
            return
        rows = np.fromiter((self._index[a] for a in agents), dtype=np.int32, count=len(agents))
        changed = np.flatnonzero(self._goals[rows] != instance.goals)
        if changed.size:
            self._fill_rows(rows[changed].astype(np.int64), np.asarray(instance.goals)[changed])
        if isinstance(self.guide_paths, RollingGuidePaths) and self.guide_paths.rolling is None:
            self.guide_paths.reserve(self._grid.neighbors, self._dist, rows, instance.starts)

    def _fallen_back(self, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """Which of ``rows`` rank by distance this step (module docstring: the agent's own
        stall count, sticky until its goal; the team's, sticky until the goal changes)."""
        d = self._dist[rows, cells].astype(np.int64)
        stuck = np.zeros(len(rows), dtype=bool)
        if self.fallback_after > 0:
            better = d < self._best[rows]
            self._best[rows] = np.minimum(d, self._best[rows])
            stalled = np.where(better | (d == 0), 0, self._stalled[rows] + 1)
            self._stalled[rows] = stalled
            # sticky: once an agent fell back it ranks by distance until it reaches its goal
            stuck = (stalled >= self.fallback_after) | (self._fallen[rows] & (d > 0))
            self._fallen[rows] = stuck
        if self.team_fallback_after > 0:
            total = int(d.sum())
            if total < self._team_best:
                self._team_best = total
                self._team_stalled = 0
                self._strayed[:] = False
            else:
                self._team_stalled += 1
            self._strayed[rows[d > 0]] = True
            if self._team_stalled >= self.team_fallback_after:
                # the team livelocks (an agent's own count misses agents that keep passing
                # over their goals): every agent that was off its goal during the stall
                # (not only now: a period-2 dance would hide one partner at every k-th step)
                # ranks by distance until its goal changes; the count starts again
                self._held |= self._strayed
                self._strayed[:] = False
                self._team_stalled = 0
            stuck |= self._held[rows]
        return stuck

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        """One action per agent in ``observations``; agents not on the map wait."""
        t0 = time.perf_counter()
        instance = env.unwrapped.instance()
        if self._grid is None or instance.grid is not self._grid:
            self._setup(env, instance.grid)
        agents = instance_agents(env, instance)
        if not agents:
            return {a: 0 for a in observations}
        rows = np.fromiter((self._index[a] for a in agents), dtype=np.int32, count=len(agents))
        cells = instance.starts
        self._refresh(rows, instance.goals, cells)
        if isinstance(self.guide_paths, RollingGuidePaths):
            self.guide_paths.begin_step()   # the scorer may update the guide first
        scores = np.array(self.scorer.action_scores(
            env, {a: observations.get(a) for a in agents}), dtype=np.float64)
        t1 = time.perf_counter()
        neighbors = instance.grid.neighbors
        scores[neighbors[cells] < 0] = -np.inf
        if self.heuristic_weight > 0:
            # log-probabilities, so that the weight means the same for every model
            top = scores.max(axis=1, keepdims=True)
            scores = scores - top - np.log(np.exp(scores - top).sum(axis=1, keepdims=True))
            scores = scores + self.heuristic_weight * greedy_preferences(
                neighbors, cells, self._dist, rows)
        stuck = self._fallen_back(rows, cells)
        if stuck.any():
            greedy = greedy_preferences(neighbors, cells[stuck], self._dist, rows[stuck])
            own = scores[stuck]
            finite = np.isfinite(own)
            span = np.where(finite, own, 0.0)
            span = span.max(axis=1, keepdims=True) - np.where(finite, own, np.inf).min(
                axis=1, keepdims=True)
            # the scores only order moves of equal distance: scaled into [0, 0.5], plus
            # PIBT's seeded tie-breaking noise in [0, 0.5) (a deterministic tie-break can
            # cycle forever)
            scores[stuck] = greedy + 0.5 * np.where(
                finite, (own - own.max(axis=1, keepdims=True)) / (span + 1e-9) + 1.0, 0.0) \
                + 0.5 * self._rng.random(greedy.shape)
        guide_s = 0.0
        if self.guide_paths is not None:
            self.guide_paths.update(neighbors, self._dist, rows, cells, instance.goals)
            self.guide_paths.observe(rows, self._dist[rows, cells])
            guide_s = self.guide_paths.last_plan_s
            # for every agent on its path, fallen back or not: with the fallen-back agents
            # ranking by distance instead, soc/lb rose from 1.120 / 1.207 to 1.180 / 1.282 at
            # N = 300 / 450 on validation (guide detours stall the distance sums the
            # fallbacks watch, so they hold most agents); docs/rl.md
            apply_guide(scores, self.guide_paths.moves(neighbors, rows, cells),
                        self.guide_weight)
        priorities = self._priorities[rows]
        update_priorities(priorities, cells == instance.goals)
        self._priorities[rows] = priorities
        if self._scratch is None or not self._scratch.fits(neighbors.shape[0], len(agents)):
            self._scratch = PIBTScratch(neighbors.shape[0], len(agents))
        nxt, _ = pibt_step(neighbors, cells, scores, priorities, swap=self.swap,
                           goal_dist=self._dist, dist_row=rows, scratch=self._scratch)
        values = moves_to_actions(neighbors, cells, nxt).tolist()
        t2 = time.perf_counter()
        self.last_timing = {"scores_s": t1 - t0, "shield_s": t2 - t1, "guide_s": guide_s}
        if list(observations) == agents:
            return dict(zip(agents, values, strict=True))
        row = {agent: i for i, agent in enumerate(agents)}
        return {agent: values[row[agent]] if agent in row else 0 for agent in observations}
