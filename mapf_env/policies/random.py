"""RandomPolicy: uniformly random actions, optionally restricted to those the map allows.

Seeding follows Gymnasium: :meth:`RandomPolicy.reset` builds a fresh ``numpy.random.Generator``
from the constructor's ``seed`` when given, else from the episode seed passed by the evaluator, so
the same seed gives the same rollout. With ``masked=True`` (default) each agent draws among the
actions its action mask allows (never into a wall or off the map; waiting is always allowed);
other agents may still block the move, which the env resolves.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mapf_env.policies.base import action_masks
from mapf_env.types import NUM_ACTIONS, EnvLike


class RandomPolicy:
    """Random actions for every agent.

    Args:
        seed: fixed seed for every episode; None takes the episode seed from :meth:`reset`
            (and fresh OS entropy when that is None too).
        masked: draw only among allowed actions (see :func:`mapf_env.policies.base.action_masks`).
        name: label in records and plots.

    It reads no observation windows (masks come from the infos or the env's positions), so it
    declares ``needs_observations = False`` and the evaluator skips building them.
    """

    needs_observations = False

    def __init__(self, seed: int | None = None, *, masked: bool = True,
                 name: str = "random") -> None:
        self.seed = seed
        self.masked = bool(masked)
        self.name = name
        self.last_info = None
        self._rng = np.random.default_rng(seed)

    def reset(self, env: EnvLike, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(self.seed if self.seed is not None else seed)

    def act(self, env: EnvLike, observations: dict[str, Any]) -> dict[str, int]:
        agents = list(observations)
        if not self.masked:
            draws = self._rng.integers(0, NUM_ACTIONS, size=len(agents))
            return {agent: int(a) for agent, a in zip(agents, draws, strict=True)}
        masks = action_masks(env, observations)
        # One uniform draw per agent, mapped onto its allowed actions: deterministic given the rng
        # and independent of how many actions each agent has.
        u = self._rng.random(len(agents))
        out: dict[str, int] = {}
        for agent, x in zip(agents, u, strict=True):
            allowed = np.flatnonzero(masks[agent])
            out[agent] = int(allowed[int(x * allowed.size)]) if allowed.size else 0
        return out
