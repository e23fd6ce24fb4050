"""RHCRPolicy: RHCR (windowed PBS every ``period`` steps) through upcoming goals, along lanes.

RHCR (:mod:`mapf_env.planners.rhcr`) replans every ``h`` steps (``period``) and resolves
collisions for ``w`` steps (``window``). Three things decide how well it does in the env:

* **Upcoming goals (an information assumption).** At each replanning step every agent is
  planned through its current goal and then its next goals, taken in order while their
  Manhattan length from the agent's cell (through the goals) is at most ``lookahead``
  (default ``period``); consecutive equal goals count once, and an agent standing on its
  current goal gets only that goal. This is the rule of POGEMA-benchmark's RHCR and of the
  authors' code (goals appended while the Manhattan length stays within the simulation
  window), which receives every agent's whole goal list at reset
  (``global_lifelong_targets_xy``). The policy reads them from
  ``env.unwrapped.upcoming_goals(k)``: explicit sequences and task files (POGEMA's protocol)
  as given, a generated lifelong stream (``goals="random"`` / ``"warehouse"``) extended by the
  draws the env will make (they depend only on the reset seed, the agent, the goal's index and
  the previous goal), so the policy knows exactly the goals the env will assign; envs with
  only ``task_state()`` give the goals they hold. ``lookahead=0`` plans to current goals only
  (the previous rule).
* **Lanes.** With ``lanes=k`` (default 2) PBS's low level
  (:class:`~mapf_env.planners.sipp_chain.ChainSIPP`) takes the one-way lane cost-to-go of
  :mod:`mapf_env.policies.lanes` as its heuristic: a move against a through corridor's
  direction counts ``1 + k`` there, so the search prefers paths along the lanes and opposite
  flows use different corridors (paths need not be shortest; they stay collision-free within
  the window). The fallback below is the lane PIBT. Lanes pay where opposite flows meet and
  cost detours where they do not, so by default (``plan_lanes="auto"``) the heuristic uses
  them only on a crowded map, at least ``crowded`` (0.04) agents per free cell, and BFS
  distances below that (on POGEMA's warehouse, 1,278 free cells: lanes from 52 agents on;
  the threshold lies between the measured 32 agents, where lanes lost 0.02 goals per step,
  and 64, where they gained 0.1; docs/lifelong.md). ``plan_lanes=k`` fixes the heuristic's
  penalty; ``lanes=0`` gives BFS distances and plain PIBT. On maps without through corridors
  the lane costs are the distances.
* **Repair.** On a step without a full replan, every agent that has visited all the goals of
  its plan and has a new one gets a new path at once (through its next goals, as above) that
  avoids the rest of all other agents' planned paths within the rest of the window (``window -
  steps since the plan``, at least the steps left until the next replan, since ``period <=
  window``); repaired agents are avoided by the ones after them (agent order). An agent for
  which no such path exists keeps its old plan (it waits at its reached goal) and is repaired
  at the next step or replanned with everyone at the next period. The plan therefore stays
  conflict-free up to the next replanning step, and the env executes it exactly.

When a replanning call fails (PBS's priority tree exhausted, its node budget ``max_hl_nodes``
spent, or the time limit hit), the policy does not wait and call PBS again at the next step,
which at high density made every step a failed call (160 agents: 1,279 failed calls, 216 s for
one episode). With ``fallback="pibt"`` (default) it drops the windowed plan and drives all agents
with PIBT (:class:`~mapf_env.policies.pibt.PIBTPolicy`, one step kernel, conflict-free) for
``fallback_steps`` steps (default ``period``), counting the failing step as the first; then it
calls PBS again. Consecutive failures back off: after the k-th failed call in a row PIBT drives
``fallback_steps * 2**(k-1)`` steps, at most ``fallback_cap`` (default 64); a solved call resets
the count. Each call is bounded by ``max_hl_nodes`` priority-tree nodes (default 300; on POGEMA's
warehouse at window 10 the solved calls took a median of about 110-150 nodes at 96 agents and
about 250-280 at 128, at most about 630). Where PBS keeps failing (192 agents on POGEMA's
warehouse) an episode therefore costs a handful of failed calls instead of one per step.
``"rhcr:max_hl_nodes=1000"`` fails less often at 128 agents, at about twice the time.
``fallback="wait"`` keeps the plain expert's rule (follow the previous plan while the positions
agree, else wait; call PBS at the next step).

``make_policy("rhcr")`` returns this policy; ``"rhcr:repair=false"`` does not repair between
replanning steps, ``"rhcr:window=10:lanes=0:lookahead=0:restarts=0"`` is the previous
session's default (window 10, current goals only, no lanes, one PBS call per replanning step),
and ``"rhcr:max_hl_nodes=200"`` bounds each PBS call by priority-tree nodes.
"""

from __future__ import annotations

import time
from typing import Any, cast

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import PlanResult
from mapf_env.planners.reservation import ROLE_HARD, ROLE_IGNORE, PathTable
from mapf_env.planners.rhcr import RHCR
from mapf_env.planners.sipp import SIPP
from mapf_env.planners.sipp_chain import ChainSIPP, DistanceCache
from mapf_env.policies.base import ActInfo
from mapf_env.policies.expert import ExpertPolicy, _check_plan_kernel, _Plan
from mapf_env.policies.pibt import PIBTPolicy

__all__ = ["RHCRPolicy"]


class RHCRPolicy(ExpertPolicy):
    """RHCR through the env (module docstring).

    Args:
        window, period: RHCR's ``w`` and ``h`` (:class:`~mapf_env.planners.rhcr.RHCR`;
            default 20 and 5: POGEMA-benchmark ran w = 10, but w = 20 measured better at every
            agent count of its warehouse protocol, docs/lifelong.md).
        repair: plan agents with new goals between replanning steps (default True).
        fallback: ``"pibt"`` (default) or ``"wait"``: what drives the agents after a failed
            replanning call (module docstring).
        fallback_steps: steps driven by the fallback after a failure (default ``period``),
            doubled after each further failure in a row up to ``fallback_cap`` (default 64).
        max_hl_nodes: PBS's priority-tree node budget per call (default 300; None: unbounded).
        lanes: one-way lane penalty (:mod:`mapf_env.policies.lanes`; default 2): the fallback
            is :class:`~mapf_env.policies.lanes.LanePIBTPolicy` with it, and PBS's low level
            steers by the lane cost-to-go (``plan_lanes``); 0 or None: plain PIBT and BFS.
        lookahead: plan through the upcoming goals while their Manhattan length from the
            agent is at most this (default ``period``, POGEMA-benchmark's rule); 0: current
            goals only (module docstring).
        plan_lanes: the lane penalty of the low level's heuristic: ``"auto"`` (default):
            ``lanes`` when the map is crowded (agents per free cell at least ``crowded``,
            default 0.04), else 0; an int: always that; 0: BFS distances, the earliest paths.
        restarts: more PBS calls per replanning step with the agents in random orders (seeded
            by ``seed`` / the episode seed); the plan with the smallest sum of path lengths
            wins (default 3).
        time_limit, seed, name: as :class:`ExpertPolicy`.
        **pbs_options: further :class:`~mapf_env.planners.rhcr.RHCR` options
            (``max_hl_nodes``, ``conflict_selection``, ``max_ll_nodes``).

    Attributes:
        repairs: agents given a repaired path in the current episode.
        fallback_steps_taken: steps driven by the fallback in the current episode.
    """

    def __init__(self, *, window: int = 20, period: int = 5, repair: bool = True,
                 fallback: str = "pibt", fallback_steps: int | None = None,
                 fallback_cap: int = 64, max_hl_nodes: int | None = 300, lanes: int | None = 2,
                 lookahead: int | None = None, plan_lanes: int | str | None = "auto",
                 crowded: float = 0.04, restarts: int = 3, time_limit: float = 60.0, seed: int | None = None,
                 name: str | None = None, **pbs_options: Any) -> None:
        super().__init__(RHCR(window=window, period=period, max_hl_nodes=max_hl_nodes,
                              **pbs_options), replan="periodic",
                         time_limit=time_limit, seed=seed, name=name or "rhcr")
        if fallback not in ("pibt", "wait"):
            raise PlannerError(f"expected fallback 'pibt' or 'wait', found {fallback!r}")
        steps = self.period if fallback_steps is None else fallback_steps
        if isinstance(steps, bool) or int(steps) < 1:
            raise PlannerError(f"expected fallback_steps >= 1, found {fallback_steps!r}")
        self.repair = bool(repair)
        self.fallback = fallback
        self.fallback_steps = int(steps)
        if isinstance(fallback_cap, bool) or int(fallback_cap) < self.fallback_steps:
            raise PlannerError(f"expected fallback_cap >= fallback_steps ({self.fallback_steps}), "
                               f"found {fallback_cap!r}")
        self.fallback_cap = int(fallback_cap)
        horizon = self.period if lookahead is None else lookahead
        if isinstance(horizon, bool) or int(horizon) < 0:
            raise PlannerError(f"expected lookahead >= 0 or None, found {lookahead!r}")
        self.lookahead = int(horizon)
        auto = plan_lanes == "auto"
        for label, value in (("lanes", lanes), ("plan_lanes", None if auto else plan_lanes),
                             ("restarts", restarts)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 0):
                raise PlannerError(f"expected {label} >= 0 or None, found {value!r}")
        if not 0.0 <= float(crowded) <= 1.0:
            raise PlannerError(f"expected 0 <= crowded <= 1, found {crowded!r}")
        lanes = int(lanes) if lanes else None   # 0: no lanes
        self.lanes = lanes
        self.auto_lanes = auto and lanes is not None
        plan = lanes if auto or plan_lanes is None else int(cast(int, plan_lanes))
        self.plan_lanes = plan or None
        self.crowded = float(crowded)
        self.restarts = int(restarts)
        self._distances: DistanceCache | None = None
        self._distances_key: tuple[int, int | None] | None = None
        self._env: Any = None
        self._plan_end = np.zeros(0, dtype=np.int64)   # cursor once a plan's goals are visited
        self._rng = np.random.default_rng(seed)
        self._pibt: PIBTPolicy | None = None
        if fallback == "pibt" and lanes is not None:
            from mapf_env.policies.lanes import LanePIBTPolicy

            self._pibt = LanePIBTPolicy(penalty=lanes, seed=seed, name="rhcr-fallback")
        elif fallback == "pibt":
            self._pibt = PIBTPolicy(seed=seed, name="rhcr-fallback")
        self.repairs = 0
        self.fallback_steps_taken = 0
        self._since = 0
        self._left = 0   # fallback steps still to drive
        self._streak = 0   # failed calls in a row

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        if self._pibt is not None:
            self._pibt.reset(env, seed)
        self.repairs = 0
        self.fallback_steps_taken = 0
        self._since = 0
        self._left = 0
        self._streak = 0
        self._plan_end = np.zeros(0, dtype=np.int64)
        self._env = env
        self._rng = np.random.default_rng(self.seed if self.seed is not None else seed)

    def _needs_plan(self, instance: Instance) -> bool:
        plan = self._plan
        if plan is None or plan.num_agents != instance.num_agents or self._since >= self.period:
            return True
        return not np.array_equal(plan.cells(self._step), instance.starts)

    def _call_planner(self, instance: Instance, agents: list[str], info: ActInfo) -> None:
        upcoming = self._upcoming(instance)
        if upcoming is None:
            super()._call_planner(instance, agents, info)
            self._plan_end = np.zeros(0, dtype=np.int64)
        else:
            self._call_sequences(instance, agents, info, *upcoming)
        if info.plan_source == "new":
            self._since = 0
            self._streak = 0
        elif info.failure and self._pibt is not None:
            self._plan = None   # PIBT drives until the next call; no stale windowed plan
            self._plan_agents = []
            self._left = min(self.fallback_cap, self.fallback_steps << min(self._streak, 30))
            self._streak += 1

    def _upcoming(self, instance: Instance,
                  rows: np.ndarray | None = None) -> tuple[list[np.ndarray], np.ndarray] | None:
        """Goal sequences to plan through (module docstring), or None for current goals only
        (``lookahead=0``, or an env without ``task_state()`` for these agents)."""
        env = getattr(self._env, "unwrapped", None)
        ahead = getattr(env, "upcoming_goals", None)
        getter = getattr(env, "task_state", None)
        if self.lookahead == 0 or getter is None:
            return None
        # each further goal differs from the one before it, so lookahead + 1 goals past the
        # current one are the most the Manhattan rule can take
        state = getter() if ahead is None else ahead(self.lookahead + 2)
        if state.num_agents != instance.num_agents:
            return None
        if rows is None:
            rows = np.arange(instance.num_agents)
        return _sequences(state, instance, self.lookahead, rows)

    def _call_sequences(self, instance: Instance, agents: list[str], info: ActInfo,
                        sequences: list[np.ndarray], ends: np.ndarray) -> None:
        """The planner call of :meth:`ExpertPolicy._call_planner`, through goal sequences."""
        planner = cast(RHCR, self.planner)
        start = time.perf_counter()
        result = planner.solve_sequences(instance, sequences, time_limit=self.time_limit,
                                         distances=self._cache(instance))
        if result.solved and self.restarts:
            result = self._restart(instance, sequences, result, start)
        self.calls += 1
        info.planner_called = True
        info.planner_status = str(result.status)
        info.planner_wall_s = time.perf_counter() - start
        info.planner_stats = result.stats
        if result.solved:
            last = np.fromiter((int(q[-1]) for q in sequences), dtype=np.int32,
                               count=len(sequences))
            self._plan = _plan_of([np.asarray(p, dtype=np.int32) for p in result.paths],
                                  instance.starts, last)
            self._plan_agents = list(agents)
            self._step = 0
            self._plan_end = ends
            info.plan_source = "new"
            return
        self.failures += 1
        info.failure = str(result.status)
        self._plan = None   # with fallback="wait": every agent waits, PBS is called next step
        self._plan_agents = []
        self._step = 0
        info.plan_source = "wait"

    def _restart(self, instance: Instance, sequences: list[np.ndarray], best: PlanResult,
                 start: float) -> PlanResult:
        """``restarts`` more PBS calls with the agents in random orders (the root plans them
        in order, each avoiding the earlier ones where that costs nothing); the solution with
        the smallest sum of path lengths wins (ties: the earlier one)."""
        planner = cast(RHCR, self.planner)
        cost = sum(len(p) for p in best.paths)
        for _ in range(self.restarts):
            left = self.time_limit - (time.perf_counter() - start)
            if left <= 0:
                break
            perm = self._rng.permutation(instance.num_agents)
            shuffled = Instance.trusted(instance.grid, instance.starts[perm],
                                        instance.goals[perm])
            other = planner.solve_sequences(shuffled, [sequences[i] for i in perm],
                                            time_limit=left, distances=self._cache(instance))
            if not other.solved or sum(len(p) for p in other.paths) >= cost:
                continue
            paths: list[np.ndarray] = [other.paths[0]] * len(perm)
            for k, i in enumerate(perm.tolist()):
                paths[i] = other.paths[k]
            cost = sum(len(p) for p in paths)
            best = PlanResult(other.status, paths, other.stats)
        return best

    def _penalty(self, instance: Instance) -> int | None:
        """The heuristic's lane penalty for this instance: ``plan_lanes``, or with
        ``plan_lanes="auto"`` the ``lanes`` penalty only when the map is crowded (agents per
        free cell at least ``crowded``)."""
        if not self.auto_lanes:
            return self.plan_lanes
        free = int(np.count_nonzero(instance.grid.neighbors[:, 0] >= 0))
        return self.lanes if instance.num_agents >= self.crowded * free else None

    def _cache(self, instance: Instance) -> DistanceCache:
        """The low level's cost-to-go rows: BFS, or lane costs (:meth:`_penalty`)."""
        grid = instance.grid
        penalty = self._penalty(instance)
        key = (id(grid), penalty)
        if self._distances is None or self._distances_key != key:
            fill = None
            if penalty:
                from mapf_env.policies.lanes import lane_costs, lane_distances

                cost = lane_costs(grid, penalty)

                def fill(cell: int) -> np.ndarray:
                    return lane_distances(grid, cost, np.array([cell]))[0]
            self._distances = DistanceCache(grid, fill)
            self._distances_key = key
        return self._distances

    def _changed(self, instance: Instance) -> np.ndarray:
        """Agents to repair: those whose current goal is not (or no longer) in their plan."""
        plan = self._plan
        assert plan is not None
        if self._plan_end.shape[0] == plan.num_agents:
            visited = np.asarray(self._env.unwrapped.goals_reached)
            return np.flatnonzero((visited >= self._plan_end) & (plan.goals != instance.goals))
        return np.flatnonzero(plan.goals != instance.goals)

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        if not self._ready:
            self.reset(env)
        self._env = env
        if self._left > 0:
            return self._fallback_act(env, observations, ActInfo(plan_source="policy"))
        if self.repair and self._plan is not None:
            instance = env.unwrapped.instance()
            if not self._needs_plan(instance):
                changed = self._changed(instance)
                if changed.size:
                    self._repair(instance, changed)
        actions = super().act(env, observations)
        self._since += 1
        if self._left > 0:   # this step's call failed: PIBT moves from this step on
            assert self.last_info is not None
            return self._fallback_act(env, observations, self.last_info)
        return actions

    def _fallback_act(self, env: Any, observations: dict[str, Any],
                      info: ActInfo) -> dict[str, int]:
        assert self._pibt is not None
        self._left -= 1
        self.fallback_steps_taken += 1
        info.plan_source = "policy"
        self.last_info = info
        return self._pibt.act(env, observations)

    def _repair(self, instance: Instance, changed: np.ndarray) -> None:
        plan = self._plan
        assert plan is not None
        n = plan.num_agents
        # agent i's planned cells from now on: a view into the plan's flat paths
        first = plan.offsets + np.minimum(self._step, plan.lengths - 1)
        ends = plan.offsets + plan.lengths
        flat = plan.flat
        paths = [flat[a:b] for a, b in zip(first.tolist(), ends.tolist(), strict=True)]
        horizon = cast(RHCR, self.planner).window
        assert horizon is not None   # an RHCR planner always has a window
        window = max(1, int(horizon) - self._since)
        grid = instance.grid
        table = PathTable(grid.num_cells, n, capacity=2 * sum(len(p) for p in paths) + 16,
                          window=window)
        for i, path in enumerate(paths):
            table.set_path(i, path)
        role = np.full(n, ROLE_HARD, dtype=np.int8)
        goals = plan.goals.copy()
        sub = Instance.trusted(grid, instance.starts[changed], instance.goals[changed])
        upcoming = self._upcoming(instance, changed) if self._plan_end.shape[0] == n else None
        # one search (one workspace, one distance matrix) for all agents repaired in this step
        sipp: SIPP | ChainSIPP
        if upcoming is None:
            sipp = SIPP(sub)
        else:
            sipp = ChainSIPP(sub, upcoming[0], distances=self._cache(instance))
        for k, a in enumerate(changed.tolist()):
            role[a] = ROLE_IGNORE
            result = sipp.plan(k, table, role)
            role[a] = ROLE_HARD
            if result.path is None:
                continue
            paths[a] = result.path.astype(np.int32)
            table.set_path(a, paths[a])
            goals[a] = paths[a][-1]
            if upcoming is not None:
                self._plan_end[a] = upcoming[1][k]
            self.repairs += 1
        self._plan = _plan_of(paths, instance.starts, goals)
        self._step = 0


def _sequences(state: Any, instance: Instance, horizon: int,
               rows: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Per agent in ``rows``: its current goal, then its next goals from the task state while
    the Manhattan length from its cell through the goals so far is at most ``horizon``
    (POGEMA-benchmark's RHCR rule, with its ``simulation_window``); consecutive equal goals
    once (the env visits them in one step). An agent standing on its current goal gets only
    that goal (a visit needs a step). Also the cursor each agent has once the sequence is
    visited."""
    width = instance.grid.width
    cells, offsets, cursor = state.cells, state.offsets, state.cursor
    sequences: list[np.ndarray] = []
    ends = np.empty(rows.shape[0], dtype=np.int64)
    for k, i in enumerate(rows.tolist()):
        here, goal = int(instance.starts[i]), int(instance.goals[i])
        lo, hi = int(offsets[i]), int(offsets[i + 1])
        nxt = lo + int(cursor[i]) + 1
        seq = [goal]
        if here != goal:
            length = abs(here // width - goal // width) + abs(here % width - goal % width)
            prev = goal
            while length <= horizon and nxt < hi:
                cell = int(cells[nxt])
                nxt += 1
                if cell == prev:
                    continue
                length += abs(prev // width - cell // width) + abs(prev % width - cell % width)
                seq.append(cell)
                prev = cell
        sequences.append(np.array(seq, dtype=np.int32))
        ends[k] = nxt - lo
    return sequences, ends


def _plan_of(paths: list[np.ndarray], starts: np.ndarray, goals: np.ndarray) -> _Plan:
    lengths = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    flat = np.concatenate(paths).astype(np.int32, copy=False)
    offsets = np.empty(len(paths), dtype=np.int64)
    costs = np.empty(len(paths), dtype=np.int64)
    bad = _check_plan_kernel(flat, lengths, starts, goals, offsets, costs)
    assert bad < 0, "a repaired plan starts at the current cells and ends at its goals"
    return _Plan(flat, offsets, lengths, costs, goals)
