"""The learned model inside LaCAM: learned move preferences in LaCAM's configuration generator.

Veerapaneni et al. (ICAPS 2024) run a learned one-step policy inside LaCAM as well as inside a
one-step shield. :func:`make_learned_lacam` does the former: LaCAM (:mod:`mapf_env.planners.lacam`)
plans the whole episode at the first step, and its PIBT calls rank each agent's moves by
:class:`LearnedPreferences` instead of distance with noise. The policy then follows the plan
(an :class:`~mapf_env.policies.expert.ExpertPolicy` with ``replan="on_deviation"``: it replans
from the current configuration whenever the env's state leaves the plan, or a goal changes).

Preferences, for the configuration ``cells`` that LaCAM expands (all agents at once):

* the model's five scores from the dense window (:mod:`mapf_env.envs.dense`) built from
  ``cells`` and the goals alone. The window's history channel ``stalled`` is 0 for every agent
  (a configuration in LaCAM's search has no single past; 0 is what the model saw for moving
  agents and at an episode's first step);
* combined with distance as the shield does: ``log_softmax(scores) - w * d(cell)``, ``d`` the
  BFS distance of the move's cell to the agent's goal, ``-inf`` on moves into walls. Every value
  is <= 0, so LaCAM's guide paths (``scatter=True``, a bonus of 1) still come first where an
  agent stands on its guide path; the model ranks the other moves.

* only on a configuration's first expansion. When LaCAM generates from a configuration again
  (its first successor was already known, or PIBT failed: the search backtracks to it), the
  hook returns LaCAM's own ranking, distance with seeded noise (``revisit="distance"``,
  default). With the model's ranking on every visit (``revisit="model"``) the search got stuck
  where the model's moves cycle: on warehouse-10-20-10-2-1 even-4 at N = 100, 14,000 nodes in
  30 s without a solution, against 199 nodes for plain LaCAM; with the default, 705 nodes.

The model's scores are cached per configuration, up to ``cache`` configurations per goal set.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.envs.dense import DenseObserver
from mapf_env.errors import MapfEnvError
from mapf_env.planners.lacam import LaCAM
from mapf_env.planners.pibt import greedy_preferences
from mapf_env.policies.expert import ExpertPolicy
from mapf_env.policies.learned import MLPScorer

#: Options of ``learned:shield=lacam`` besides the ``learned`` spec's ``model``.
LACAM_OPTIONS = ("heuristic_weight", "scatter", "polish", "swap", "time_limit", "revisit")


class LearnedPreferences:
    """LaCAM's ``preferences`` hook from an :class:`MLPScorer` (module docstring).

    Args:
        scorer: the model.
        heuristic_weight: ``w`` of ``log_softmax(scores) - w * d``.
        cache: configurations whose preferences are kept (per grid and goal set).
    """

    def __init__(self, scorer: MLPScorer, heuristic_weight: float = 3.0,
                 cache: int = 4096, revisit: str = "distance", seed: int | None = 0) -> None:
        if revisit not in ("distance", "model"):
            raise MapfEnvError(f"expected revisit='distance' or 'model', found {revisit!r}")
        self.revisit = revisit
        self._rng = np.random.default_rng(seed)
        if not float(heuristic_weight) >= 0:
            raise MapfEnvError(f"expected heuristic_weight >= 0, found {heuristic_weight!r}")
        self.scorer = scorer
        self.heuristic_weight = float(heuristic_weight)
        self.cache_size = int(cache)
        self.calls = 0      # model evaluations (cache misses)
        self.hits = 0
        self._observer: DenseObserver | None = None
        self._goals = b""
        self._cache: OrderedDict[bytes, np.ndarray] = OrderedDict()

    def __call__(self, grid: GridMap, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        cells = np.asarray(cells, dtype=np.int32)
        goals = np.asarray(goals, dtype=np.int32)
        if self._observer is None or self._observer.grid is not grid:
            self._observer = DenseObserver(grid, self.scorer.radius, self.scorer.channels)
            self._cache.clear()
        if goals.tobytes() != self._goals:
            self._goals = goals.tobytes()
            self._cache.clear()
        key = cells.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            self.hits += 1
            self._cache.move_to_end(key)
            if self.revisit == "distance":  # LaCAM came back to this node: its own ranking
                assert self._observer is not None
                return greedy_preferences(grid.neighbors, cells,
                                          self._observer.distances(goals), rng=self._rng)
            return hit
        self.calls += 1
        prefs = self.compute(grid, cells, goals)
        self._cache[key] = prefs
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return prefs

    def compute(self, grid: GridMap, cells: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """``(N, 5)`` preferences of every agent in configuration ``cells`` (uncached)."""
        observer = self._observer
        assert observer is not None
        observer.reset()  # no previous cells: the stalled channel is 0 (module docstring)
        windows = observer.observe(cells, goals)
        scores = self.scorer.scores(windows).astype(np.float64)
        neighbors = grid.neighbors
        blocked = neighbors[cells] < 0
        blocked[:, 0] = False
        scores[blocked] = -np.inf
        top = scores.max(axis=1, keepdims=True)
        scores = scores - top - np.log(np.exp(scores - top).sum(axis=1, keepdims=True))
        if self.heuristic_weight > 0:
            scores += self.heuristic_weight * greedy_preferences(
                neighbors, cells, observer.distances(goals))
        return scores


def make_learned_lacam(scorer: MLPScorer, options: dict[str, Any], card: dict[str, Any],
                       seed: int | None = None, time_limit: float = 60.0) -> ExpertPolicy:
    """``make_policy("learned:shield=lacam")`` (module docstring).

    Options: ``heuristic_weight`` (default: the card's ``lacam`` weight, else its shield
    weight, else 3), LaCAM's
    ``scatter`` (default true), ``polish`` (default 40 LNS steps on the first solution), ``swap``
    (default true), ``time_limit`` (seconds per planning call; default the caller's) and
    ``revisit`` (``distance``, default, or ``model``: the ranking on a node LaCAM returns to).
    """
    shipped = {**card.get("shield", {}), **card.get("lacam", {})}
    weight = float(options.get("heuristic_weight", shipped.get("heuristic_weight", 3.0)))
    planner = LaCAM(swap=bool(options.get("swap", True)),
                    scatter=bool(options.get("scatter", True)),
                    polish=int(options.get("polish", 40)),
                    preferences=LearnedPreferences(scorer, weight,
                                                   revisit=str(options.get("revisit", "distance")),
                                                   seed=seed))
    label = ":".join(["learned:shield=lacam", *(f"{k}={options[k]}" for k in LACAM_OPTIONS
                                               if k in options)])
    return ExpertPolicy(planner, replan="on_deviation",
                        time_limit=float(options.get("time_limit", time_limit)), seed=seed,
                        name=label)
