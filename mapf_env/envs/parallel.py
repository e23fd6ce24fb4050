# Over 500 lines: 175 of them are the module docstring, which is the env's documentation page
# (PettingZoo's convention). The code, about 560 lines, is the one env class: spaces, read-outs,
# reset, the step (a general path and the one-call path, _advance_fast), rendering, pickling.
"""MAPF: multi-agent path finding on a MovingAI grid map, as a PettingZoo ``ParallelEnv``.

==================  ===============================================================
Import              ``mapf_env.parallel_env(map, scen, ...)`` / ``mapf_env.env(...)``
Registered id       ``mapf_env/MAPF-v0`` (``mapf_env.envs.make``)
Actions             ``Discrete(5)``: 0 wait, 1 up, 2 down, 3 left, 4 right
Parallel API        yes
Manual control      no
Agents              ``agents = ["agent_0", ..., "agent_{N-1}"]``
Action shape        ``()``
Action values       ``0 .. 4``
Observation shape   ``(4, 2r+1, 2r+1)`` float32 (or a dict with ``action_mask``)
Observation values  ``[0, 1]`` (channel 3: ``[-1, 1]``)
State shape         ``(3, H, W)`` float32
State values        ``[0, 1]``
==================  ===============================================================

Every agent starts on its start cell and should reach its goal cell; at each step all agents act
at once. An episode's instance comes from a MovingAI scenario file (the first ``num_agents``
rows of the chosen ``buckets``), from rows sampled out of it, or from a scenario generated per
episode (``scen=None``); see :mod:`mapf_env.envs.config`.

Step rule
---------
One step resolves all intended moves at once (``r`` = row, ``c`` = column):

1. A move off the map or into a blocked cell becomes a wait and is counted as an invalid action
   (``infos[agent]["invalid_action"]``). The action masks flag exactly these moves.
2. Agents whose targets coincide (vertex conflict) all wait; two agents that would exchange cells
   (swap conflict) both wait.
3. An agent whose target is the current cell of an agent that waits, waits too; this is
   repeated until nothing changes. Following an agent into the cell it leaves is allowed, and so
   is a rotation of three or more agents (classic MAPF: a plan that is valid for CBS/PBS, with
   vertex and swap conflicts forbidden, is executed exactly).
4. ``infos[agent]["collisions"]`` is 1 when the agent's (valid) move was cancelled by rule 2 or
   3 in this step, else 0.

Goals and episode end
---------------------
* ``on_goal="stay"`` (default): agents remain on the map after reaching their goals, keep acting
  and keep blocking; they may leave the goal again. The episode ends with every agent
  *terminated* at the first step after which all agents stand on their goals at the same time,
  and with every agent *truncated* after ``max_cycles`` steps (termination wins if both happen
  at once).
* ``on_goal="remove"``: an agent is terminated and removed at the end of the first step after
  which it stands on its goal (so an agent that starts on its goal is removed after step 1 unless
  it moves away). A removed agent no longer occupies its cell (as POGEMA's ``on_target="finish"``),
  is not seen by others and leaves ``agents``. Agents still on the map after ``max_cycles`` steps
  are truncated.

Checkpoints and lifelong operation
----------------------------------
Each agent's goal may be an ordered sequence of checkpoints (:mod:`mapf_env.envs.tasks` has
the full rules); the *current goal* is the first one not yet visited, and it is what
``goals``, ``instance()``, the observation's goal and cost-to-go channels, ``state()`` and the
``at_goal`` flag refer to.

* A checkpoint is visited at the end of a step after which the agent stands on it while it is
  the current goal (passing over a later checkpoint does not count; positions at reset visit
  nothing). Then the next checkpoint becomes the current goal.
* ``task_mode="one_shot"`` (default): once its last checkpoint is visited it stays the current
  goal; the episode terminates after the first step at which every agent has visited all its
  checkpoints and stands on its last one. The sum of costs (:mod:`mapf_env.evaluation`)
  counts, per agent, the step at which it reached its last checkpoint, all earlier ones
  visited, for the last time and stayed.
* ``task_mode="lifelong"``: a goal source appends a new goal whenever an agent visits its last
  one; an explicit sequence's agent keeps its last goal after visiting it (it reaches no more
  goals). Episodes end only by truncation at ``max_cycles``; ``on_goal="remove"`` is refused.
* Goal sources: explicit lists (``starts=[(r, c), ...], goals=[[(r, c), ...], ...]``, or a task
  file ``tasks=``), ``goals="random"`` (free cells) or ``goals="warehouse"`` (pick beside a
  shelf, then drop at a side station, alternately), seeded from the reset RNG: an agent's
  generated goals depend on the seed only, not on the policy.
* ``task_state()`` returns every agent's checkpoints and cursor (packed arrays), and
  ``goals_reached`` the checkpoints visited per agent.

Dictionaries returned by ``step`` cover the agents that were live at the start of the step
(including those terminated or truncated by it); ``agents`` then lists the live ones (empty once
the episode is over). A live agent missing from the actions dict waits; actions for removed
agents are ignored; an action outside ``0..4`` or an unknown agent name raises
:class:`~mapf_env.errors.InvalidActionError`.

Observations
------------
An egocentric window per agent, see :mod:`mapf_env.envs.observations`: obstacles (off-map counts
as obstacle), other agents, the own goal (projected onto the window border when outside it), and
the cost-to-go from the BFS distance table, ``clip((d(cell) - d(centre)) / (2r), -1, 1)``.
``infos[agent]["action_mask"]`` (int8, 5) marks the moves that stay on free cells; with
``action_mask_in_obs=True`` observations are ``{"observation": ..., "action_mask": ...}``.
``state()`` is the global ``(obstacles, agents, goals)`` picture. Each step returns fresh arrays
(an observation stays valid after later steps).

With ``observations=False`` (or ``env.build_observations = False``, settable between steps)
``reset`` and ``step`` return ``None`` for every agent's observation and skip building the
windows: for episodes driven by a centralised planner, which reads the state through
:meth:`instance` (the evaluator turns it off for policies that declare
``needs_observations = False``, see :mod:`mapf_env.policies.base`). Everything else (rewards,
infos, masks, ``state()``) is unchanged, and turning it back on gives exact observations again.
PettingZoo's API tests need the default, ``True``.

Rewards
-------
By default ``-1`` per step for every agent not on its goal after the step, else 0 (the
episode's total is minus the agent-steps spent off goal; see :mod:`mapf_env.envs.rewards` for
the configurable terms).

Infos
-----
``at_goal`` (bool, after the step: on the current goal), ``collisions`` (int, 0 or 1, see rule
4), ``invalid_action`` (bool), ``action_mask`` (int8 array of 5, read-only, for the agent's
current cell; one array is shared by all agents whose cells allow the same moves),
``goal_index`` (int, index of the current goal in the agent's checkpoint sequence) and
``checkpoints_visited`` (int, checkpoints visited so far; equals ``goal_index`` until the last
one is visited, then one more). Every step returns fresh, mutable dicts
(wrappers may add keys). ``info_action_mask=False`` leaves ``action_mask`` out of the infos
(with ``action_mask_in_obs=True`` the mask is then only in the observation: TorchRL's
``PettingZooWrapper`` fails on reset when it finds the mask in both).

Seeding
-------
Everything random comes from ``reset(seed=...)`` (Gymnasium's ``np_random``); a reset without a
seed continues the previous random stream. With a scenario file (and ``sample_agents=False``) the
episode is the file's instance whatever the seed. ``reset(options={"instance": inst})`` starts
from a given :class:`~mapf_env.core.instance.Instance` (same map and agent count); other option
keys are ignored.

Arguments
---------
``parallel_env(map, scen=None, *, num_agents=None, buckets=None, max_cycles=256, obs_radius=5,
on_goal="stay", render_mode=None, reward=None, action_mask_in_obs=False, sample_agents=False,
scenario_kind="random", tile_size=8, observations=True, task_mode="one_shot", goals=None,
starts=None, num_checkpoints=1, tasks=None, info_action_mask=True, observation="window")``

* ``map``: a :class:`~mapf_env.core.grid.GridMap`, a ``.map`` path, or a map name (a benchmark
  file in ``MAPF_ENV_DATA`` or a built-in generator name such as ``"warehouse-10-20-10-2-1"``).
* ``scen``: a :class:`~mapf_env.core.scenario.Scenario`, a ``.scen`` path or name, or None to
  generate a scenario per episode.
* ``num_agents``: agents per episode; with a scenario, the first ``num_agents`` selected rows
  (default: all selected rows); required without one.
* ``buckets``: scenario buckets to select from (iterable of ints or a string like ``"0-9"``).
* ``max_cycles``: steps before truncation.
* ``obs_radius``: the observation window is ``2 * obs_radius + 1`` cells wide.
* ``on_goal``: ``"stay"`` or ``"remove"`` (see above).
* ``render_mode``: None, ``"rgb_array"``, ``"ansi"`` or ``"human"``.
* ``reward``: a :class:`~mapf_env.envs.rewards.RewardSpec` or a dict of its weights.
* ``action_mask_in_obs``: observations as dicts with ``"observation"`` and ``"action_mask"``.
* ``sample_agents``: draw ``num_agents`` random rows of the scenario per episode (reset RNG).
* ``scenario_kind``: ``"random"`` or ``"even"`` for generated scenarios.
* ``tile_size``: pixels per cell of ``rgb_array`` / ``human`` frames.
* ``observations``: build observations (default); False returns ``None`` for each agent
  (see "Observations").
* ``task_mode``: ``"one_shot"`` or ``"lifelong"`` (see "Checkpoints and lifelong operation").
* ``goals``: None (the scenario's goals), ``"random"``, ``"warehouse"``, or one list of
  ``(row, col)`` checkpoints per agent (then ``starts`` and ``scen=None``).
* ``starts``: ``(row, col)`` per agent, with explicit ``goals``.
* ``num_checkpoints``: goals generated per agent at reset (generated sources only).
* ``tasks``: a task file path or :class:`~mapf_env.maps.taskfile.TaskSet` (starts and
  checkpoint sequences; instead of ``scen``, ``starts`` and ``goals``).
* ``info_action_mask``: put ``action_mask`` into the infos (default; see "Infos").
* ``observation``: ``"window"`` (default, the 4-channel window above) or ``"dense"``: the
  8-channel window of :mod:`mapf_env.envs.dense` (the 4 channels plus each neighbour's greedy
  next cell, whether it is on its goal, how far it still has to go, and how long each agent
  has not moved), values in ``[-1, 1]``; the learned policy's input.

Version History
---------------
* v0: initial release (step rule of DESIGN.md, egocentric 4-channel observations, ``state()``,
  action masks, ``on_goal`` stay/remove, rgb_array/ansi/human rendering). Added since, without a
  change of dynamics for one goal per agent (so still v0): ``observations=False`` /
  ``build_observations`` to skip observation building in planner-driven episodes; checkpoint
  sequences, ``task_mode`` one-shot / lifelong, goal sources, ``task_state()``,
  ``goals_reached``, infos ``goal_index`` and ``checkpoints_visited``; the padded distance tables
  are allocated on the first observation; ``info_action_mask=False``; the native AEC form
  (:mod:`mapf_env.envs.aec_env`).
* v0 (same dynamics, default observation unchanged): ``observation="dense"``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.core.scenario import Scenario
from mapf_env.envs import kernels
from mapf_env.envs import observations as obs_mod
from mapf_env.envs.config import EnvConfig
from mapf_env.envs.dense import DenseObserver
from mapf_env.envs.infos import InfoTables
from mapf_env.envs.rewards import RewardSpec
from mapf_env.envs.tasks import TaskState
from mapf_env.envs.world import MAPFWorld
from mapf_env.errors import EnvConfigError, InvalidActionError
from mapf_env.types import NUM_ACTIONS

if TYPE_CHECKING:
    from mapf_env.render.window import HumanWindow

AgentID = str
#: ``observation=`` choices: the default 4-channel window, or :mod:`mapf_env.envs.dense`.
OBSERVATION_KINDS = ("window", "dense")


class MAPFParallelEnv(ParallelEnv[AgentID, Any, int]):
    """The MAPF env as a PettingZoo ``ParallelEnv`` (the full description follows)."""

    metadata: dict[str, Any] = {
        "name": "mapf_v0",
        "render_modes": ["human", "rgb_array", "ansi"],
        "render_fps": 8,
        "is_parallelizable": True,
    }

    def __init__(self, map: GridMap | str | os.PathLike,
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
                 observation: str = "window") -> None:
        if observation not in OBSERVATION_KINDS:
            raise EnvConfigError(f"expected observation in {list(OBSERVATION_KINDS)}, found "
                                 f"{observation!r}")
        self.config = EnvConfig.build(
            map, scen, num_agents=num_agents, buckets=buckets, max_cycles=max_cycles,
            obs_radius=obs_radius, on_goal=on_goal, reward=reward,
            action_mask_in_obs=action_mask_in_obs, sample_agents=sample_agents,
            scenario_kind=scenario_kind, render_mode=render_mode, tile_size=tile_size,
            task_mode=task_mode, goals=goals, starts=starts, num_checkpoints=num_checkpoints,
            tasks=tasks)
        cfg = self.config
        self.render_mode = render_mode
        self.possible_agents: list[AgentID] = [f"agent_{i}" for i in range(cfg.num_agents)]
        self.agents: list[AgentID] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self._world = MAPFWorld(cfg, 1, pools=cfg.pools, lifelong=cfg.lifelong,
                                has_tasks=cfg.goal_source != "scenario")
        # infos come from templates alone while every agent has one checkpoint (one-shot)
        self._simple_tasks = cfg.goal_source == "scenario" and not cfg.lifelong
        self._max_cycles = cfg.max_cycles
        self._actions = np.zeros((1, cfg.num_agents), dtype=np.int64)
        self._dense = None if observation == "window" else DenseObserver(cfg.grid,
                                                                         cfg.obs_radius)
        self._obs_shape = (cfg.num_agents, *(obs_mod.window_shape(cfg.obs_radius)
                                             if self._dense is None else self._dense.shape))
        self._info_action_mask = bool(info_action_mask)
        self._info = InfoTables(obs_mod.static_action_masks(cfg.grid), self._info_action_mask)
        self._info_keys = np.zeros(cfg.num_agents, dtype=np.int64)
        self._all_false = dict.fromkeys(self.possible_agents, False)
        self._zero_rewards = dict.fromkeys(self.possible_agents, 0.0)
        self._no_observations = dict.fromkeys(self.possible_agents)
        self._obs_spaces: dict[AgentID, gymnasium.Space] = {}
        self._act_spaces: dict[AgentID, gymnasium.Space] = {}
        self.state_space = obs_mod.state_space(cfg.grid)
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._window: HumanWindow | None = None   # render_mode="human", opened on first render
        self._started = False
        self.build_observations = observations
        # the one-call step (_advance_fast): window observations, one goal per agent
        self._fast = self._dense is None and self._simple_tasks and not self._world.has_tasks
        self._bind_world()

    def _bind_world(self) -> None:
        """Views of the world's per-agent outputs read every step, and the step kernel's
        arguments, built on the first step (again after unpickling)."""
        w = self._world
        self._action_row = self._actions[0]   # the native AEC env's target
        self._row_rewards = w.rewards[0]
        self._row_terminated = w.terminated[0]
        self._row_truncated = w.truncated[0]
        self._fast_args: tuple | None = None
        self._fast_fn: Any = None

    # -- spaces ---------------------------------------------------------------------------------
    def _check_agent(self, agent: AgentID) -> None:
        if agent not in self._index:
            raise KeyError(f"expected an agent of possible_agents (agent_0 .. agent_"
                           f"{len(self.possible_agents) - 1}), found {agent!r}")

    def observation_space(self, agent: AgentID) -> gymnasium.Space:
        """The agent's observation space (the same object on every call)."""
        space = self._obs_spaces.get(agent)
        if space is None:
            self._check_agent(agent)
            space = obs_mod.observation_space(self.config.obs_radius,
                                              self.config.action_mask_in_obs)
            if self._dense is not None:
                box = gymnasium.spaces.Box(-1.0, 1.0, self._dense.shape, dtype=np.float32)
                space = box if not self.config.action_mask_in_obs else gymnasium.spaces.Dict(
                    {"observation": box, "action_mask": obs_mod.action_mask_space()})
            self._obs_spaces[agent] = space
        return space

    def action_space(self, agent: AgentID) -> gymnasium.Space:
        """``Discrete(5)`` (the same object on every call)."""
        space = self._act_spaces.get(agent)
        if space is None:
            self._check_agent(agent)
            space = gymnasium.spaces.Discrete(NUM_ACTIONS)
            self._act_spaces[agent] = space
        return space

    # -- properties -----------------------------------------------------------------------------
    @property
    def max_cycles(self) -> int:
        """Steps before truncation (settable between steps)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise EnvConfigError(f"expected max_cycles as an integer >= 1, found {value!r}")
        self._max_cycles = int(value)

    @property
    def build_observations(self) -> bool:
        """Whether ``reset``/``step`` build observations (else ``None`` per agent; settable)."""
        return self._build_observations

    @build_observations.setter
    def build_observations(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise EnvConfigError(f"expected observations / build_observations as a bool, found "
                                 f"{value!r}")
        self._build_observations = bool(value)

    @property
    def grid(self) -> GridMap:
        return self.config.grid

    @property
    def np_random(self) -> np.random.Generator:
        """The reset RNG (created unseeded on first use, like Gymnasium's)."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @property
    def num_steps(self) -> int:
        """Steps taken in the current episode."""
        return int(self._world.step_count[0])

    @property
    def positions(self) -> np.ndarray:
        """Current cell per agent, possible_agents order (a copy; removed agents: last cell)."""
        return self._world.positions[0].copy()

    @property
    def goals(self) -> np.ndarray:
        """Goal cell per agent, possible_agents order (a copy)."""
        return self._world.goals[0].copy()

    @property
    def at_goal(self) -> np.ndarray:
        """Whether each agent stands on its goal, possible_agents order (a copy)."""
        return self._world.at_goal[0].copy()

    @property
    def present(self) -> np.ndarray:
        """Whether each agent is on the map (False once removed), possible_agents order."""
        return self._world.active[0].copy()

    @property
    def headings(self) -> np.ndarray:
        """Action of each agent's last executed move (0 before any), possible_agents order."""
        return self._world.headings[0].copy()

    @property
    def episode_instance(self) -> Instance:
        """The instance the current episode started from."""
        self._require_reset()
        inst = self._world.instances[0]
        assert inst is not None
        return inst

    def agent_index(self, agent: AgentID) -> int:
        """Position of ``agent`` in ``possible_agents`` (and in every per-agent array)."""
        self._check_agent(agent)
        return self._index[agent]

    def instance(self) -> Instance:
        """The current state as an Instance: current positions as starts, and the goals.

        Agents are in ``possible_agents`` order. With ``on_goal="remove"`` only the agents still
        on the map are included (in ``possible_agents`` order, i.e. ``self.agents`` while the
        episode runs); removed agents no longer occupy cells and are not part of the problem.
        """
        self._require_reset()
        world = self._world
        if self.config.remove_on_goal:
            return world.current_instance(0, np.flatnonzero(world.active[0]))
        return world.current_instance(0)

    def task_state(self) -> TaskState:
        """Every agent's checkpoints and cursor (:class:`~mapf_env.envs.tasks.TaskState`).

        ``cells`` (int32 flat ids, agent-major), ``offsets`` (int32, N + 1), ``cursor`` (int32,
        N): agent ``i``'s checkpoints are ``cells[offsets[i]:offsets[i+1]]``, the visited ones
        those before ``cursor[i]``; ``goals[i]`` is the one at ``cursor[i]`` (the last one once
        all are visited). A snapshot: later steps do not change it.
        """
        self._require_reset()
        cfg = self.config
        state = self._world.task_state(0)
        source = "explicit" if cfg.goal_source == "scenario" else cfg.goal_source
        return TaskState(state.cells, state.offsets, state.cursor, mode=cfg.task_mode,
                         source=source)

    def upcoming_goals(self, count: int) -> TaskState:
        """:meth:`task_state` with every agent's sequence extended to at least ``count`` goals
        from its current one: in lifelong mode with a goal source (``"random"``,
        ``"warehouse"``) by the draws the env itself will make when the agent gets there
        (generated goal ``k`` depends only on the reset seed, the agent, ``k`` and goal
        ``k - 1``), so the answer equals the goals the env then assigns; other sequences as
        they are. The env's state is not changed. An expert that reads it knows the future
        goal list, as POGEMA hands it to RHCR (``global_lifelong_targets_xy``)."""
        state = self.task_state()
        world = self._world
        if not world.generate:
            return state
        from mapf_env.envs.tasks import extend_generated

        return extend_generated(state, count, int(world.task_key[0]), world.pool_cells,
                                world.pool_offsets)

    @property
    def goals_reached(self) -> np.ndarray:
        """Checkpoints visited per agent in the current episode, possible_agents order."""
        return self._world.task_cursor[0].copy()

    @property
    def task_mode(self) -> str:
        return self.config.task_mode

    def state(self) -> np.ndarray:
        """The ``(3, H, W)`` float32 picture: obstacles, agents on the map, their goals."""
        self._require_reset()
        w = self._world
        return obs_mod.build_state(self.config.grid, w.positions[0], w.goals[0], w.active[0])

    # -- episode --------------------------------------------------------------------------------
    def _require_reset(self) -> None:
        if not self._started:
            raise ResetNeeded("call reset() before using the env")

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode (module docstring, "Seeding"); returns ``(observations, infos)``."""
        if seed is not None or self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        instance = None if options is None else options.get("instance")
        cfg = self.config
        if instance is not None:
            instance = cfg.check_instance(instance)
            key, sequences = cfg.draw_key(self._np_random), None
        else:
            instance, key = cfg.draw_tasks(self._np_random)
            sequences = cfg.sequences
        self._world.load(0, instance, sequences, key, cfg.num_checkpoints)
        self._world.clear_outputs()
        if self._dense is not None:
            self._dense.reset()
        self._started = True
        self.agents = self.possible_agents[:]
        observations = self._observations(self._world.active, None)
        infos = self._infos(None, after_step=False)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: Mapping[AgentID, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance all live agents by one step (module docstring for the rules)."""
        if not self.agents:
            raise ResetNeeded("step() called without live agents (the episode is over, or "
                              "reset() was never called); call reset()")
        self._fill_actions(actions)
        return self._advance()

    def _advance(self) -> tuple[dict, dict, dict, dict, dict]:
        """:meth:`step` once ``self._actions`` holds the actions (the native AEC env fills it
        itself, skipping the dict)."""
        if self._fast and self._build_observations:
            return self._advance_fast()
        world = self._world
        live_before = self.agents
        remove = self.config.remove_on_goal
        world.max_cycles = self._max_cycles
        world.step(self._actions)
        # ``rows``: agents live at the start of the step; under "remove" they are the active
        # ones plus those this step removed
        rows = world.active
        if remove:
            rows = world.active | world.reached
            idx = np.flatnonzero(rows[0]).tolist()
        else:
            idx = None
        observations = self._observations(rows, idx)
        names = live_before
        if idx is None:   # filling a copy of a dict of all agents skips dict(zip)'s resizes
            rewards = self._zero_rewards.copy()
            rewards.update(zip(names, world.rewards[0].tolist(), strict=True))
        else:
            rewards = dict(zip(names, self._values(world.rewards[0].tolist(), idx), strict=True))
        terminations = self._flags(names, world.terminated[0], idx)
        truncations = self._flags(names, world.truncated[0], idx)
        infos = self._infos(idx)
        if world.env_done[0]:
            self.agents = []
        elif remove and world.reached[0].any():
            self.agents = [self.possible_agents[i] for i in np.flatnonzero(world.active[0])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _advance_fast(self) -> tuple[dict, dict, dict, dict, dict]:
        """:meth:`_advance` for window observations and one goal per agent: the step, the
        observations and the info keys in one kernel call (:func:`kernels.single_step_kernel`),
        through its compiled entry point, with arguments built once per episode. Returns the
        same as the general path."""
        world = self._world
        args = self._fast_args
        if args is None or world._tables_stale or args[13] is not world.tables:
            # (when they go stale: MAPFWorld.single_step_args)
            args = self._fast_args = world.single_step_args(
                self._actions, self._info.cell_pattern, self._info_keys)
            self._fast_fn = kernels.single_step_kernel   # the dispatcher, for one call
        out = np.empty(self._obs_shape, dtype=np.float32)
        fn = self._fast_fn
        code = fn(out, self._max_cycles, *args)
        if fn is kernels.single_step_kernel:
            self._fast_fn = kernels.compiled_entry(fn, (out, self._max_cycles, *args))
        if code >= 0:
            world._bad_action(self._actions, code)
        status = -1 - code
        names = self.agents   # live at the start of the step
        observations: dict[AgentID, Any]
        if len(names) == len(self.possible_agents):
            idx = None
            observations = dict(zip(names, out, strict=True))
            rewards = self._zero_rewards.copy()
            rewards.update(zip(names, self._row_rewards.tolist(), strict=True))
        else:
            idx = np.flatnonzero(world.live_rows[0]).tolist()
            observations = dict(zip(names, [out[i] for i in idx], strict=True))
            rewards = dict(zip(names, self._values(self._row_rewards.tolist(), idx),
                               strict=True))
        if self.config.action_mask_in_obs:
            masks = self._current_masks(idx)
            observations = {a: {"observation": o, "action_mask": m}
                            for (a, o), m in zip(observations.items(), masks, strict=True)}
        if status & 3 == 0 and idx is None:
            terminations = self._all_false.copy()
            truncations = self._all_false.copy()
        else:
            terminations = self._flags(names, self._row_terminated, idx)
            truncations = self._flags(names, self._row_truncated, idx)
        keys = self._info_keys.tolist()
        if idx is not None:
            keys = [keys[i] for i in idx]
        infos = dict(zip(names, map(dict.copy, map(self._info.templates.__getitem__, keys)),
                         strict=True))
        if status & 4:
            self.agents = []
        elif status & 8:
            self.agents = [self.possible_agents[i] for i in np.flatnonzero(world.active[0])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    @staticmethod
    def _values(values: list, idx: list[int] | None) -> list:
        return values if idx is None else [values[i] for i in idx]

    def _flags(self, names: list[AgentID], flags: np.ndarray,
               idx: list[int] | None) -> dict[AgentID, bool]:
        if not np.count_nonzero(flags):   # a third of ``flags.any()``'s cost on small arrays
            return self._all_false.copy() if idx is None else dict.fromkeys(names, False)
        return dict(zip(names, self._values(flags.tolist(), idx), strict=True))

    def _fill_actions(self, actions: Mapping[AgentID, Any]) -> None:
        if not isinstance(actions, Mapping):
            raise InvalidActionError(f"expected a dict from agent to action, found "
                                     f"{type(actions).__name__}")
        buf = self._actions[0]
        if not actions:
            buf[:] = 0
            return
        try:
            values = np.asarray(list(actions.values()))
        except ValueError:  # ragged values: reported by the slow path
            values = np.zeros(0)
        if values.dtype.kind not in "iu" or values.ndim != 1:
            values = self._coerce_actions(actions)
        if len(actions) == len(self.possible_agents) and list(actions) == self.possible_agents:
            buf[:] = values  # the usual dict, built over env.agents in order
            return
        unknown = actions.keys() - self._index.keys()
        if unknown:
            raise InvalidActionError(f"expected actions for agents of possible_agents, found "
                                     f"unknown {sorted(map(str, unknown))[:5]}")
        buf[:] = 0  # agents left out wait
        buf[np.fromiter(map(self._index.__getitem__, actions), dtype=np.int64,
                        count=len(actions))] = values

    def _coerce_actions(self, actions: Mapping[AgentID, Any]) -> np.ndarray:
        """Slow path: ``None`` means wait; anything else must be an integer."""
        out = np.zeros(len(actions), dtype=np.int64)
        for k, (agent, value) in enumerate(actions.items()):
            if value is None:
                continue
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
                    and not (isinstance(value, np.ndarray) and value.shape == ()
                             and value.dtype.kind in "iu"):
                raise InvalidActionError(f"expected an integer action in 0..{NUM_ACTIONS - 1} "
                                         f"for {agent}, found {value!r}")
            out[k] = int(value)
        return out

    def _observations(self, rows: np.ndarray, idx: list[int] | None) -> dict[AgentID, Any]:
        names = self.possible_agents if idx is None else [self.possible_agents[i] for i in idx]
        if not self._build_observations:
            return self._no_observations.copy() if idx is None else dict.fromkeys(names)
        out = np.empty(self._obs_shape, dtype=np.float32)
        if self._dense is None:
            self._world.observe(out, rows)
        else:
            w = self._world
            self._dense.observe(w.positions[0], w.goals[0], w.active[0],
                                rows=np.arange(out.shape[0]), step=int(w.step_count[0]), out=out)
            out[~w.active[0]] = 0.0
        windows = list(out) if idx is None else [out[i] for i in idx]
        if not self.config.action_mask_in_obs:
            return dict(zip(names, windows, strict=True))
        masks = self._current_masks(idx)
        return {a: {"observation": o, "action_mask": m}
                for a, o, m in zip(names, windows, masks, strict=True)}

    def _current_masks(self, idx: list[int] | None) -> list[np.ndarray]:
        patterns = self._info.cell_pattern[self._world.positions[0]].tolist()
        if idx is not None:
            patterns = [patterns[i] for i in idx]
        return list(map(self._info.masks.__getitem__, patterns))  # shared, read-only

    def _infos(self, idx: list[int] | None,
               after_step: bool = True) -> dict[AgentID, dict[str, Any]]:
        w = self._world
        kernels.info_keys_kernel(self._info.cell_pattern, w.positions, w.at_goal, w.collided,
                                 w.invalid, w.task_cursor, after_step and not w.has_tasks,
                                 self._info_keys)
        keys = self._info_keys.tolist()
        names = self.possible_agents
        if idx is not None:
            names = [names[i] for i in idx]
            keys = [keys[i] for i in idx]
        # C-level loops all the way: a fresh dict per agent, copied from its template
        infos = dict(zip(names, map(dict.copy, map(self._info.templates.__getitem__, keys)),
                         strict=True))
        if not self._simple_tasks:
            cursor = w.task_cursor[0]
            visited = cursor.tolist()
            index = np.minimum(cursor, w.task_len[0] - 1).tolist()
            if idx is not None:
                visited = [visited[i] for i in idx]
                index = [index[i] for i in idx]
            for info, k, v in zip(infos.values(), index, visited, strict=True):
                info["goal_index"] = k
                info["checkpoints_visited"] = v
        return infos

    # -- rendering ------------------------------------------------------------------------------
    def render(self) -> np.ndarray | str | None:
        """Render in ``render_mode``: an RGB array, a string, or None (human window / no mode)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without render_mode; pass render_mode= "
                                  "to parallel_env (one of human, rgb_array, ansi)")
            return None
        self._require_reset()
        w = self._world
        live = np.flatnonzero(w.active[0])
        if self.render_mode == "ansi":
            from mapf_env.render.ansi import render_ansi

            header = (f"step {self.num_steps}/{self._max_cycles}  on goal "
                      f"{int(w.num_on_goal[0])}/{self.config.num_agents}")
            return render_ansi(self.config.grid, w.positions[0, live], w.goals[0, live], header)
        from mapf_env.render.frame import draw_frame

        tasks = self.task_state()
        # checkpoint squares only where there is more than the goal to show
        several = tasks.mode == "lifelong" or tasks.cells.shape[0] > tasks.cursor.shape[0]
        frame = draw_frame(self.config.grid, w.positions[0, live], w.goals[0, live],
                           tile_size=self.config.tile_size, headings=w.headings[0, live],
                           agent_ids=live, checkpoints=tasks if several else None)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from mapf_env.render.window import HumanWindow

            self._window = HumanWindow("mapf_env: " + (self.config.grid.name or "map"),
                                       fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Close the human-mode window, if one is open."""
        if self._window is not None:
            self._window.close()
            self._window = None

    # -- pickling -------------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_window"] = None  # a display connection cannot travel; it reopens on render()
        del state["_info"]  # templates holding shared read-only masks, rebuilt on load
        for name in ("_action_row", "_row_rewards", "_row_terminated", "_row_truncated",
                     "_fast_args", "_fast_fn"):   # views and a compiled entry point
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._info = InfoTables(obs_mod.static_action_masks(self.config.grid),
                                 state.get("_info_action_mask", True))
        if "_fast" not in state:   # pickled before the one-call step existed
            self._fast = False
        self._bind_world()


MAPFParallelEnv.__doc__ = (MAPFParallelEnv.__doc__ or "") + "\n\n" + (__doc__ or "")
