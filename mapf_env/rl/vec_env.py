"""An SB3 ``VecEnv`` over :class:`~mapf_env.envs.batched.BatchedMAPFEnv`: every agent is one row.

Parameter sharing: all agents of all ``E`` batched envs act through the same policy, so SB3 sees
``num_envs = E * N`` independent single-agent "environments"; row ``e * N + i`` is agent ``i`` of
batched env ``e`` (the batched env's row order).

Semantics per row (those of ``DummyVecEnv`` over one-agent envs, which the tests check):

* ``step_wait`` returns ``(obs, rewards, dones, infos)``; ``dones = terminated | truncated``;
  ``infos[row]["TimeLimit.truncated"]`` is ``truncated and not terminated`` on the row's last
  step, and ``infos[row]["terminal_observation"]`` holds the row's final observation (a copy)
  whenever ``dones[row]``. The returned ``obs`` then already begins the row's next episode
  (auto-reset, drawn with that env's RNG).
* Monitor-style statistics: on a row's last step ``infos[row]["episode"] = {"r": return of that
  agent, "l": episode length in steps, "t": seconds since this VecEnv was created}`` (what
  ``stable_baselines3.common.monitor.Monitor`` writes), and ``infos[row]["is_success"]`` (the
  agent stood on its goal at the end). ``ep_info_buffer`` / ``rollout/ep_rew_mean`` in SB3 logs
  thus average per-agent returns.
* ``on_goal="remove"``: a row whose agent was removed (terminated on reaching its goal) is *dead*
  until its env resets: zero observations, rewards 0, ``dones`` False; on the step its env
  resets it gets ``dones`` True with ``infos[row]["dead_padding"] = True`` and no ``"episode"``,
  so the padding never leaks into the next real episode (SB3 does not bootstrap across it:
  ``TimeLimit.truncated`` is False and the padding rewards are 0).
* Seeding: :meth:`seed` (SB3's ``VecEnv.seed``) gives row ``idx`` the seed ``seed + idx``; at the
  next :meth:`reset` batched env ``e`` is seeded with the seed of its first row,
  ``seed + e * N`` (so with one agent, env ``e`` gets ``seed + e``, exactly ``DummyVecEnv``).
  Later auto-resets continue each env's RNG stream.
* :meth:`action_masks` (and ``env_method("action_masks")``, how sb3-contrib's ``MaskablePPO``
  asks) returns ``(E*N, 5)`` bool masks of the moves that stay on free cells, for the current
  observations (waiting is always allowed; dead rows allow only waiting).

``get_attr`` / ``set_attr`` / ``env_method`` / ``has_attr`` address the batched env that owns a
row (``indices`` are rows), ``env_is_wrapped`` is False for every gymnasium wrapper (there are
none).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from mapf_env.envs.batched import BatchedMAPFEnv
from mapf_env.errors import EnvConfigError


class MAPFVecEnv(VecEnv):
    """SB3 ``VecEnv`` with one row per agent over a :class:`BatchedMAPFEnv` (module docstring).

    Args:
        batched: the batched env; it must auto-reset (``auto_reset=True``, its default).
    """

    def __init__(self, batched: BatchedMAPFEnv) -> None:
        if not isinstance(batched, BatchedMAPFEnv):
            raise EnvConfigError(f"expected a BatchedMAPFEnv, found {type(batched).__name__}")
        if not batched.auto_reset:
            raise EnvConfigError("expected a BatchedMAPFEnv with auto_reset=True (SB3 VecEnvs "
                                 "reset finished episodes themselves), found auto_reset=False")
        self.batched = batched
        self.render_mode = None
        rows = batched.num_rows
        self._agents = batched.num_agents
        super().__init__(rows, batched.observation_space, batched.action_space)
        self._obs_shape: tuple[int, ...] = tuple(batched.observation_space.shape or ())
        self._actions = np.zeros(rows, dtype=np.int64)
        self._row_returns = np.zeros(rows, dtype=np.float64)
        self._row_lengths = np.zeros(rows, dtype=np.int64)
        self._was_dead = np.zeros(rows, dtype=bool)
        self._t_start = time.perf_counter()
        self._started = False

    # -- construction helpers -------------------------------------------------------------------
    @property
    def num_agents(self) -> int:
        """Agents per batched env (``N``)."""
        return self._agents

    @property
    def num_batched_envs(self) -> int:
        """Batched envs (``E``)."""
        return self.batched.num_envs

    # -- VecEnv API -----------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every env; seeds set by :meth:`seed` apply once (module docstring)."""
        seeds = [self._seeds[e * self._agents] for e in range(self.batched.num_envs)]
        obs = self.batched.reset(seed=seeds if any(s is not None for s in seeds) else None)
        self._reset_seeds()
        self._reset_options()
        self._row_returns[:] = 0.0
        self._row_lengths[:] = 0
        self._was_dead[:] = False
        self._started = True
        return obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions[:] = np.asarray(actions).reshape(-1)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        b = self.batched
        obs, rewards, terminated, truncated = b.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        alive_before = ~self._was_dead
        self._row_returns += rewards
        self._row_lengths += alive_before
        if dones.any():
            self._finish(np.flatnonzero(dones), terminated, truncated, infos)
        if b.config.remove_on_goal:
            dones = self._pad_dead_rows(dones, infos)
        return obs.copy(), rewards.copy(), dones, infos

    def _finish(self, rows: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                infos: list[dict[str, Any]]) -> None:
        """Infos of rows whose episode ended in this step, then their counters restart."""
        b = self.batched
        t = round(time.perf_counter() - self._t_start, 6)
        at_goal = b.at_goal
        for row in rows.tolist():
            info = infos[row]
            info["TimeLimit.truncated"] = bool(truncated[row] and not terminated[row])
            info["terminal_observation"] = b.terminal_observation[row].copy()
            info["episode"] = {"r": float(self._row_returns[row]),
                               "l": int(self._row_lengths[row]), "t": t}
            info["is_success"] = bool(at_goal[row] or terminated[row])
        self._row_returns[rows] = 0.0
        self._row_lengths[rows] = 0

    def _pad_dead_rows(self, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """``on_goal="remove"``: close the dead-row padding when its env starts a new episode."""
        b = self.batched
        dead_now = ~b.alive
        restarted = self._was_dead & b.episode_start
        if restarted.any():
            dones = dones | restarted
            for row in np.flatnonzero(restarted).tolist():
                infos[row].update({"TimeLimit.truncated": False, "dead_padding": True,
                                   "terminal_observation": np.zeros(
                                       self._obs_shape, dtype=np.float32)})
        # a row that finished this step is dead from the next one unless its env restarted
        self._was_dead = dead_now & ~b.episode_start
        self._row_returns[self._was_dead] = 0.0
        self._row_lengths[self._was_dead] = 0
        return dones

    def action_masks(self) -> np.ndarray:
        """``(E*N, 5)`` bool: allowed actions for the current observation of every row."""
        if not self._started:
            raise EnvConfigError("call reset() before action_masks()")
        masks = self.batched.action_masks.astype(bool)
        masks[:, 0] = True
        return masks

    def close(self) -> None:
        close = getattr(self.batched, "close", None)
        if callable(close):
            close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed row ``idx`` with ``seed + idx`` at the next :meth:`reset` (SB3 semantics)."""
        return super().seed(seed)

    # -- attribute access -----------------------------------------------------------------------
    def _rows(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """``attr_name`` of the batched env, once per requested row."""
        if attr_name == "render_mode":
            return [None] * len(self._rows(indices))
        value = getattr(self.batched, attr_name)
        return [value] * len(self._rows(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on the batched env (shared by all rows; ``indices`` must be all)."""
        rows = self._rows(indices)
        if len(set(rows)) != self.num_envs:
            raise EnvConfigError(f"expected set_attr on all {self.num_envs} rows (they share one "
                                 f"batched env), found {len(set(rows))} rows")
        setattr(self.batched, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method; ``action_masks`` answers per row, others once on the batched env."""
        rows = self._rows(indices)
        if method_name == "action_masks":
            masks = self.action_masks()
            return list(masks[rows])
        result = getattr(self.batched, method_name)(*method_args, **method_kwargs)
        return [result] * len(rows)

    def has_attr(self, attr_name: str) -> bool:
        return attr_name == "action_masks" or hasattr(self.batched, attr_name)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._rows(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs


def make_vec_env(map: Any, scen: Any = None, *, num_envs: int = 1, **env_kwargs: Any
                 ) -> MAPFVecEnv:
    """A :class:`MAPFVecEnv` over ``num_envs`` batched MAPF envs (``num_envs * N`` SB3 rows).

    Args:
        map, scen: as :func:`mapf_env.parallel_env` (objects, paths or names).
        num_envs: batched envs ``E``, each with its own episodes and RNG stream.
        **env_kwargs: the keyword arguments of ``parallel_env`` that the batched env takes
            (``num_agents``, ``buckets``, ``max_cycles``, ``obs_radius``, ``on_goal``, ``reward``,
            ``sample_agents``, ``scenario_kind``); rendering arguments are refused.
    """
    for key in ("render_mode", "tile_size", "action_mask_in_obs"):
        if env_kwargs.get(key) not in (None, False, 8):
            raise EnvConfigError(f"expected no {key}= for the SB3 VecEnv (it neither renders nor "
                                 f"puts masks in observations; use action_masks()), found "
                                 f"{env_kwargs[key]!r}")
        env_kwargs.pop(key, None)
    return MAPFVecEnv(BatchedMAPFEnv(map, scen, num_envs=num_envs, **env_kwargs))

