"""Shared by ``rl_throughput.py`` and its POGEMA worker (which runs in another venv, so this
module imports nothing from mapf_env)."""

from __future__ import annotations

import time


def collection_timer():
    """A callback timing PPO's rollout collection (policy forward + env + adapter), not updates."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CollectionTimer(BaseCallback):
        def __init__(self):
            super().__init__()
            self.seconds = 0.0
            self.steps = 0
            self._t0 = 0.0
            self._n0 = 0

        def _on_rollout_start(self):
            self._t0, self._n0 = time.perf_counter(), self.num_timesteps

        def _on_rollout_end(self):
            self.seconds += time.perf_counter() - self._t0
            self.steps += self.num_timesteps - self._n0

        def _on_step(self):
            return True

    return CollectionTimer()


def step_timer(venv):
    """``venv`` wrapped so that the time spent inside it (``reset``, ``step_async``,
    ``step_wait``) is summed: the env + adapter's share of a ``PPO.learn`` run, measured while
    PPO drives it with the policy's actions (no network, no SB3 buffer code inside)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class StepTimer(VecEnvWrapper):
        def __init__(self, inner):
            super().__init__(inner)
            self.seconds = 0.0
            self.steps = 0

        def reset(self):
            t0 = time.perf_counter()
            out = self.venv.reset()
            self.seconds += time.perf_counter() - t0
            return out

        def step_async(self, actions):
            t0 = time.perf_counter()
            self.venv.step_async(actions)
            self.seconds += time.perf_counter() - t0

        def step_wait(self):
            t0 = time.perf_counter()
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - t0
            self.steps += self.num_envs
            return out

    return StepTimer(venv)
