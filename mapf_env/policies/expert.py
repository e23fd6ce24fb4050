"""ExpertPolicy: a MAPF planner driving the env, as the thesis's controller did.

Each ``act`` call reads the env's current state as an :class:`~mapf_env.core.instance.Instance`
(``env.unwrapped.instance()``: current positions as starts, the goals, agents in
``possible_agents`` order; with ``on_goal="remove"`` only the agents still on the map), asks the planner for paths when the replanning mode says so, and turns
the plan into one action per agent:

* The plan is kept as a ``(num_agents, T)`` array of cells, each path padded by waiting at its goal.
  ``plan[:, k]`` is where the agents should be ``k`` steps after the plan was made.
* The action of agent ``i`` at plan step ``k`` is the move from its current cell to
  ``plan[i, k + 1]``: wait when the path has ended (length 1 or ``k + 1 >= T``), and wait when that
  cell is not a neighbour of the current one (possible only with ``replan="once"`` after the env
  changed the outcome of a move).

Replanning modes:

* ``"every_step"`` (the thesis): a fresh plan from the current positions at every step. Agents
  already on their goals appear as agents whose start equals their goal (cost-0 paths that are
  still obstacles; the planner may move them aside and back).
* ``"on_deviation"``: plan once, then replan only when the observed positions differ from the
  plan's cells for the current step (``positions != plan[:, k]``) or the goals changed.
* ``"once"``: plan once per episode and follow that plan to its end (replanning only when the
  goals change).
* ``"periodic"`` (RHCR, :mod:`mapf_env.planners.rhcr`): a new plan every ``period`` steps
  (default: the planner's ``period`` attribute, else 1), or earlier when the positions leave the
  plan; goals that change in between do not trigger a replan (the agent waits at the goal it
  reached until the next plan), and each new plan replaces the old one (no ``switch`` rule: a
  windowed plan is only conflict-free for its window).

Goals that change (checkpoint sequences, lifelong mode): the instance always carries each
agent's *current* goal, so every mode replans toward it: a plan's goals are compared with the
instance's at every step, and a plan made for other goals is never kept (``"if_better"`` only
compares plans for the same goals). Planners treat a current goal as where the agent stays,
which for an intermediate checkpoint is conservative (the next one appears once it is visited);
agents whose current goals coincide cannot all stay there, which a planner without a window
(CBS, PBS) reports as a failure -- use a windowed planner (``"rhcr"``) or PIBT for lifelong
streams whose goals may coincide.

Switching plans (``switch=``): when the planner returns a plan while the current plan is still
consistent with the observed state, ``"if_better"`` (default) adopts the new plan only if its sum
of costs is lower than the rest of the current plan's, and ``"always"`` takes it unconditionally
(the thesis's controller, literally). The planner is called either way, so per-step runtimes are
recorded as in the thesis. ``"always"`` can livelock a suboptimal planner: a fresh PBS plan may
undo the previous step, then the next plan redoes it (observed on even-5 with 100 robots). With
``"if_better"`` the rest-of-plan cost never increases and falls by the number of agents still
moving at every step, so the episode ends with a sum of costs no larger than the first plan's.

With ``on_goal="remove"`` the rows of agents that left the map are dropped from the plan (they
were on their goals; the others' paths stay valid), so removal alone never triggers a replan.

When a planner call does not return ``"solved"`` (timeout, infeasible, node limit) the episode
goes on: the policy keeps following the previous plan — shifted to the current step — as long as
the positions still agree with it, otherwise every agent waits (and the next step calls the planner
again). The failure is reported in :attr:`ExpertPolicy.last_info` and counted in ``failures``.
Exceptions raised by the planner are not caught: they signal a bug, not a hard instance.
"""

from __future__ import annotations

import time
from typing import Any, Literal

import numba as nb
import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Planner, PlanResult, make_planner
from mapf_env.policies.base import ActInfo, instance_agents
from mapf_env.types import EnvLike

ReplanMode = Literal["every_step", "on_deviation", "once", "periodic"]
REPLAN_MODES: tuple[str, ...] = ("every_step", "on_deviation", "once", "periodic")
SwitchRule = Literal["if_better", "always"]
SWITCH_RULES: tuple[str, ...] = ("if_better", "always")


class ExpertPolicy:
    """Drive the env with a centralised MAPF planner.

    Args:
        planner: a registered planner name (``"pbs"``, ``"cbs"``, ``"pp"``; see
            :func:`mapf_env.planners.available_planners`) or an object with a ``solve(instance, *,
            time_limit, seed)`` method.
        replan: ``"every_step"``, ``"on_deviation"`` or ``"once"`` (module docstring).
        time_limit: seconds per planner call.
        switch: with a plan still being followed, adopt a fresh plan ``"if_better"`` (its sum of
            costs is lower than the rest of the current plan; default) or ``"always"`` (the
            thesis's controller taken literally; module docstring).
        seed: seed passed to every planner call; None uses the episode seed given to :meth:`reset`.
        name: label in records and plots; default the planner's name, plus the replan mode when it
            is not ``"every_step"`` (``"pbs"``, ``"cbs/on_deviation"``).
        **planner_options: keyword options for :func:`make_planner` (only with a planner name).

    Attributes:
        planner: the planner object.
        last_info: the :class:`ActInfo` of the latest ``act`` call.
        calls, failures: planner calls and failed calls in the current episode.
        needs_observations: False: ``act`` reads the state through
            ``env.unwrapped.instance()``, never the observations (so the evaluator turns the
            env's observation building off; :mod:`mapf_env.policies.base`).
    """

    needs_observations = False

    def __init__(self, planner: str | Planner, *, replan: ReplanMode = "every_step",
                 time_limit: float = 60.0, switch: SwitchRule = "if_better", seed: int | None = None,
                 name: str | None = None, period: int | None = None,
                 **planner_options: Any) -> None:
        if replan not in REPLAN_MODES:
            raise PlannerError(f"expected replan in {list(REPLAN_MODES)}, found {replan!r}")
        if switch not in SWITCH_RULES:
            raise PlannerError(f"expected switch in {list(SWITCH_RULES)}, found {switch!r}")
        if not float(time_limit) > 0:
            raise PlannerError(f"expected a positive time_limit in seconds, found {time_limit!r}")
        if isinstance(planner, str):
            self.planner = make_planner(planner, **planner_options)
        else:
            if planner_options:
                raise PlannerError(
                    "expected planner options only with a planner name, found options "
                    f"{sorted(planner_options)} for the planner object {planner!r}")
            if not callable(getattr(planner, "solve", None)):
                raise PlannerError(
                    f"expected a planner name or an object with a solve() method, found {planner!r}")
            self.planner = planner
        self.replan: ReplanMode = replan
        period = getattr(self.planner, "period", 1) if period is None else period
        if isinstance(period, bool) or int(period) < 1:
            raise PlannerError(f"expected period >= 1, found {period!r}")
        self.period = int(period)
        self.switch: SwitchRule = switch
        self.time_limit = float(time_limit)
        self.seed = seed
        planner_label = str(getattr(self.planner, "name", type(self.planner).__name__))
        self.name = name or (planner_label if replan == "every_step" else f"{planner_label}/{replan}")
        self.last_info: ActInfo | None = None
        self.calls = 0
        self.failures = 0
        self._plan: _Plan | None = None
        self._step = 0
        self._plan_agents: list[str] = []
        self._episode_seed: int | None = None
        self._ready = False

    # -- protocol ---------------------------------------------------------------------------------
    def reset(self, env: EnvLike, seed: int | None = None) -> None:
        """Forget the plan; remember the episode seed."""
        self._plan = None
        self._plan_agents = []
        self._step = 0
        self._episode_seed = seed
        self._ready = True
        self.last_info = None
        self.calls = 0
        self.failures = 0

    def act(self, env: EnvLike, observations: dict[str, Any]) -> dict[str, int]:
        """One action per agent in ``observations`` (module docstring for the rules).

        Agents in ``observations`` that are no longer part of the env's instance (removed with
        ``on_goal="remove"``) get a wait, which the env ignores.
        """
        if not self._ready:
            self.reset(env)
        instance = env.unwrapped.instance()
        agents = instance_agents(env, instance)
        self._align(agents)
        info = ActInfo(plan_source="previous")
        if self._needs_plan(instance):
            self._call_planner(instance, agents, info)
        actions = self._actions(instance)
        info.plan_cost = self._remaining_cost()
        if self._plan is not None:
            self._step += 1
        self.last_info = info
        values = actions.tolist()
        if list(observations) == agents:
            return dict(zip(agents, values, strict=True))
        row = {agent: i for i, agent in enumerate(agents)}
        return {agent: values[row[agent]] if agent in row else 0 for agent in observations}

    # -- plan bookkeeping ---------------------------------------------------------------------------
    @property
    def plan(self) -> np.ndarray | None:
        """The rest of the current plan: ``(num_agents, T')`` cells from the current step on,
        each path padded with its goal (None without a plan)."""
        return None if self._plan is None else self._plan.padded(self._step)

    def _align(self, agents: list[str]) -> None:
        """Keep the plan rows of the agents still in the instance (removed agents were on their
        goals and only stop being obstacles, so the rest of the plan stays valid)."""
        if self._plan is None or agents == self._plan_agents:
            return
        row = {agent: i for i, agent in enumerate(self._plan_agents)}
        if all(agent in row for agent in agents):
            self._plan = self._plan.subset(np.array([row[a] for a in agents], dtype=np.int64))
            self._plan_agents = list(agents)
        else:
            self._plan = None
            self._plan_agents = []

    def _remaining_cost(self) -> int:
        """Sum of costs of the rest of the current plan from the current step (-1 without one)."""
        return -1 if self._plan is None else self._plan.remaining_cost(self._step)

    def _consistent(self, instance: Instance) -> bool:
        """Whether the current plan can be followed from the observed state."""
        plan = self._plan
        if plan is None or plan.num_agents != instance.num_agents:
            return False
        return plan.follows(self._step, instance.starts, instance.goals)

    def _needs_plan(self, instance: Instance) -> bool:
        if self.replan == "every_step" or self._plan is None:
            return True
        if self.replan == "on_deviation":
            return not self._consistent(instance)
        if self.replan == "periodic":
            return self._step >= self.period or not np.array_equal(
                self._plan.cells(self._step), instance.starts)
        return not np.array_equal(self._plan.goals, instance.goals)   # "once": new goals

    def _call_planner(self, instance: Instance, agents: list[str], info: ActInfo) -> None:
        seed = self.seed if self.seed is not None else self._episode_seed
        start = time.perf_counter()
        result: PlanResult = self.planner.solve(instance, time_limit=self.time_limit, seed=seed)
        wall = time.perf_counter() - start
        self.calls += 1
        info.planner_called = True
        info.planner_status = str(result.status)
        info.planner_wall_s = wall
        info.planner_stats = result.stats
        if result.solved:
            plan = _Plan.checked(result, instance)
            if (self.switch == "if_better" and self.replan != "periodic"
                    and self._consistent(instance)
                    and plan.remaining_cost(0) >= self._remaining_cost()):
                info.plan_source = "previous"
                return
            self._plan = plan
            self._plan_agents = list(agents)
            self._step = 0
            info.plan_source = "new"
            return
        self.failures += 1
        info.failure = str(result.status)
        if self._consistent(instance):
            info.plan_source = "previous"
        else:
            self._plan = None
            self._plan_agents = []
            self._step = 0
            info.plan_source = "wait"

    def _actions(self, instance: Instance) -> np.ndarray:
        """Action per instance row, moving each agent to its next planned cell."""
        positions = instance.starts
        if self._plan is None:
            return np.zeros(positions.shape[0], dtype=np.int64)
        return self._plan.actions(self._step + 1, positions, instance.grid.neighbors)

    def __repr__(self) -> str:
        return (f"ExpertPolicy(planner={self.planner!r}, replan={self.replan!r}, "
                f"switch={self.switch!r}, time_limit={self.time_limit})")


class _Plan:
    """Paths stored back to back: agent ``i`` is ``flat[offsets[i] : offsets[i] + lengths[i]]``.

    Reading the cells of step ``k`` is one gather (``flat[offsets + min(k, lengths - 1)]``), so
    no padded ``(agents, T)`` matrix is built per planner call. ``costs`` are the per-agent costs
    from step 0; a path's cell at index ``cost - 1`` is off its goal and it stays on the goal from
    index ``cost`` on, so from step ``k`` the cost is ``max(cost - k, 0)``.
    """

    __slots__ = ("flat", "offsets", "lengths", "costs", "goals", "_next", "_cost_at")

    def __init__(self, flat: np.ndarray, offsets: np.ndarray, lengths: np.ndarray,
                 costs: np.ndarray, goals: np.ndarray) -> None:
        self.flat, self.offsets, self.lengths, self.costs = flat, offsets, lengths, costs
        self.goals = goals  # each path's last cell
        # (step, cells) of the latest actions() call: the next follows() reads one short array
        # instead of gathering from the paths, which a planner call has just pushed out of cache
        self._next: tuple[int, np.ndarray] | None = None
        self._cost_at = (-1, 0)  # (step, remaining_cost(step)): asked for twice per step

    @classmethod
    def checked(cls, result: PlanResult, instance: Instance) -> _Plan:
        """The plan of ``result``, after checking the planner kept its side of the contract
        (one non-empty path per agent, from its current cell to its goal)."""
        paths = result.paths
        n = len(paths)
        if n != instance.num_agents:
            raise PlannerError(f"expected {instance.num_agents} paths from the planner, "
                               f"found {n}")
        lengths = np.fromiter(map(len, paths), dtype=np.int64, count=n)
        flat = (np.concatenate(paths).astype(np.int32, copy=False) if n
                else np.zeros(0, dtype=np.int32))
        offsets = np.empty(n, dtype=np.int64)
        costs = np.empty(n, dtype=np.int64)
        bad = _check_plan_kernel(flat, lengths, instance.starts, instance.goals, offsets, costs)
        if bad >= 0:
            agent, problem = divmod(bad, 3)
            if problem == 0:
                raise PlannerError(f"expected a path for every agent, found an empty one for "
                                   f"{agent}")
            label, theirs, cell = (("start at its current cell", instance.starts, 0)
                                   if problem == 1 else ("end at its goal", instance.goals, -1))
            raise PlannerError(f"expected agent {agent}'s path to {label} "
                               f"{int(theirs[agent])}, found {int(paths[agent][cell])}")
        return cls(flat, offsets, lengths, costs, instance.goals)  # checked: the paths' ends

    @property
    def num_agents(self) -> int:
        return int(self.lengths.shape[0])

    def cells(self, step: int) -> np.ndarray:
        """Each agent's planned cell at ``step`` (its goal once its path has ended)."""
        return self.flat[self.offsets + np.minimum(step, self.lengths - 1)]

    def follows(self, step: int, positions: np.ndarray, goals: np.ndarray) -> bool:
        """Whether ``positions`` are the plan's cells at ``step`` and ``goals`` its goals."""
        if self._next is not None and self._next[0] == step:
            return _same_cells_kernel(self._next[1], positions, self.goals, goals)
        return _follows_kernel(self.flat, self.offsets, self.lengths, step, positions,
                               self.goals, goals)

    def actions(self, step: int, positions: np.ndarray, neighbors: np.ndarray) -> np.ndarray:
        """The action moving each agent from ``positions`` to its planned cell at ``step``
        (wait where that cell is not a neighbour)."""
        n = positions.shape[0]
        out = np.empty(n, dtype=np.int64)
        cells = np.empty(n, dtype=np.int32)
        _actions_kernel(self.flat, self.offsets, self.lengths, step, positions, neighbors, out,
                        cells)
        self._next = (step, cells)
        return out

    def remaining_cost(self, step: int) -> int:
        if self._cost_at[0] != step:
            self._cost_at = (step, _remaining_cost_kernel(self.costs, step))
        return self._cost_at[1]

    def subset(self, rows: np.ndarray) -> _Plan:
        plan = _Plan(self.flat, self.offsets[rows], self.lengths[rows], self.costs[rows],
                     self.goals[rows])
        if self._next is not None:
            plan._next = (self._next[0], self._next[1][rows])
        return plan

    def padded(self, step: int = 0) -> np.ndarray:
        """``(agents, T - step)`` cells from ``step`` on, padded with the goals."""
        horizon = max(int(self.lengths.max(initial=1)) - step, 1)
        steps = np.arange(step, step + horizon)[None, :]
        return self.flat[self.offsets[:, None] + np.minimum(steps, (self.lengths - 1)[:, None])]


# The plan's per-step work in numba: per-agent numpy expressions (gathers, comparisons, argmax)
# cost a few microseconds each and several times that right after a planner call has evicted
# the caches, which is when the expert runs them.
@nb.njit(cache=True, nogil=True)
def _check_plan_kernel(flat, lengths, starts, goals, offsets, costs):
    """Fill ``offsets`` and ``costs`` (trailing waits at the goal not counted) of the paths
    stored back to back in ``flat``; -1, or ``3 * agent + problem`` for the first agent with an
    empty path (problem 0), else the first not starting at ``starts`` (1), else the first not
    ending at ``goals`` (2)."""
    n = lengths.shape[0]
    at = 0
    for i in range(n):
        if lengths[i] == 0:
            return 3 * i
        offsets[i] = at
        at += lengths[i]
    for i in range(n):
        if flat[offsets[i]] != starts[i]:
            return 3 * i + 1
    for i in range(n):
        end = offsets[i] + lengths[i] - 1
        if flat[end] != goals[i]:
            return 3 * i + 2
        last = lengths[i] - 1
        while last > 0 and flat[offsets[i] + last - 1] == goals[i]:
            last -= 1
        costs[i] = last
    return -1


@nb.njit(cache=True, nogil=True)
def _follows_kernel(flat, offsets, lengths, step, positions, plan_goals, goals):
    for i in range(lengths.shape[0]):
        if flat[offsets[i] + min(step, lengths[i] - 1)] != positions[i] \
                or plan_goals[i] != goals[i]:
            return False
    return True


@nb.njit(cache=True, nogil=True)
def _same_cells_kernel(cells, positions, plan_goals, goals):
    for i in range(cells.shape[0]):
        if cells[i] != positions[i] or plan_goals[i] != goals[i]:
            return False
    return True


@nb.njit(cache=True, nogil=True)
def _actions_kernel(flat, offsets, lengths, step, positions, neighbors, out, cells):
    """Actions into ``out`` and the planned cells at ``step`` into ``cells``. Column 0 of
    ``neighbors`` is the cell itself, so a target equal to the position (or not adjacent to it)
    gives 0, wait."""
    for i in range(lengths.shape[0]):
        target = flat[offsets[i] + min(step, lengths[i] - 1)]
        cells[i] = target
        p = positions[i]
        action = 0
        for a in range(1, 5):
            if neighbors[p, a] == target:
                action = a
                break
        out[i] = action


@nb.njit(cache=True, nogil=True)
def _remaining_cost_kernel(costs, step):
    total = 0
    for i in range(costs.shape[0]):
        total += max(costs[i] - step, 0)
    return total
