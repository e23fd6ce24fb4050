"""RHCRPolicy: RHCR (windowed PBS every ``period`` steps) with new goals repaired in between.

RHCR (:mod:`mapf_env.planners.rhcr`) replans every ``h`` steps. In the env an agent learns its
next goal only when it reaches the current one, so between two replanning steps a plain
periodic expert leaves it waiting where it arrived. This policy repairs those agents at once:
on a step without a full replan, every agent whose current goal differs from its plan's goal
gets a new path from SIPP (:class:`~mapf_env.planners.sipp.SIPP`) that avoids the rest of all
other agents' planned paths within the rest of the window (``window - steps since the plan``,
at least the steps left until the next replan, since ``period <= window``); repaired agents are
avoided by the ones after them (agent order). An agent SIPP finds no such path for keeps its
old plan (it waits at its reached goal) and is repaired at the next step or replanned with
everyone at the next period. The plan therefore stays conflict-free up to the next replanning
step, and the env executes it exactly.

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

``make_policy("rhcr")`` returns this policy; ``"rhcr:repair=false"`` is the plain periodic
expert (``ExpertPolicy(RHCR(), replan="periodic")``), and ``"rhcr:max_hl_nodes=200"`` bounds
each PBS call by priority-tree nodes.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.reservation import ROLE_HARD, ROLE_IGNORE, PathTable
from mapf_env.planners.rhcr import RHCR
from mapf_env.planners.sipp import SIPP
from mapf_env.policies.base import ActInfo
from mapf_env.policies.expert import ExpertPolicy, _check_plan_kernel, _Plan
from mapf_env.policies.pibt import PIBTPolicy

__all__ = ["RHCRPolicy"]


class RHCRPolicy(ExpertPolicy):
    """RHCR through the env (module docstring).

    Args:
        window, period: RHCR's ``w`` and ``h`` (:class:`~mapf_env.planners.rhcr.RHCR`).
        repair: plan agents with new goals between replanning steps (default True).
        fallback: ``"pibt"`` (default) or ``"wait"``: what drives the agents after a failed
            replanning call (module docstring).
        fallback_steps: steps driven by the fallback after a failure (default ``period``),
            doubled after each further failure in a row up to ``fallback_cap`` (default 64).
        max_hl_nodes: PBS's priority-tree node budget per call (default 300; None: unbounded).
        lanes: the fallback is :class:`~mapf_env.policies.lanes.LanePIBTPolicy` with this lane
            penalty (``"rhcr:lanes=2"``); None (default): plain PIBT.
        time_limit, seed, name: as :class:`ExpertPolicy`.
        **pbs_options: further :class:`~mapf_env.planners.rhcr.RHCR` options
            (``max_hl_nodes``, ``conflict_selection``, ``max_ll_nodes``).

    Attributes:
        repairs: agents given a repaired path in the current episode.
        fallback_steps_taken: steps driven by the fallback in the current episode.
    """

    def __init__(self, *, window: int = 10, period: int = 5, repair: bool = True,
                 fallback: str = "pibt", fallback_steps: int | None = None,
                 fallback_cap: int = 64, max_hl_nodes: int | None = 300, lanes: int | None = None,
                 time_limit: float = 60.0, seed: int | None = None, name: str | None = None,
                 **pbs_options: Any) -> None:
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

    def _needs_plan(self, instance: Instance) -> bool:
        plan = self._plan
        if plan is None or plan.num_agents != instance.num_agents or self._since >= self.period:
            return True
        return not np.array_equal(plan.cells(self._step), instance.starts)

    def _call_planner(self, instance: Instance, agents: list[str], info: ActInfo) -> None:
        super()._call_planner(instance, agents, info)
        if info.plan_source == "new":
            self._since = 0
            self._streak = 0
        elif info.failure and self._pibt is not None:
            self._plan = None   # PIBT drives until the next call; no stale windowed plan
            self._plan_agents = []
            self._left = min(self.fallback_cap, self.fallback_steps << min(self._streak, 30))
            self._streak += 1

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        if not self._ready:
            self.reset(env)
        if self._left > 0:
            return self._fallback_act(env, observations, ActInfo(plan_source="policy"))
        if self.repair and self._plan is not None:
            instance = env.unwrapped.instance()
            if not self._needs_plan(instance):
                changed = np.flatnonzero(self._plan.goals != instance.goals)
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
        # one SIPP (one workspace, one distance matrix) for all agents repaired in this step
        sipp = SIPP(Instance.trusted(grid, instance.starts[changed], instance.goals[changed]))
        for k, a in enumerate(changed.tolist()):
            role[a] = ROLE_IGNORE
            result = sipp.plan(k, table, role)
            role[a] = ROLE_HARD
            if result.path is None:
                continue
            paths[a] = result.path.astype(np.int32)
            table.set_path(a, paths[a])
            goals[a] = instance.goals[a]
            self.repairs += 1
        self._plan = _plan_of(paths, instance.starts, goals)
        self._step = 0


def _plan_of(paths: list[np.ndarray], starts: np.ndarray, goals: np.ndarray) -> _Plan:
    lengths = np.fromiter(map(len, paths), dtype=np.int64, count=len(paths))
    flat = np.concatenate(paths).astype(np.int32, copy=False)
    offsets = np.empty(len(paths), dtype=np.int64)
    costs = np.empty(len(paths), dtype=np.int64)
    bad = _check_plan_kernel(flat, lengths, starts, goals, offsets, costs)
    assert bad < 0, "a repaired plan starts at the current cells and ends at its goals"
    return _Plan(flat, offsets, lengths, costs, goals)
