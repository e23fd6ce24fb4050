"""A single-agent Gymnasium view of the MAPF env: one agent learns, the others follow a policy.

``gymnasium.make("mapf_env/MAPFSingle-v0", map=..., scen=..., num_agents=..., others=...)``
(registered when :mod:`mapf_env.rl` is imported) or :class:`MAPFSingleEnv` directly.

* The controlled agent is ``agent_index`` (default 0, i.e. ``agent_0``) of a
  :class:`~mapf_env.envs.parallel.MAPFParallelEnv`; its observation, action and reward are the
  parallel env's (``Box (4, 2r+1, 2r+1)`` float32, ``Discrete(5)``, -1 per step off goal by
  default).
* The other agents are driven by ``others``: ``"random"`` (default: uniform over the moves their
  action masks allow, seeded from this env's reset seed, cheap), ``"wait"`` (they never move), a
  planner name such as ``"pbs"`` (an :class:`~mapf_env.policies.ExpertPolicy` with
  ``replan="on_deviation"``, which plans for everybody, the controlled agent included, and
  replans whenever the controlled agent leaves the plan), or any object of the
  :class:`~mapf_env.policies.Policy` protocol. With ``num_agents=1`` there are no others.
* The episode ends when the parallel env's episode ends for the controlled agent: terminated
  when every agent stands on its goal (``on_goal="stay"``) or when the controlled agent reaches
  its goal (``on_goal="remove"``), truncated after ``max_cycles`` steps.
* ``info``: the controlled agent's ``at_goal``, ``collisions``, ``invalid_action`` and
  ``action_mask``; :meth:`MAPFSingleEnv.action_masks` returns the mask for sb3-contrib's
  ``MaskablePPO``.
* Seeding: ``reset(seed=s)`` resets the parallel env with ``s`` and the others' policy with a
  seed drawn from this env's ``np_random``, so a seeded reset fixes the whole episode.

The default map is ``"empty-16-16"`` with 8 agents and a generated scenario per episode, so
``gymnasium.make("mapf_env/MAPFSingle-v0")`` works without files.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from mapf_env.envs.parallel import MAPFParallelEnv
from mapf_env.errors import EnvConfigError
from mapf_env.policies.base import policy_name, reset_policy
from mapf_env.types import NUM_ACTIONS, EnvLike

SINGLE_ENV_ID = "mapf_env/MAPFSingle-v0"


class WaitPolicy:
    """Every agent waits (the ``others="wait"`` choice)."""

    name = "wait"
    last_info = None

    def reset(self, env: EnvLike, seed: int | None = None) -> None:
        return None

    def act(self, env: EnvLike, observations: dict[str, Any]) -> dict[str, int]:
        return dict.fromkeys(observations, 0)


def make_others_policy(others: Any) -> Any:
    """The policy object for an ``others=`` argument (module docstring)."""
    if not isinstance(others, str):
        if not (callable(getattr(others, "act", None)) and callable(getattr(others, "reset", None))):
            raise EnvConfigError(f"expected others= to be 'random', 'wait', a planner name or a "
                                 f"policy with reset() and act(), found {others!r}")
        return others
    key = others.lower()
    if key == "wait":
        return WaitPolicy()
    if key == "random":
        from mapf_env.policies.random import RandomPolicy

        return RandomPolicy()
    from mapf_env.planners.base import available_planners

    if key in available_planners():
        from mapf_env.policies.expert import ExpertPolicy

        return ExpertPolicy(key, replan="on_deviation", time_limit=10.0)
    raise EnvConfigError(f"expected others= in ['random', 'wait', {', '.join(map(repr, available_planners()))}] "
                         f"or a policy object, found {others!r}")


class MAPFSingleEnv(gymnasium.Env):
    """One agent of a MAPF env as a Gymnasium env (module docstring for the semantics).

    Args:
        map, scen: as :func:`mapf_env.parallel_env` (default ``"empty-16-16"``, generated
            scenarios).
        num_agents: agents in the env (default 8 without a scenario).
        agent_index: which agent is controlled.
        others: how the other agents act (module docstring).
        **env_kwargs: further :func:`mapf_env.parallel_env` arguments (``max_cycles``,
            ``obs_radius``, ``on_goal``, ``reward``, ``render_mode``, ...).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 8}

    def __init__(self, map: Any = "empty-16-16", scen: Any = None, *,
                 num_agents: int | None = None, agent_index: int = 0, others: Any = "random",
                 **env_kwargs: Any) -> None:
        if num_agents is None and scen is None:
            num_agents = 8
        if env_kwargs.get("action_mask_in_obs"):
            raise EnvConfigError("expected action_mask_in_obs=False for the single-agent view "
                                 "(its mask is in info and action_masks())")
        if env_kwargs.get("render_mode") == "human":
            raise EnvConfigError("expected render_mode None, 'rgb_array' or 'ansi' for the "
                                 "single-agent view, found 'human'")
        self.parallel = MAPFParallelEnv(map, scen, num_agents=num_agents, **env_kwargs)
        agents = self.parallel.possible_agents
        if not 0 <= int(agent_index) < len(agents):
            raise EnvConfigError(f"expected agent_index in 0..{len(agents) - 1}, "
                                 f"found {agent_index}")
        self.agent = agents[int(agent_index)]
        self.others = make_others_policy(others) if len(agents) > 1 else WaitPolicy()
        self.render_mode = self.parallel.render_mode
        self.observation_space = self.parallel.observation_space(self.agent)
        self.action_space = self.parallel.action_space(self.agent)
        self._mask = np.ones(NUM_ACTIONS, dtype=bool)
        self._last_obs: dict[str, Any] = {}

    @property
    def others_name(self) -> str:
        return policy_name(self.others)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        observations, infos = self.parallel.reset(seed=seed, options=options)
        others_seed = int(self.np_random.integers(0, 2**31 - 1))
        reset_policy(self.others, self.parallel, others_seed)
        self._last_obs = observations
        return observations[self.agent], self._info(infos)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.agent not in self.parallel.agents:
            raise gymnasium.error.ResetNeeded("the episode is over; call reset()")
        others_obs = {a: o for a, o in self._last_obs.items()
                      if a != self.agent and a in self.parallel.agents}
        actions = self.others.act(self.parallel, others_obs) if others_obs else {}
        actions = {a: int(v) for a, v in actions.items() if a in others_obs}
        actions[self.agent] = int(action)
        observations, rewards, terms, truncs, infos = self.parallel.step(actions)
        self._last_obs = observations
        term = bool(terms[self.agent])
        trunc = bool(truncs[self.agent]) and not term
        return (observations[self.agent], float(rewards[self.agent]), term, trunc,
                self._info(infos))

    def _info(self, infos: dict[str, Any]) -> dict[str, Any]:
        info = dict(infos[self.agent])
        mask = np.asarray(info["action_mask"], dtype=bool).copy()
        mask[0] = True
        self._mask = mask
        info["action_mask"] = mask.astype(np.int8)
        return info

    def action_masks(self) -> np.ndarray:
        """Bool mask of the controlled agent's allowed actions (waiting always allowed)."""
        return self._mask.copy()

    def render(self) -> Any:
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()


def register_single_env() -> None:
    """Register :data:`SINGLE_ENV_ID` with Gymnasium (idempotent)."""
    if SINGLE_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=SINGLE_ENV_ID, entry_point="mapf_env.rl.single:MAPFSingleEnv",
                           disable_env_checker=False)
