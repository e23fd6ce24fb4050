"""The MAPF environment: PettingZoo parallel and AEC forms, a batched array form, the registry.

* :func:`parallel_env` / :class:`MAPFParallelEnv`: the ``pettingzoo.ParallelEnv``
  (:mod:`mapf_env.envs.parallel` documents the step rule, observations, rewards and arguments);
* :func:`env` / :class:`MAPFAECEnv`: the native ``pettingzoo.AECEnv`` (:mod:`mapf_env.envs.aec_env`);
* :class:`BatchedMAPFEnv`: many envs, all agents as rows of numpy arrays, auto-reset (for RL);
* :func:`make` / :func:`register`: versioned ids, ``"mapf_env/MAPF-v0"``.
"""

from mapf_env.envs.aec import env, make, parallel_env, raw_env, register, registered_envs
from mapf_env.envs.aec_env import MAPFAECEnv
from mapf_env.envs.batched import BatchedMAPFEnv
from mapf_env.envs.config import EnvConfig
from mapf_env.envs.parallel import MAPFParallelEnv
from mapf_env.envs.rewards import RewardSpec

__all__ = [
    "BatchedMAPFEnv",
    "MAPFAECEnv",
    "EnvConfig",
    "MAPFParallelEnv",
    "RewardSpec",
    "env",
    "make",
    "parallel_env",
    "raw_env",
    "register",
    "registered_envs",
]
