"""RHCR: windowed PBS plans are conflict-free within the window; the env executes them."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env import GridMap, Instance, PlannerError
from mapf_env.evaluation import run_episode
from mapf_env.planners import make_planner, validate_solution
from mapf_env.planners.pbs import PBS
from mapf_env.planners.rhcr import RHCR
from mapf_env.policies import ExpertPolicy, make_policy
from mapf_env.policies.rhcr import RHCRPolicy

# two agents swap ends of a corridor with one side pocket: classic PBS has to order them for
# the whole horizon; with a window of 1 only the first step must be free of collisions
CORRIDOR = GridMap.from_ascii(".....\n@.@@@", name="pocket")


def _instance(grid, starts, goals):
    return Instance(grid, grid.cell_ids(np.array(starts)), grid.cell_ids(np.array(goals)))


def test_window__later_collisions_are_ignored():
    inst = _instance(CORRIDOR, [(0, 0), (0, 4)], [(0, 4), (0, 0)])
    result = RHCR(window=1, period=1).solve(inst, time_limit=600.0)
    assert result.status == "solved"
    assert validate_solution(inst, result.paths, window=1) == []
    # the straight shortest paths meet after step 1: ignored by the windowed planner
    assert validate_solution(inst, result.paths) != []
    full = PBS().solve(inst, time_limit=600.0)
    assert full.status == "solved" and validate_solution(inst, full.paths) == []


@pytest.mark.parametrize("window", [1, 2, 3, 5, 8])
def test_window__random_instances_conflict_free_within_the_window(window):
    grid = mapf_env.maps.random_map(12, 12, 0.2, seed=3)
    from mapf_env.maps.scenarios import generate_instance

    for seed in range(4):
        inst = generate_instance(grid, 25, seed=seed)
        result = RHCR(window=window, period=1).solve(inst, time_limit=600.0)
        assert result.status == "solved"
        assert validate_solution(inst, result.paths, window=window) == []
        assert result.stats.extra["window"] == window


def test_options_and_registry():
    planner = make_planner("rhcr", window=7, period=3)
    assert isinstance(planner, RHCR) and planner.window == 7 and planner.period == 3
    with pytest.raises(PlannerError):
        RHCR(window=2, period=3)
    with pytest.raises(PlannerError):
        PBS(window=0)
    policy = make_policy("rhcr:window=6:period=2")
    assert isinstance(policy, RHCRPolicy) and policy.replan == "periodic" and policy.repair
    assert policy.period == 2 and policy.name == "rhcr:window=6:period=2"
    assert not make_policy("rhcr:repair=false").repair


class _Recorder(ExpertPolicy):
    """RHCR policy that keeps each new plan and the step it was made."""

    def __init__(self, **kw):
        super().__init__(RHCR(**kw), replan="periodic")
        self.plans = []

    def act(self, env, observations):
        actions = super().act(env, observations)
        if self.last_info.plan_source == "new":
            self.plans.append((env.unwrapped.num_steps, self._plan.padded(0)))
        return actions


def test_env_executes_the_windowed_plans_exactly_in_lifelong_mode():
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    env = mapf_env.parallel_env(grid, None, num_agents=12, goals="warehouse",
                                task_mode="lifelong", max_cycles=60)
    policy = _Recorder(window=4, period=3)
    trail = []
    rec = run_episode(env, policy, seed=2,
                      on_step=lambda e, s: trail.append(e.unwrapped.positions))
    assert rec.planner_failures == 0 and rec.num_steps == 60
    assert sum(s.collisions for s in rec.steps) == 0   # nothing blocked: plans executed
    assert sum(rec.goals_reached) > 0
    for t0, plan in policy.plans:
        # the first `period` planned steps are exactly where the agents went
        for k in range(1, 4):
            if t0 + k - 1 < len(trail):
                assert trail[t0 + k - 1].tolist() == plan[:, min(k, plan.shape[1] - 1)].tolist()
    assert {t0 for t0, _ in policy.plans} >= {0, 3, 6}


class _Checked(RHCRPolicy):
    """RHCRPolicy that validates its plan (rest of the window) at every step."""

    def act(self, env, observations):
        actions = super().act(env, observations)
        inst = env.unwrapped.instance()
        rest = self._plan.padded(self._step - 1)
        paths = [row for row in rest]
        goals = Instance.trusted(inst.grid, inst.starts, rest[:, -1])
        left = self.period - self._since + 1
        assert validate_solution(goals, paths, window=max(left, 1)) == []
        return actions


def test_repair__new_goals_planned_between_replans_without_conflicts():
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    env = mapf_env.parallel_env(grid, None, num_agents=12, goals="warehouse",
                                task_mode="lifelong", max_cycles=80)
    policy = _Checked(window=5, period=5, lookahead=0)   # current goals: repairs happen
    rec = run_episode(env, policy, seed=5)
    assert policy.repairs > 0 and rec.planner_failures == 0
    assert sum(s.collisions for s in rec.steps) == 0
    plain = run_episode(env, make_policy("rhcr:repair=false"), seed=5)
    assert sum(s.collisions for s in plain.steps) == 0


def test_fallback__pibt_after_failed_calls_with_backoff():
    # a node budget of 1 makes PBS fail whenever the root plan has a collision in the window;
    # PIBT then drives for period * 2**(k-1) steps after the k-th failure in a row (cap 20)
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    env = mapf_env.parallel_env(grid, None, num_agents=30, goals="warehouse",
                                task_mode="lifelong", max_cycles=80)
    policy = make_policy("rhcr:max_hl_nodes=1:fallback_cap=20")
    rec = run_episode(env, policy, seed=1)
    assert rec.num_steps == 80 and sum(s.collisions for s in rec.steps) == 0
    assert rec.planner_failures > 0 and sum(rec.goals_reached) > 0
    calls = [(s.step, s.failure != "") for s in rec.steps if s.planner_called]
    streak = 0
    for (t, failed), (t_next, _) in zip(calls, calls[1:], strict=False):
        if failed:
            streak += 1
            assert t_next - t == min(20, 5 * 2 ** (streak - 1))   # PIBT drove in between
        else:
            streak = 0
    driven = sum(1 for s in rec.steps if s.plan_source == "policy")
    assert driven == policy.fallback_steps_taken > 0
    # without the fallback every step after a failure calls PBS again
    waiting = run_episode(env, make_policy("rhcr:max_hl_nodes=1:fallback=wait"), seed=1)
    assert waiting.planner_calls > rec.planner_calls


def test_fallback_options_checked():
    with pytest.raises(PlannerError):
        RHCRPolicy(fallback="lacam")
    with pytest.raises(PlannerError):
        RHCRPolicy(fallback_steps=0)
    with pytest.raises(PlannerError):
        RHCRPolicy(fallback_steps=8, fallback_cap=4)
    assert RHCRPolicy().planner.max_hl_nodes == 300
    assert RHCRPolicy().planner.window == 20 and RHCRPolicy().period == 5
    assert RHCRPolicy(max_hl_nodes=None).planner.max_hl_nodes is None



def test_fallback_with_lanes():
    from mapf_env.policies.lanes import LanePIBTPolicy

    policy = make_policy("rhcr:max_hl_nodes=1:lanes=2")
    assert isinstance(policy._pibt, LanePIBTPolicy) and policy._pibt.penalty == 2
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    env = mapf_env.parallel_env(grid, None, num_agents=30, goals="warehouse",
                                task_mode="lifelong", max_cycles=40)
    rec = run_episode(env, policy, seed=1)
    assert rec.planner_failures > 0 and policy.fallback_steps_taken > 0
    assert sum(s.collisions for s in rec.steps) == 0


class _SeqRecorder(RHCRPolicy):
    """RHCRPolicy that keeps each new plan, its step and its longest goal sequence."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.plans = []
        self.lengths = []
        self.longest = 0

    def _call_sequences(self, instance, agents, info, sequences, ends):
        self.longest = max(self.longest, max(len(s) for s in sequences))
        super()._call_sequences(instance, agents, info, sequences, ends)

    def act(self, env, observations):
        actions = super().act(env, observations)
        if self.last_info.plan_source == "new":
            self.plans.append((env.unwrapped.num_steps, self._plan.padded(0)))
            self.lengths.append(int(self._plan.lengths.sum()))
        return actions


@pytest.mark.parametrize(("plan_lanes", "generated"), [(None, False), (2, False), (2, True)])
def test_upcoming_goals__plans_through_them_and_the_env_executes_them(plan_lanes, generated):
    from mapf_env.envs.tasks import generate_tasks

    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    if generated:   # the env's own stream, read ahead through upcoming_goals()
        env = mapf_env.parallel_env(grid, None, num_agents=12, goals="warehouse",
                                    task_mode="lifelong", max_cycles=60)
    else:
        tasks = generate_tasks(grid, 12, 40, source="warehouse", seed=2)
        env = mapf_env.parallel_env(grid, None, tasks=tasks, task_mode="lifelong",
                                    max_cycles=60)
    policy = _SeqRecorder(window=6, period=3, lookahead=8, plan_lanes=plan_lanes)
    trail = []
    rec = run_episode(env, policy, seed=2,
                      on_step=lambda e, s: trail.append(e.unwrapped.positions))
    assert rec.planner_failures == 0 and sum(s.collisions for s in rec.steps) == 0
    assert policy.longest >= 2 and sum(rec.goals_reached) > 0   # several goals per plan
    for t0, plan in policy.plans:
        for k in range(1, 4):
            if t0 + k - 1 < len(trail):
                assert trail[t0 + k - 1].tolist() == plan[:, min(k, plan.shape[1] - 1)].tolist()
    # current goals only: the plans end at the current goals
    alone = _SeqRecorder(window=6, period=3, lookahead=0)
    run_episode(env, alone, seed=2)
    assert alone.longest == 0 and alone.plans


def test_upcoming_goals__repaired_plans_stay_conflict_free():
    from mapf_env.envs.tasks import generate_tasks

    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    tasks = generate_tasks(grid, 12, 40, source="warehouse", seed=5)
    env = mapf_env.parallel_env(grid, None, tasks=tasks, task_mode="lifelong", max_cycles=80)
    policy = _Checked(window=5, period=5, lookahead=1)   # short sequences: repairs happen
    rec = run_episode(env, policy, seed=5)
    assert policy.repairs > 0 and rec.planner_failures == 0
    assert sum(s.collisions for s in rec.steps) == 0


def test_lanes_auto__only_on_crowded_maps():
    from mapf_env.maps.scenarios import generate_instance

    grid = mapf_env.maps.random_map(20, 20, 0.1, seed=0)
    free = int(np.count_nonzero(grid.neighbors[:, 0] >= 0))
    policy = RHCRPolicy()   # lanes=2, plan_lanes="auto", crowded=0.04
    few = int(np.ceil(0.04 * free)) - 1
    assert policy._penalty(generate_instance(grid, few, seed=0)) is None
    assert policy._penalty(generate_instance(grid, few + 1, seed=0)) == 2
    assert RHCRPolicy(plan_lanes=0)._penalty(generate_instance(grid, 100, seed=0)) is None
    assert RHCRPolicy(plan_lanes=3)._penalty(generate_instance(grid, 2, seed=0)) == 3
    assert RHCRPolicy(lanes=0).plan_lanes is None and RHCRPolicy(lanes=0)._pibt is not None
    with pytest.raises(PlannerError):
        RHCRPolicy(plan_lanes="often")
    with pytest.raises(PlannerError):
        RHCRPolicy(restarts=-1)


@pytest.mark.parametrize("selection", ["first", "earliest"])
def test_restarts_and_conflict_selection__plans_stay_conflict_free(selection):
    from mapf_env.envs.tasks import generate_tasks

    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    tasks = generate_tasks(grid, 16, 40, source="warehouse", seed=3)
    env = mapf_env.parallel_env(grid, None, tasks=tasks, task_mode="lifelong", max_cycles=40)
    first = {}
    for restarts in (0, 3):
        policy = _SeqRecorder(window=6, period=3, restarts=restarts, seed=1,
                              conflict_selection=selection)
        rec = run_episode(env, policy, seed=3)
        assert sum(s.collisions for s in rec.steps) == 0 and policy.plans[0][0] == 0
        first[restarts] = policy.lengths[0]
    assert first[3] <= first[0]   # the first call sees the same instance: never worse
    again = _SeqRecorder(window=6, period=3, restarts=3, seed=1, conflict_selection=selection)
    run_episode(env, again, seed=3)
    assert again.plans[0][1].tolist() == policy.plans[0][1].tolist()   # seeded: reproducible
