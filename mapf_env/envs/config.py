"""Validated configuration of the MAPF env, and where each episode's instance comes from.

:class:`EnvConfig` resolves the user-facing arguments (map and scenario given as objects, paths or
names) once, at construction, and raises :class:`~mapf_env.errors.EnvConfigError` (or the
loaders' :class:`~mapf_env.errors.MapFormatError` / :class:`~mapf_env.errors.ScenarioError`) for
anything inconsistent, so that ``reset`` and ``step`` never fail on configuration.

Episode instances (:meth:`EnvConfig.draw_instance`), in this order of precedence:

1. ``reset(options={"instance": inst})``: that instance (same number of agents, same map);
2. a scenario file with ``sample_agents=False`` (default): the file's instance, the agents that
   ``Scenario.instance(grid, num_agents=, buckets=)`` selects (the first ``num_agents`` rows of
   the chosen buckets), every episode, whatever the seed;
3. a scenario file with ``sample_agents=True``: ``num_agents`` rows drawn uniformly without
   replacement from the rows the bucket filter keeps, with the env's reset RNG (kept in file
   order);
4. no scenario (``scen=None``): a fresh scenario from
   :func:`mapf_env.maps.scenarios.generate` (``kind=scenario_kind``) with the env's reset RNG.

Checkpoints (:mod:`mapf_env.envs.tasks`): explicit sequences (``starts=`` and ``goals=`` lists,
or a task file ``tasks=``) fix the episode's instance (starts and first checkpoints) like a
scenario file; with a goal source (``goals="random"`` / ``"warehouse"``) the starts come from
the scenario file (its goals unused) or, without one, uniformly without replacement from the
largest component's free cells (reset RNG), and the goals from the source (a key drawn from
the reset RNG after the starts).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.core.scenario import Scenario, parse_buckets
from mapf_env.envs import tasks as tasks_mod
from mapf_env.envs.rewards import RewardSpec
from mapf_env.errors import EnvConfigError
from mapf_env.maps.resolve import resolve_map, resolve_scenario

ON_GOAL_MODES = ("stay", "remove")
SCENARIO_KINDS = ("random", "even")
RENDER_MODES = ("human", "rgb_array", "ansi")


def _positive_int(name: str, value: object, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise EnvConfigError(f"expected an integer {name}, found {value!r}")
    if int(value) < minimum:
        raise EnvConfigError(f"expected {name} >= {minimum}, found {int(value)}")
    return int(value)


def _buckets(value: Iterable[int] | str | None) -> tuple[int, ...] | None:
    if value is None:
        return None
    if isinstance(value, str):
        return tuple(parse_buckets(value))
    try:
        out = tuple(sorted({int(b) for b in value}))
    except (TypeError, ValueError):
        raise EnvConfigError(f"expected buckets as integers or a string like '0-2,5', "
                             f"found {value!r}") from None
    if not out:
        raise EnvConfigError("expected at least one bucket, found an empty bucket list")
    return out


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Resolved env arguments (see :class:`mapf_env.envs.parallel.MAPFParallelEnv`)."""

    grid: GridMap
    scenario: Scenario | None
    num_agents: int
    buckets: tuple[int, ...] | None
    max_cycles: int
    obs_radius: int
    on_goal: str
    reward: RewardSpec
    action_mask_in_obs: bool
    sample_agents: bool
    scenario_kind: str
    render_mode: str | None
    tile_size: int
    task_mode: str = "one_shot"
    goal_source: str = "scenario"
    num_checkpoints: int = 1
    _fixed: list = field(default_factory=list, repr=False, compare=False)
    _rows: list = field(default_factory=list, repr=False, compare=False)
    _sequences: list = field(default_factory=list, repr=False, compare=False)
    _pools: list = field(default_factory=list, repr=False, compare=False)

    @classmethod
    def build(cls, map: GridMap | str | os.PathLike, scen: Scenario | str | os.PathLike | None,
              *, num_agents: int | None = None, buckets: Iterable[int] | str | None = None,
              max_cycles: int = 256, obs_radius: int = 5, on_goal: str = "stay",
              reward: RewardSpec | Mapping[str, float] | None = None,
              action_mask_in_obs: bool = False, sample_agents: bool = False,
              scenario_kind: str = "random", render_mode: str | None = None,
              tile_size: int = 8, task_mode: str = "one_shot", goals: object = None,
              starts: object = None, num_checkpoints: int = 1,
              tasks: Any = None) -> EnvConfig:
        grid = resolve_map(map)
        if task_mode not in tasks_mod.TASK_MODES:
            raise EnvConfigError(f"expected task_mode in {tasks_mod.TASK_MODES}, found "
                                 f"{task_mode!r}")
        if task_mode == "lifelong" and on_goal == "remove":
            raise EnvConfigError("expected on_goal='stay' with task_mode='lifelong' (agents "
                                 "keep receiving goals), found on_goal='remove'")
        num_checkpoints = _positive_int("num_checkpoints", num_checkpoints)
        if tasks is not None:
            if goals is not None or starts is not None or scen is not None:
                raise EnvConfigError("expected tasks= alone, found it with scen=, starts= or "
                                     "goals=")
            from mapf_env.maps.taskfile import resolve_tasks

            task_set = resolve_tasks(tasks, grid)
            starts, goals = task_set.start_coords(), task_set.goal_coords()
        if isinstance(goals, str):
            if goals not in ("random", "warehouse"):
                raise EnvConfigError(f"expected goals= 'random', 'warehouse' or checkpoint "
                                     f"lists, found {goals!r}")
            if starts is not None:
                raise EnvConfigError("expected starts= only with explicit goal lists")
            source = goals
        elif goals is not None:
            if starts is None:
                raise EnvConfigError("expected starts= with explicit goals= lists")
            if scen is not None:
                raise EnvConfigError("expected scen=None with explicit starts= and goals=")
            source = "explicit"
        else:
            if starts is not None:
                raise EnvConfigError("expected goals= with starts=")
            source = "scenario"
        if num_checkpoints != 1 and source not in ("random", "warehouse"):
            raise EnvConfigError("expected num_checkpoints only with goals='random' or "
                                 "'warehouse'")
        sequences: list = []
        pools: list = []
        if source == "explicit":
            start_ids, cells, offsets = tasks_mod.explicit_sequences(grid, starts, goals)
            if num_agents is not None and int(num_agents) != start_ids.shape[0]:
                raise EnvConfigError(f"expected num_agents={start_ids.shape[0]} (the starts "
                                     f"given) or None, found {num_agents}")
            num_agents = int(start_ids.shape[0])
            inst = Instance.trusted(grid, start_ids, cells[offsets[:-1]],
                                    name=f"{grid.name or 'map'}-tasks")
            sequences.append((inst, cells, offsets))
            if buckets is not None or sample_agents:
                raise EnvConfigError("expected no buckets= or sample_agents= with explicit "
                                     "goals")
        elif source in ("random", "warehouse"):
            labels = grid.components()
            counts = np.bincount(labels[labels >= 0])
            component = np.flatnonzero(labels == int(np.argmax(counts))).astype(np.int32)
            pools.append(component)
            pools.append(tasks_mod.random_pools(grid, component) if source == "random"
                         else tasks_mod.warehouse_pools(grid, component))
        scenario = resolve_scenario(scen)
        if on_goal not in ON_GOAL_MODES:
            raise EnvConfigError(f"expected on_goal in {ON_GOAL_MODES}, found {on_goal!r}")
        if scenario_kind not in SCENARIO_KINDS:
            raise EnvConfigError(f"expected scenario_kind in {SCENARIO_KINDS}, "
                                 f"found {scenario_kind!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise EnvConfigError(f"expected render_mode None or one of {RENDER_MODES}, "
                                 f"found {render_mode!r}")
        bucket_sel = _buckets(buckets)
        if num_agents is not None:
            num_agents = _positive_int("num_agents", num_agents)
        fixed: list[Instance] = []
        rows: list[np.ndarray] = []
        if sequences:
            pass
        elif scenario is None:
            if num_agents is None:
                raise EnvConfigError("expected num_agents= when no scenario is given (the env "
                                     "generates a scenario of that many agents per episode)")
            if bucket_sel is not None:
                raise EnvConfigError("expected a scenario file with buckets=; generated "
                                     "scenarios have no bucket selection")
            if sample_agents:
                raise EnvConfigError("expected a scenario file with sample_agents=True")
            if num_agents > grid.num_free_cells:
                raise EnvConfigError(f"expected at most {grid.num_free_cells} agents (free cells "
                                     f"of {grid.name or 'the map'}), found {num_agents}")
        else:
            selected = scenario.select(num_agents=None if sample_agents else num_agents,
                                       buckets=bucket_sel)
            if sample_agents:
                if num_agents is None:
                    raise EnvConfigError("expected num_agents= with sample_agents=True")
                if num_agents > selected.shape[0]:
                    raise EnvConfigError(
                        f"expected at most {selected.shape[0]} agents (rows of the selected "
                        f"buckets), found num_agents={num_agents}")
                scenario.check_fits(grid, selected)
                rows.append(selected)
            else:
                fixed.append(scenario.instance(grid, num_agents=num_agents, buckets=bucket_sel))
            # with sample_agents, num_agents was required above
            num_agents = int(num_agents) if sample_agents and num_agents is not None \
                else int(selected.shape[0])
        assert num_agents is not None   # required without a scenario, taken from it otherwise
        return cls(
            grid=grid, scenario=scenario, num_agents=int(num_agents), buckets=bucket_sel,
            max_cycles=_positive_int("max_cycles", max_cycles),
            obs_radius=_positive_int("obs_radius", obs_radius),
            on_goal=on_goal, reward=RewardSpec.coerce(reward),
            action_mask_in_obs=bool(action_mask_in_obs), sample_agents=bool(sample_agents),
            scenario_kind=scenario_kind, render_mode=render_mode,
            tile_size=_positive_int("tile_size", tile_size),
            task_mode=task_mode, goal_source=source, num_checkpoints=num_checkpoints,
            _fixed=fixed, _rows=rows, _sequences=sequences, _pools=pools,
        )

    @property
    def remove_on_goal(self) -> bool:
        return self.on_goal == "remove"

    @property
    def fixed_instance(self) -> Instance | None:
        """The scenario file's instance when episodes do not vary, else None."""
        if self._sequences:
            return self._sequences[0][0]
        return self._fixed[0] if self._fixed else None

    @property
    def lifelong(self) -> bool:
        return self.task_mode == "lifelong"

    @property
    def sequences(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Explicit checkpoints ``(cells, offsets)`` (flat ids), None without."""
        return (self._sequences[0][1], self._sequences[0][2]) if self._sequences else None

    @property
    def pools(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The goal source's pools ``(cells, offsets)``, None without a source."""
        return self._pools[1] if self._pools else None

    def draw_key(self, rng: np.random.Generator) -> int:
        """The goal generator's key for an episode (0 without a goal source)."""
        return int(rng.integers(0, 2**63, dtype=np.int64)) if self._pools else 0

    def draw_tasks(self, rng: np.random.Generator) -> tuple[Instance, int]:
        """The next episode's instance and goal-generator key (module docstring).

        With a goal source the instance's goals are the generated first goals.
        """
        instance = self.draw_instance(rng)
        if not self._pools:
            return instance, 0
        key = self.draw_key(rng)
        component = self._pools[0]
        starts = instance.starts
        if not np.isin(starts, component).all():
            k = int(np.flatnonzero(~np.isin(starts, component))[0])
            raise EnvConfigError(f"expected every start in the map's largest component for "
                                 f"goals={self.goal_source!r}, found agent {k} at "
                                 f"{self.grid.coord(int(starts[k]))}")
        first = np.empty(self.num_agents, dtype=np.int32)
        pool_cells, pool_offsets = self._pools[1]
        tasks_mod.first_goals_kernel(np.uint64(key), starts, pool_cells, pool_offsets, first)
        return Instance.trusted(self.grid, starts, first, name=instance.name), key

    def check_instance(self, instance: object) -> Instance:
        """``instance`` if it fits this env (an Instance on the same map with num_agents agents)."""
        if not isinstance(instance, Instance):
            raise EnvConfigError(f"expected options['instance'] to be an Instance, found "
                                 f"{type(instance).__name__}")
        if instance.grid != self.grid:
            raise EnvConfigError(f"expected an instance on the env's map {self.grid.name!r} "
                                 f"({self.grid.height}x{self.grid.width}), found one on "
                                 f"{instance.grid.name!r} ({instance.grid.height}x"
                                 f"{instance.grid.width})")
        if instance.num_agents != self.num_agents:
            raise EnvConfigError(f"expected an instance of {self.num_agents} agents (the env's "
                                 f"possible_agents), found {instance.num_agents}")
        return instance

    def draw_instance(self, rng: np.random.Generator) -> Instance:
        """The next episode's instance (module docstring); ``rng`` is the env's reset RNG."""
        fixed = self.fixed_instance
        if fixed is not None:
            return fixed
        if self._pools and self.scenario is None:
            starts = rng.choice(self._pools[0], size=self.num_agents, replace=False)
            return Instance.trusted(self.grid, starts.astype(np.int32), starts,
                                    name=f"{self.grid.name or 'map'}-{self.goal_source}")
        if self._rows:
            assert self.scenario is not None
            pool = self._rows[0]
            rows = np.sort(rng.choice(pool, size=self.num_agents, replace=False))
            return self.scenario.subset(rows).instance(self.grid)
        from mapf_env.maps.scenarios import generate_instance

        return generate_instance(self.grid, self.num_agents, kind=self.scenario_kind, seed=rng)
