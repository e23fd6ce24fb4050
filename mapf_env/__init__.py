"""mapf_env: multi-agent path finding for warehouse robots as a PettingZoo environment.

>>> import mapf_env
>>> env = mapf_env.parallel_env("warehouse-10-20-10-2-1", None, num_agents=50)  # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from mapf_env.core import GridMap, Instance, Scenario, parse_buckets
from mapf_env.errors import (
    DatasetError,
    EnvConfigError,
    InstanceError,
    MapfEnvError,
    MapFormatError,
    PlannerError,
    ScenarioError,
)
from mapf_env.maps import load_map, load_scenario
from mapf_env.types import Action

if TYPE_CHECKING:
    from pettingzoo import AECEnv

    from mapf_env.envs.parallel import MAPFParallelEnv
    from mapf_env.envs.rewards import RewardSpec

__version__ = "0.1.0"


# The factories import the env (pettingzoo, gymnasium) on first call, so that ``import mapf_env``
# stays cheap; their signatures repeat MAPFParallelEnv's (tests/test_env_api.py checks that).
def parallel_env(map: GridMap | str | os.PathLike,
                 scen: Scenario | str | os.PathLike | None = None, *,
                 num_agents: int | None = None, buckets: Iterable[int] | str | None = None,
                 max_cycles: int = 256, obs_radius: int = 5, on_goal: str = "stay",
                 render_mode: str | None = None,
                 reward: RewardSpec | Mapping[str, float] | None = None,
                 action_mask_in_obs: bool = False, sample_agents: bool = False,
                 scenario_kind: str = "random", tile_size: int = 8,
                 observations: bool = True, task_mode: str = "one_shot",
                 goals: Any = None, starts: Any = None, num_checkpoints: int = 1,
                 tasks: Any = None, info_action_mask: bool = True,
                 observation: str = "window") -> MAPFParallelEnv:
    """The PettingZoo ``ParallelEnv``; see :class:`mapf_env.envs.MAPFParallelEnv` for arguments."""
    from mapf_env.envs.parallel import MAPFParallelEnv

    return MAPFParallelEnv(
        map, scen, num_agents=num_agents, buckets=buckets, max_cycles=max_cycles,
        obs_radius=obs_radius, on_goal=on_goal, render_mode=render_mode, reward=reward,
        action_mask_in_obs=action_mask_in_obs, sample_agents=sample_agents,
        scenario_kind=scenario_kind, tile_size=tile_size, observations=observations,
        task_mode=task_mode, goals=goals, starts=starts, num_checkpoints=num_checkpoints,
        tasks=tasks, info_action_mask=info_action_mask, observation=observation)


def env(map: GridMap | str | os.PathLike,
        scen: Scenario | str | os.PathLike | None = None, *,
        num_agents: int | None = None, buckets: Iterable[int] | str | None = None,
        max_cycles: int = 256, obs_radius: int = 5, on_goal: str = "stay",
        render_mode: str | None = None,
        reward: RewardSpec | Mapping[str, float] | None = None,
        action_mask_in_obs: bool = False, sample_agents: bool = False,
        scenario_kind: str = "random", tile_size: int = 8,
        observations: bool = True, task_mode: str = "one_shot",
        goals: Any = None, starts: Any = None, num_checkpoints: int = 1,
        tasks: Any = None, info_action_mask: bool = True,
        observation: str = "window") -> AECEnv:
    """The native AEC env (:class:`mapf_env.envs.MAPFAECEnv`; the parallel env's arguments)."""
    from mapf_env.envs.aec import env as _aec

    return _aec(
        map, scen, num_agents=num_agents, buckets=buckets, max_cycles=max_cycles,
        obs_radius=obs_radius, on_goal=on_goal, render_mode=render_mode, reward=reward,
        action_mask_in_obs=action_mask_in_obs, sample_agents=sample_agents,
        scenario_kind=scenario_kind, tile_size=tile_size, observations=observations,
        task_mode=task_mode, goals=goals, starts=starts, num_checkpoints=num_checkpoints,
        tasks=tasks, info_action_mask=info_action_mask, observation=observation)


__all__ = [
    "Action",
    "DatasetError",
    "EnvConfigError",
    "GridMap",
    "Instance",
    "InstanceError",
    "MapFormatError",
    "MapfEnvError",
    "PlannerError",
    "Scenario",
    "ScenarioError",
    "env",
    "load_map",
    "load_scenario",
    "parallel_env",
    "parse_buckets",
]
