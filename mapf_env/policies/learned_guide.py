"""A guide-imitation model inside the guided collision shield (``learned`` with such a model).

A guide-imitation model (:mod:`mapf_env.policies.guide_imitation`) reads the dense window plus
three guide channels (:data:`~mapf_env.policies.learned.GUIDE_CHANNELS`) that come from the
guide paths and PIBT's priorities. Run *unshielded* it is
:class:`~mapf_env.policies.guide_imitation.GuideImitationPolicy` (its own guide paths). Run
*shielded* (:class:`GuideModelShield`) it ranks the moves of the guided shield
(:class:`~mapf_env.policies.shield.ShieldedPolicy` with ``guide=True``: distance term, stall
fallbacks, guide move first, PIBT with swap), and the guide channels are read from the
shield's own state, so that the model sees what its teacher saw:

* **Guide paths**: the shield's :class:`~mapf_env.policies.guide.GuidePaths`. Scoring comes
  before the shield's own guide update in a step, so :class:`GuideModelScores` makes that
  update first (planning the paths at the first step); the shield's call is then a no-op (it
  plans only agents whose goal changed).
* **Release**: the shield counts this step's release after scoring; the guide moves the model
  sees already drop the agents that this step's count releases (the same test as
  :meth:`GuidePaths.observe`, computed ahead without changing the counts).
* **Priorities**: this step's PIBT priorities (the shield's kept priorities with this step's
  update applied to a copy), as the teacher's ``priority_above`` channel had them.

The joint move is the shield's: free of conflicts whatever the model says (the shield's
property tests cover this class too).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mapf_env.envs.dense import DenseObserver
from mapf_env.errors import MapfEnvError
from mapf_env.planners.pibt import update_priorities
from mapf_env.policies.learned import GUIDE_CHANNELS, MLPScorer
from mapf_env.policies.shield import ShieldedPolicy

__all__ = ["GUIDE_SHIELD_DEFAULTS", "GuideModelScores", "GuideModelShield", "is_guide_model"]

#: The shield's options for a guide-imitation model whose card names none (the card's
#: ``shield`` entry overrides them): session 5's shipped guided shield, whose guided PIBT
#: (``pibt:guide=true:guide_release=16``) is the model's teacher.
GUIDE_SHIELD_DEFAULTS: dict[str, Any] = {
    "kind": "pibt", "swap": True, "heuristic_weight": 10.0, "fallback_after": 8,
    "team_fallback_after": 4, "guide": True, "guide_weight": "inf", "guide_margin": 10,
    "guide_release": 16, "guide_budget": 0, "guide_cells": 0}


def is_guide_model(scorer: MLPScorer) -> bool:
    """Whether ``scorer``'s channels end with :data:`GUIDE_CHANNELS` (a guide-imitation model)."""
    k = len(GUIDE_CHANNELS)
    return tuple(scorer.channels[-k:]) == GUIDE_CHANNELS


class _ReleasedAhead:
    """The shield's guide paths with this step's release applied ahead (module docstring)."""

    def __init__(self, guide: Any, rows: np.ndarray, togo: np.ndarray) -> None:
        self.guide = guide
        self.released = guide.released_ahead(rows, togo)

    def moves(self, neighbors: np.ndarray, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        out = self.guide.moves(neighbors, rows, cells)
        out[self.released] = -1
        return out


class GuideModelScores:
    """The :class:`~mapf_env.policies.shield.ScoringPolicy` of a guide-imitation model inside
    :class:`GuideModelShield` (reads the shield's guide paths and priorities)."""

    needs_observations = False

    def __init__(self, scorer: MLPScorer, name: str = "learned") -> None:
        if not is_guide_model(scorer):
            raise MapfEnvError(f"expected a guide-imitation model (channels ending with "
                               f"{list(GUIDE_CHANNELS)}), found {list(scorer.channels)}")
        self.scorer = scorer
        self.name = name
        self.shield: GuideModelShield | None = None
        self._observer: DenseObserver | None = None

    def reset(self, env: Any, seed: int | None = None) -> None:
        self._observer = None

    def observer(self, env: Any) -> DenseObserver:
        """The dense observer of ``env``'s grid (made on first use, kept for the episode)."""
        grid = env.unwrapped.grid
        if self._observer is None or self._observer.grid is not grid:
            self._observer = DenseObserver(grid, self.scorer.radius,
                                           self.scorer.channels[:-len(GUIDE_CHANNELS)])
        return self._observer

    def prepare(self, env: Any) -> None:
        """Fill the dense window's distance rows for the env's current goals (per-episode
        setup that depends on no decision; no move changes)."""
        self.observer(env).distances(env.unwrapped.goals)

    def action_scores(self, env: Any, observations: dict[str, Any]) -> np.ndarray:
        """``(B, 5)`` scores of the agents in ``observations``, ``-inf`` on blocked moves."""
        from mapf_env.policies.guide_imitation import observe_features

        shield = self.shield
        if shield is None or shield.guide_paths is None:
            raise MapfEnvError("expected GuideModelScores inside a GuideModelShield")
        base = env.unwrapped
        grid = base.grid
        observer = self.observer(env)
        agents = list(observations)
        env_rows = np.fromiter((base.agent_index(a) for a in agents), dtype=np.int64,
                               count=len(agents))
        rows = np.fromiter((shield._index[a] for a in agents), dtype=np.int64,
                           count=len(agents))
        cells = np.asarray(base.positions[env_rows], dtype=np.int64)
        goals = np.asarray(base.goals[env_rows], dtype=np.int64)
        neighbors = grid.neighbors
        guide = shield.guide_paths
        guide.update(neighbors, shield._dist, rows, cells, goals)
        priorities = shield._priorities[rows].copy()
        update_priorities(priorities, cells == goals)
        ahead = _ReleasedAhead(guide, rows, shield._dist[rows, cells])
        x = observe_features(observer, env, agents, ahead, rows, cells, priorities)
        scores = self.scorer.scores(x).astype(np.float64)
        blocked = neighbors[cells] < 0
        blocked[:, 0] = False
        scores[blocked] = -np.inf
        return scores


class GuideModelShield(ShieldedPolicy):
    """The guided shield ranking moves by a guide-imitation model (module docstring).

    Args:
        scorer: the model (channels: dense channels, then :data:`GUIDE_CHANNELS`).
        **options: :class:`~mapf_env.policies.shield.ShieldedPolicy`'s options except
            ``guide`` (always on: the model's channels come from the guide paths).
    """

    def __init__(self, scorer: MLPScorer, *, name: str = "learned", **options: Any) -> None:
        if options.pop("guide", True) is not True:
            raise MapfEnvError("expected guide paths on for a guide-imitation model in the "
                               "shield (its guide channels are read from them)")
        scores = GuideModelScores(scorer, name=name)
        super().__init__(scores, guide=True, name=name, **options)
        scores.shield = self
