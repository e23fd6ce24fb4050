"""Many MAPF envs at once, every agent a row of numpy arrays (no dicts): the RL fast path.

``BatchedMAPFEnv(map, scen, num_envs=E, num_agents=N, ...)`` runs ``E`` independent envs of the
same map and agent count with the step rule, observations and rewards of
:class:`~mapf_env.envs.parallel.MAPFParallelEnv`. Row ``e * N + i`` is agent ``i`` of env ``e``.

>>> venv = BatchedMAPFEnv("warehouse-10-20-10-2-1", None, num_envs=4, num_agents=32)  # doctest: +SKIP
>>> obs = venv.reset(seed=0)                      # (E*N, 4, 2r+1, 2r+1) float32
>>> obs, rew, term, trunc = venv.step(actions)    # actions (E*N,) ints in 0..4

Buffers: the arrays returned by :meth:`reset` and :meth:`step` (and the attributes below) are
the env's own buffers, overwritten by the next call; copy what you keep.

Auto-reset (``auto_reset=True``, the default; SB3 ``VecEnv`` semantics): when env ``e``'s episode
ends in a step, that step returns its rows' final ``rewards`` and ``terminated``/``truncated``
flags, stores their final observations in :attr:`terminal_observation`, and already returns
the first observation of env ``e``'s next episode in ``obs`` (drawn with env ``e``'s RNG);
:attr:`episode_start` marks those rows. With ``auto_reset=False`` an ended env freezes (its rows
get zero rewards and False flags, its observations stay) until :meth:`reset` or
:meth:`reset_env`.

Per-row episode semantics: with ``on_goal="stay"`` all rows of an env end together (all
terminated when every agent is on its goal, all truncated at ``max_cycles``). With
``on_goal="remove"`` a row is terminated on the step its agent reaches its goal; from then until
its env resets it is *dead* (:attr:`alive` False): zero observations, zero rewards, False flags,
actions ignored. Rows still alive at ``max_cycles`` are truncated; the env resets when all its
agents are gone or at ``max_cycles``.

Attributes:
    num_envs, num_agents, num_rows: ``E``, ``N``, ``E * N``.
    observation_space, action_space: of one row (``Box (4, S, S)``, ``Discrete(5)``).
    action_masks: ``(E*N, 5)`` int8, the moves that stay on free cells (for the current obs).
    terminal_observation: ``(E*N, 4, S, S)``; valid for rows whose ``terminated | truncated`` is
        set in the last step.
    episode_start: ``(E*N,)`` bool, rows whose current observation begins an episode.
    alive: ``(E*N,)`` bool, rows whose agent is on the map.
    collisions, invalid_actions: ``(E*N,)`` bool of the last step.
    at_goal: ``(E*N,)`` bool, whether each agent stands on its goal now (after an auto-reset:
        in the new episode).
    ended: ``(E,)`` bool, envs whose episode ended in the last step.
    episode_returns, episode_lengths: ``(E,)`` the current episode's rewards summed over rows
        and steps, and its steps so far.
    final_returns, final_lengths, final_success: ``(E,)`` of each env's last finished episode
        (success: every agent reached its goal).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence

import gymnasium
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.core.scenario import Scenario
from mapf_env.envs import observations as obs_mod
from mapf_env.envs.config import EnvConfig
from mapf_env.envs.rewards import RewardSpec
from mapf_env.envs.world import MAPFWorld
from mapf_env.errors import EnvConfigError, InvalidActionError
from mapf_env.types import NUM_ACTIONS


class BatchedMAPFEnv:
    """``num_envs`` MAPF envs as one array env (module docstring for the semantics).

    Args:
        map, scen, num_agents, buckets, max_cycles, obs_radius, on_goal, reward, sample_agents,
            scenario_kind: as :class:`~mapf_env.envs.parallel.MAPFParallelEnv`.
        num_envs: number of envs ``E``.
        auto_reset: reset an env as soon as its episode ends (default True).
    """

    def __init__(self, map: GridMap | str | os.PathLike,
                 scen: Scenario | str | os.PathLike | None = None, *, num_envs: int = 1,
                 num_agents: int | None = None, buckets: Iterable[int] | str | None = None,
                 max_cycles: int = 256, obs_radius: int = 5, on_goal: str = "stay",
                 reward: RewardSpec | Mapping[str, float] | None = None,
                 sample_agents: bool = False, scenario_kind: str = "random",
                 auto_reset: bool = True) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise EnvConfigError(f"expected num_envs as an integer >= 1, found {num_envs!r}")
        self.config = EnvConfig.build(
            map, scen, num_agents=num_agents, buckets=buckets, max_cycles=max_cycles,
            obs_radius=obs_radius, on_goal=on_goal, reward=reward, sample_agents=sample_agents,
            scenario_kind=scenario_kind)
        cfg = self.config
        self.auto_reset = bool(auto_reset)
        self.world = MAPFWorld(cfg, int(num_envs))
        e, n = self.world.num_envs, self.world.num_agents
        self.num_envs, self.num_agents, self.num_rows = e, n, e * n
        self.observation_space = obs_mod.window_space(cfg.obs_radius)
        self.action_space = gymnasium.spaces.Discrete(NUM_ACTIONS)
        shape = (e * n, *obs_mod.window_shape(cfg.obs_radius))
        self.observations = np.zeros(shape, dtype=np.float32)
        self.terminal_observation = np.zeros(shape, dtype=np.float32)
        self.action_masks = np.zeros((e * n, NUM_ACTIONS), dtype=np.int8)
        # views of the world's arrays: the kernels write the step outputs straight into them
        w = self.world
        self.rewards = w.rewards.reshape(-1)
        self.terminated = w.terminated.reshape(-1)
        self.truncated = w.truncated.reshape(-1)
        self.at_goal = w.at_goal.reshape(-1)
        self.collisions = w.collided.reshape(-1)
        self.invalid_actions = w.invalid.reshape(-1)
        self.alive = w.active.reshape(-1)
        self.ended = w.env_done
        self.episode_start = np.zeros(e * n, dtype=np.bool_)
        self.episode_returns = w.returns
        self.episode_lengths = w.step_count
        self.final_returns = np.zeros(e, dtype=np.float64)
        self.final_lengths = np.zeros(e, dtype=np.int64)
        self.final_success = np.zeros(e, dtype=np.bool_)
        self._actions = np.zeros((e, n), dtype=np.int64)
        self._running = np.zeros(e, dtype=np.bool_)
        self._rngs: list[np.random.Generator | None] = [None] * e
        self._term_rows = np.zeros((e, n), dtype=np.bool_)

    # -- episodes -------------------------------------------------------------------------------
    def _seed_env(self, env_index: int, seed: int | None) -> np.random.Generator:
        rng = self._rngs[env_index]
        if seed is not None or rng is None:
            rng, _ = seeding.np_random(seed)
            self._rngs[env_index] = rng
        return rng

    def _start(self, env_index: int, instance: Instance | None = None) -> None:
        rng = self._seed_env(env_index, None)
        inst = (self.config.check_instance(instance) if instance is not None
                else self.config.draw_instance(rng))
        self.world.load(env_index, inst)
        self._running[env_index] = True
        rows = slice(env_index * self.num_agents, (env_index + 1) * self.num_agents)
        self.episode_start[rows] = True

    def reset(self, seed: int | Sequence[int | None] | None = None) -> np.ndarray:
        """Start a new episode in every env; returns the observations ``(E*N, 4, S, S)``.

        Args:
            seed: an int seeds env ``e`` with ``seed + e`` (SB3's convention); a sequence gives
                one seed per env; None keeps each env's RNG stream (fresh entropy the first
                time).
        """
        seeds = self._seeds(seed)
        self.episode_start[:] = False
        for e in range(self.num_envs):
            self._seed_env(e, seeds[e])
            self._start(e)
        self.world.clear_outputs()
        return self._observe_all()

    def reset_env(self, env_index: int, seed: int | None = None,
                  instance: Instance | None = None) -> None:
        """Start a new episode in env ``env_index`` only (its rows of the buffers are updated)."""
        if not 0 <= int(env_index) < self.num_envs:
            raise EnvConfigError(f"expected an env index in 0..{self.num_envs - 1}, "
                                 f"found {env_index}")
        e = int(env_index)
        self._seed_env(e, seed)
        self._start(e, instance)
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[e] = True
        self.world.observe(self.observations, env_mask=mask)
        self.world.action_masks(self.action_masks)

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + e for e in range(self.num_envs)]
        seeds = list(seed)  # type: ignore[arg-type]  # bool is excluded above
        if len(seeds) != self.num_envs:
            raise EnvConfigError(f"expected {self.num_envs} seeds (one per env), found "
                                 f"{len(seeds)}")
        return [None if s is None else int(s) for s in seeds]

    def _observe_all(self) -> np.ndarray:
        self.world.observe(self.observations)
        self.world.action_masks(self.action_masks)
        return self.observations

    # -- stepping -------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every running env; returns ``(obs, rewards, terminated, truncated)`` (buffers).

        Args:
            actions: ``(E*N,)`` (or ``(E, N)``) integers in ``0..4``; rows of dead agents and
                of frozen envs are ignored.

        Raises:
            InvalidActionError: wrong shape or dtype, or an action outside ``0..4``.
            ResetNeeded: before the first :meth:`reset`.
        """
        if self.world.instances[0] is None:
            raise ResetNeeded("call reset() before step()")
        acts = np.asarray(actions)
        if acts.size != self.num_rows or acts.dtype.kind not in "iu":
            raise InvalidActionError(f"expected {self.num_rows} integer actions (E*N = "
                                     f"{self.num_envs}*{self.num_agents}), found shape "
                                     f"{acts.shape} dtype {acts.dtype}")
        world = self.world
        if acts.dtype != np.int64 or not acts.flags.c_contiguous:
            self._actions.reshape(-1)[:] = acts.reshape(-1)
            acts = self._actions
        observed = world.step_observe(acts.reshape(self.num_envs, self.num_agents),
                                      self._running, self.observations, self.action_masks)
        self.episode_start[:] = False
        if not observed:  # an episode ended or an agent left: finish those rows first
            self._finish_rows()
            world.observe(self.observations)
            world.action_masks(self.action_masks)
        return self.observations, self.rewards, self.terminated, self.truncated

    def _finish_rows(self) -> None:
        """Final observations of rows that ended, episode stats, and auto-resets."""
        world = self.world
        rows = self._term_rows
        np.logical_or(world.reached, world.active & self.ended[:, None], out=rows)
        world.observe(self.terminal_observation, rows, zero_others=False)
        for e in np.flatnonzero(self.ended):
            self.final_returns[e] = self.episode_returns[e]
            self.final_lengths[e] = self.episode_lengths[e]
            if self.config.remove_on_goal:
                self.final_success[e] = not world.active[e].any()
            else:
                self.final_success[e] = bool(world.at_goal[e].all())
            if self.auto_reset:
                self._start(int(e))
            else:
                self._running[e] = False

    def close(self) -> None:
        """Nothing to release (no windows, no subprocesses); present for VecEnv-style callers."""
