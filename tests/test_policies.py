# Over 500 lines: the 36 tests share the scripted planner and tiny env of the rule tests;
# splitting them would split one contract (ExpertPolicy's replan and failure rules) in two.
"""Policies: ExpertPolicy's replanning and failure rules, RandomPolicy, CallablePolicy.

The rule tests use a scripted planner and a tiny env (tests/evaluation_fakes.py) so that every
planner call and every deviation is under the test's control; the tests at the end run the real
planners through the real env.
"""

from __future__ import annotations

import numpy as np
import pytest
from evaluation_fakes import ScriptedPlanner, TinyEnv, straight_paths

from mapf_env.core.grid import GridMap
from mapf_env.errors import MapfEnvError, PlannerError
from mapf_env.evaluation import run_episode
from mapf_env.policies import (
    CallablePolicy,
    ExpertPolicy,
    RandomPolicy,
    action_masks,
    reset_policy,
)
from mapf_env.types import Action

# the planner calls below stop on solving, never on the clock (a cold numba cache under load
# once made a 20 s limit a failure)
NO_CLOCK = float("inf")

CORRIDOR = GridMap.from_ascii("""
.......
.......
""", name="corridor")


def corridor_env(**kwargs) -> TinyEnv:
    g = CORRIDOR.cell_id
    # agent 0: row 0, col 0 -> 4 (cost 4); agent 1: row 1, col 6 -> 2 (cost 4)
    return TinyEnv(CORRIDOR, [g(0, 0), g(1, 6)], [g(0, 4), g(1, 2)], **kwargs)


def drive(env, policy, steps: int):
    obs, _ = env.reset()
    policy.reset(env)
    out = []
    for _ in range(steps):
        actions = policy.act(env, obs)
        out.append((actions, policy.last_info))
        obs, *_ = env.step(actions)
    return out


# -- actions from paths ----------------------------------------------------------------------
def test_expert__actions_move_to_next_planned_cell():
    env = corridor_env()
    policy = ExpertPolicy(ScriptedPlanner(straight_paths))
    (actions, info), = drive(env, policy, 1)
    assert actions == {"agent_0": Action.RIGHT, "agent_1": Action.LEFT}
    assert info.planner_called and info.planner_status == "solved" and info.plan_source == "new"
    assert info.planner_stats.sum_of_costs == 8


def test_expert__agent_with_ended_path_waits():
    g = CORRIDOR.cell_id
    env = TinyEnv(CORRIDOR, [g(0, 0), g(1, 3)], [g(0, 2), g(1, 3)])  # agent 1 starts on its goal
    policy = ExpertPolicy(ScriptedPlanner(straight_paths), replan="once")
    steps = drive(env, policy, 2)
    assert [a["agent_1"] for a, _ in steps] == [Action.WAIT] * 2
    assert [a["agent_0"] for a, _ in steps] == [Action.RIGHT, Action.RIGHT]


# -- replanning modes --------------------------------------------------------------------------
def test_expert__every_step_plans_from_current_positions():
    env = corridor_env()
    planner = ScriptedPlanner(straight_paths)
    record = run_episode(env, ExpertPolicy(planner, replan="every_step"))
    assert record.success and record.num_steps == 4
    assert len(planner.instances) == 4
    g = CORRIDOR.cell_id
    for t, inst in enumerate(planner.instances):
        assert inst.starts.tolist() == [g(0, t), g(1, 6 - t)]
        assert inst.goals.tolist() == [g(0, 4), g(1, 2)]


def test_expert__once_plans_once():
    planner = ScriptedPlanner(straight_paths)
    record = run_episode(corridor_env(), ExpertPolicy(planner, replan="once"))
    assert len(planner.instances) == 1
    assert record.success and record.sum_of_costs == 8
    assert [s.plan_source for s in record.steps] == ["new", "previous", "previous", "previous"]


def test_expert__on_deviation_replans_only_after_a_deviation():
    planner = ScriptedPlanner(straight_paths)
    env = corridor_env(hold={1: 0})  # agent 0 is held in place at step 1
    record = run_episode(env, ExpertPolicy(planner, replan="on_deviation"))
    called = [s.step for s in record.steps if s.planner_called]
    assert called == [0, 2]
    g = CORRIDOR.cell_id
    assert planner.instances[1].starts.tolist() == [g(0, 1), g(1, 4)]
    assert record.success and record.agent_costs == [5, 4]


def test_expert__on_deviation_without_deviation_equals_once():
    planner = ScriptedPlanner(straight_paths)
    record = run_episode(corridor_env(), ExpertPolicy(planner, replan="on_deviation"))
    assert len(planner.instances) == 1 and record.sum_of_costs == 8


def test_expert__once_does_not_replan_after_deviation():
    planner = ScriptedPlanner(straight_paths)
    env = corridor_env(hold={1: 0}, max_cycles=12)
    record = run_episode(env, ExpertPolicy(planner, replan="once"))
    assert len(planner.instances) == 1
    # agent 0 is one cell behind its plan; the planned cells are no longer adjacent, so it waits
    assert not record.success and record.truncated and record.num_steps == 12


# -- failures ------------------------------------------------------------------------------------
def test_expert__failure_follows_previous_plan():
    planner = ScriptedPlanner(straight_paths, ["solve", "timeout"])
    record = run_episode(corridor_env(), ExpertPolicy(planner, replan="every_step"))
    assert record.success and record.sum_of_costs == 8
    assert [s.plan_source for s in record.steps] == ["new", "previous", "previous", "previous"]
    assert [s.failure for s in record.steps] == ["", "timeout", "timeout", "timeout"]
    assert record.planner_failures == 3 and record.planner_calls == 4


def test_expert__failure_without_plan_waits_then_recovers():
    planner = ScriptedPlanner(straight_paths, ["timeout", "infeasible", "solve"])
    record = run_episode(corridor_env(), ExpertPolicy(planner, replan="every_step"))
    assert [s.plan_source for s in record.steps[:3]] == ["wait", "wait", "new"]
    assert record.steps[1].failure == "infeasible"
    assert record.success and record.agent_costs == [6, 6]


def test_expert__failure_after_deviation_waits():
    planner = ScriptedPlanner(straight_paths, ["solve", "timeout"])
    env = corridor_env(hold={0: 1}, max_cycles=6)  # agent 1 held at step 0: plan no longer fits
    record = run_episode(env, ExpertPolicy(planner, replan="every_step"))
    assert [s.plan_source for s in record.steps] == ["new"] + ["wait"] * 5
    assert record.truncated and not record.success
    assert record.agent_costs == [6, 6]  # not on the goal at the end: cost = steps run


def test_expert__planner_breaking_the_contract_raises():
    def wrong_start(instance):
        return [p[1:] if len(p) > 1 else p for p in straight_paths(instance)]

    with pytest.raises(PlannerError, match="start at its current cell"):
        drive(corridor_env(), ExpertPolicy(ScriptedPlanner(wrong_start)), 1)


# -- construction -----------------------------------------------------------------------------------
def test_expert__rejects_bad_arguments():
    planner = ScriptedPlanner(straight_paths)
    with pytest.raises(PlannerError, match="replan"):
        ExpertPolicy(planner, replan="sometimes")
    with pytest.raises(PlannerError, match="options only with a planner name"):
        ExpertPolicy(planner, w=1.2)
    with pytest.raises(PlannerError, match="time_limit"):
        ExpertPolicy(planner, time_limit=0)
    with pytest.raises(PlannerError, match="planner name"):
        ExpertPolicy("no-such-planner")


def test_unknown_planner_option_is_a_planner_error_naming_it():
    from mapf_env.planners import make_planner
    from mapf_env.policies import make_policy

    with pytest.raises(PlannerError, match=r"found \['heuristc'\]") as err:
        make_planner("cbs", heuristc="wdg")
    assert "'heuristic'" in str(err.value)  # the accepted ones are listed
    with pytest.raises(PlannerError, match=r"found \['foo'\]"):
        ExpertPolicy("pbs", foo=1)
    with pytest.raises(PlannerError, match=r"found \['order'\]"):
        make_policy("pbs:order=random")
    assert make_planner("pp", order="random").order == "random"
    with pytest.raises(PlannerError, match="solve"):
        ExpertPolicy(object())


def test_expert__names():
    planner = ScriptedPlanner(straight_paths)
    assert ExpertPolicy(planner).name == "scripted"
    assert ExpertPolicy(planner, replan="once").name == "scripted/once"
    assert ExpertPolicy(planner, name="mine").name == "mine"


def test_expert__seed_reaches_the_planner():
    seen = []

    class Recorder(ScriptedPlanner):
        def solve(self, instance, *, time_limit=60.0, seed=None):
            seen.append((time_limit, seed))
            return super().solve(instance, time_limit=time_limit, seed=seed)

    env = corridor_env()
    policy = ExpertPolicy(Recorder(straight_paths), time_limit=2.5)
    run_episode(env, policy, seed=7)
    assert seen[0] == (2.5, 7)
    run_episode(env, ExpertPolicy(Recorder(straight_paths), seed=3), seed=7)
    assert seen[-1] == (60.0, 3)


# -- random and callable policies ----------------------------------------------------------------------
WALLED = GridMap.from_ascii("""
@@@@@
@...@
@.@.@
@...@
@@@@@
""", name="walled")


def walled_env(max_cycles: int = 30) -> TinyEnv:
    g = WALLED.cell_id
    return TinyEnv(WALLED, [g(1, 1), g(3, 3)], [g(3, 3), g(1, 1)], max_cycles=max_cycles)


def test_random__same_seed_same_actions():
    a = drive(walled_env(), RandomPolicy(), 1)  # warm path: no seed -> entropy
    assert set(a[0][0]) == {"agent_0", "agent_1"}
    runs = []
    for _ in range(2):
        env = walled_env()
        obs, _ = env.reset()
        policy = RandomPolicy()
        reset_policy(policy, env, seed=11)
        runs.append([policy.act(env, obs) for _ in range(20)])
    assert runs[0] == runs[1]


def test_random__masked_never_walks_into_walls():
    env = walled_env()
    record = run_episode(env, RandomPolicy(seed=5), seed=0)
    assert record.num_steps > 0
    assert all(s.invalid_actions == 0 for s in record.steps)
    obs, _ = env.reset()
    policy = RandomPolicy(seed=1)
    policy.reset(env)
    masks = action_masks(env, obs)
    for _ in range(50):
        actions = policy.act(env, obs)
        for agent, a in actions.items():
            assert masks[agent][a], (agent, a)


def test_random__unmasked_covers_all_actions():
    env = walled_env()
    obs, _ = env.reset()
    policy = RandomPolicy(seed=2, masked=False)
    policy.reset(env)
    seen = {policy.act(env, obs)["agent_0"] for _ in range(100)}
    assert seen == set(range(5))


def test_action_masks__computed_from_grid_when_not_in_observations():
    env = walled_env()
    obs, _ = env.reset()
    masks = action_masks(env, obs)
    # agent 0 at (1, 1): wait, down and right allowed; up and left are walls
    assert masks["agent_0"].tolist() == [True, False, True, False, True]


def test_callable__dict_and_per_agent_forms():
    env = corridor_env()
    everyone_waits = CallablePolicy(lambda obs: {a: 0 for a in obs}, name="waiter")
    (actions, _), = drive(env, everyone_waits, 1)
    assert actions == {"agent_0": 0, "agent_1": 0}
    per_agent = CallablePolicy(lambda ob: np.int64(4), per_agent=True)
    (actions, _), = drive(corridor_env(), per_agent, 1)
    assert actions == {"agent_0": 4, "agent_1": 4} and all(type(v) is int for v in actions.values())


def test_callable__missing_agent_or_wrong_type_raises():
    with pytest.raises(MapfEnvError, match="agent_1"):
        drive(corridor_env(), CallablePolicy(lambda obs: {"agent_0": 0}), 1)
    with pytest.raises(MapfEnvError, match="per_agent=True"):
        drive(corridor_env(), CallablePolicy(lambda obs: 0), 1)
    with pytest.raises(MapfEnvError, match="callable"):
        CallablePolicy(3)


def test_reset_policy__accepts_reset_without_seed():
    calls = []

    class Old:
        name = "old"

        def reset(self, env):
            calls.append("old")

        def act(self, env, observations):
            return {a: 0 for a in observations}

    hooks = []
    reset_policy(Old(), corridor_env())
    reset_policy(CallablePolicy(lambda o: {}, on_reset=lambda env, seed: hooks.append(seed)),
                 corridor_env(), seed=4)
    assert calls == ["old"] and hooks == [4]


# -- switching plans ---------------------------------------------------------------------------------
def back_and_forth(instance):
    """Straight paths, except that agent 0 standing on column 1 is sent back to column 0 first
    (a costlier but valid plan, as a suboptimal planner may return)."""
    g = CORRIDOR.cell_id
    paths = straight_paths(instance)
    if instance.starts[0] == g(0, 1):
        paths[0] = np.array([g(0, 1), g(0, 0), g(0, 1), g(0, 2), g(0, 3), g(0, 4)])
    return paths


def test_expert__switch_always_livelocks_where_if_better_progresses():
    stuck = run_episode(corridor_env(max_cycles=10),
                        ExpertPolicy(ScriptedPlanner(back_and_forth), switch="always"))
    assert not stuck.success and stuck.truncated
    assert stuck.agent_costs == [10, 4]   # agent 0 shuttles between columns 0 and 1
    assert all(s.plan_source == "new" for s in stuck.steps)

    fine = run_episode(corridor_env(), ExpertPolicy(ScriptedPlanner(back_and_forth)))
    assert fine.success and fine.sum_of_costs == 8
    assert [s.plan_source for s in fine.steps] == ["new"] + ["previous"] * 3
    assert [s.plan_cost for s in fine.steps] == [8, 6, 4, 2]
    assert [s.planner_stats.sum_of_costs for s in fine.steps] == [8, 8, 4, 2]


def first_call_waits(waits: int):
    """Straight paths, but in the first call agent 0 waits ``waits`` steps on column 1."""
    calls = []

    def solver(instance):
        calls.append(1)
        g = CORRIDOR.cell_id
        paths = straight_paths(instance)
        if len(calls) == 1:
            paths[0] = np.array([g(0, 0)] + [g(0, 1)] * (1 + waits) + [g(0, 2), g(0, 3), g(0, 4)])
        return paths

    return solver


def test_expert__if_better_keeps_plan_of_equal_cost():
    # agent 0 waits at the start (cost 5): after one step the rest costs 4, as a fresh plan does
    calls = []

    def solver(instance):
        calls.append(1)
        g = CORRIDOR.cell_id
        paths = straight_paths(instance)
        if len(calls) == 1:
            paths[0] = np.array([g(0, 0), g(0, 0), g(0, 1), g(0, 2), g(0, 3), g(0, 4)])
        return paths

    record = run_episode(corridor_env(), ExpertPolicy(ScriptedPlanner(solver)))
    first, second = record.steps[0], record.steps[1]
    assert first.plan_source == "new" and first.plan_cost == 9
    assert second.planner_stats.sum_of_costs == 7 and second.plan_cost == 7
    assert second.plan_source == "previous"
    assert record.success and record.sum_of_costs == 9


def test_expert__if_better_switches_on_strictly_lower_cost():
    record = run_episode(corridor_env(), ExpertPolicy(ScriptedPlanner(first_call_waits(2))))
    first, second = record.steps[0], record.steps[1]
    assert first.plan_cost == 6 + 4
    # on column 1 after one step: the rest of the first plan costs 5 + 3, a fresh one 3 + 3
    assert second.plan_source == "new" and second.plan_cost == 6
    assert record.success and record.sum_of_costs == 8
    always = run_episode(corridor_env(),
                         ExpertPolicy(ScriptedPlanner(first_call_waits(2)), switch="always"))
    assert always.sum_of_costs == 8


def test_plan__cells_costs_and_padding_match_the_paths():
    from mapf_env.core.instance import Instance
    from mapf_env.planners.base import PlannerStats, PlanResult, path_costs
    from mapf_env.policies.expert import _Plan

    rng = np.random.default_rng(0)
    grid = GridMap.from_ascii("." * 40)
    for _ in range(50):
        paths = [np.unique(rng.integers(0, 40, size=rng.integers(1, 8)))[::-1] for _ in range(5)]
        if rng.random() < 0.3:   # a trailing wait the contract forbids: costs must still be right
            paths[0] = np.append(paths[0], paths[0][-1])
        starts = np.array([p[0] for p in paths])
        goals = np.array([p[-1] for p in paths])
        if len(set(starts)) < 5 or len(set(goals)) < 5:
            continue
        result = PlanResult("solved", paths, PlannerStats("x"))
        plan = _Plan.checked(result, Instance(grid, starts, goals))
        padded = plan.padded(0)
        assert [row.tolist() for row in padded] == [
            list(p) + [p[-1]] * (padded.shape[1] - len(p)) for p in paths]
        for k in range(padded.shape[1] + 2):
            assert plan.cells(k).tolist() == padded[:, min(k, padded.shape[1] - 1)].tolist()
            shifted = [padded[i, min(k, padded.shape[1] - 1):] for i in range(5)]
            assert plan.remaining_cost(k) == int(path_costs(shifted).sum())
        fresh = _Plan.checked(result, Instance(grid, starts, goals))  # no actions() cache
        for k in range(1, padded.shape[1] + 2):
            here, there = plan.cells(k - 1), plan.cells(k)
            reference = [next((a for a in range(5) if grid.neighbors[p, a] == t), 0)
                         for p, t in zip(here.tolist(), there.tolist(), strict=True)]
            assert plan.actions(k, here, grid.neighbors).tolist() == reference
            moved = there.copy()
            moved[int(rng.integers(5))] += 1
            for cells in (there, moved):   # the cached cells of step k, and the full check
                expected = cells.tolist() == there.tolist()
                assert plan.follows(k, cells, goals) is expected
                assert fresh.follows(k, cells, goals) is expected
            assert not plan.follows(k, there, goals[::-1])


# -- the real planners through the real env -------------------------------------------------------
REAL_PLANNERS = ["pbs", "cbs", "pp"]


@pytest.fixture(scope="module")
def thesis_env_factory(warehouse_map, warehouse_even1):
    import mapf_env
    from mapf_env.evaluation import thesis_buckets

    def make(n: int, **kwargs):
        return mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=n,
                                     buckets=thesis_buckets(n), **kwargs)

    return make


@pytest.mark.parametrize("planner", REAL_PLANNERS)
@pytest.mark.parametrize("replan", ["once", "on_deviation"])
def test_expert_real__env_executes_the_plan_exactly(planner, replan, thesis_env_factory):
    from mapf_env.planners import validate_solution

    env = thesis_env_factory(30)
    captured = []

    class Capture:
        def __init__(self, inner):
            self.inner, self.name = inner, inner.name

        def solve(self, instance, **kwargs):
            result = self.inner.solve(instance, **kwargs)
            captured.append((instance, result))
            return result

    from mapf_env.planners import make_planner

    record = run_episode(env, ExpertPolicy(Capture(make_planner(planner)), replan=replan,
                                           time_limit=NO_CLOCK))
    (instance, result), = captured
    assert result.solved and validate_solution(instance, result.paths) == []
    assert record.success and record.planner_calls == 1
    assert record.sum_of_costs == result.stats.sum_of_costs
    assert record.makespan == result.stats.makespan == record.num_steps
    assert record.steps[0].plan_cost == result.stats.sum_of_costs


@pytest.mark.parametrize("planner", ["pbs", "cbs"])
def test_expert_real__every_step_records_stats_each_step(planner, thesis_env_factory):
    env = thesis_env_factory(30)
    record = run_episode(env, ExpertPolicy(planner, time_limit=NO_CLOCK))
    assert record.success and record.terminated
    assert len(record.steps) == record.num_steps == record.planner_calls
    assert all(s.planner_stats is not None and s.planner_stats.algorithm == planner
               and s.planner_status == "solved" for s in record.steps)
    # "if_better" never lets the followed plan get costlier, so the episode is no costlier
    # than the first plan; the plan's cost falls as robots reach their goals
    first = record.steps[0].planner_stats.sum_of_costs
    assert record.lower_bound_soc <= record.sum_of_costs <= first
    costs = [s.plan_cost for s in record.steps]
    assert all(b < a for a, b in zip(costs, costs[1:], strict=False) if a > 0)


def test_expert_real__every_step_cbs_keeps_optimal_cost(thesis_env_factory):
    env = thesis_env_factory(10)
    once = run_episode(env, ExpertPolicy("cbs", replan="once"))
    every = run_episode(env, ExpertPolicy("cbs", replan="every_step", switch="always"))
    assert every.success and every.sum_of_costs == once.sum_of_costs


class FlakyPlanner:
    """The real PBS, except that calls listed in ``fail`` return a timeout."""

    name = "flaky-pbs"

    def __init__(self, fail):
        from mapf_env.planners import make_planner

        self.inner = make_planner("pbs")
        self.fail = set(fail)
        self.calls = 0

    def solve(self, instance, *, time_limit=60.0, seed=None):
        from mapf_env.planners.base import PlannerStats, PlanResult

        k, self.calls = self.calls, self.calls + 1
        if k in self.fail:
            return PlanResult("timeout", [], PlannerStats(self.name, runtime_s=time_limit))
        return self.inner.solve(instance, time_limit=time_limit, seed=seed)


def test_expert_real__timeouts_do_not_end_the_episode(thesis_env_factory):
    env = thesis_env_factory(30)
    reference = run_episode(env, ExpertPolicy("pbs", replan="once"))
    record = run_episode(env, ExpertPolicy(FlakyPlanner(fail=range(1, 200, 2))))
    assert record.success and record.sum_of_costs == reference.sum_of_costs
    assert record.planner_failures == sum(s.failure == "timeout" for s in record.steps) > 0
    assert {s.plan_source for s in record.steps if s.failure} == {"previous"}

    # the first calls fail with no plan to fall back on: everyone waits, then the episode goes on
    waited = run_episode(env, ExpertPolicy(FlakyPlanner(fail=[0, 1, 2])))
    assert [s.plan_source for s in waited.steps[:4]] == ["wait", "wait", "wait", "new"]
    assert waited.success and waited.num_steps == reference.num_steps + 3


def test_expert_real__real_timeout_keeps_the_episode_running(thesis_env_factory):
    env = thesis_env_factory(100, max_cycles=3)
    starts = []
    record = run_episode(env, ExpertPolicy("cbs", time_limit=1e-4),
                         on_reset=lambda e: starts.append(e.unwrapped.positions.copy()))
    assert record.num_steps == 3 and record.truncated and not record.success
    assert all(s.planner_status == "timeout" and s.plan_source == "wait" for s in record.steps)
    base = env.unwrapped
    assert base.positions.tolist() == starts[0].tolist()  # everybody waited
    assert record.agent_costs == [0 if s == g else 3 for s, g in zip(starts[0], base.goals, strict=True)]


def test_expert_real__on_goal_remove(warehouse_map, warehouse_even1):
    import mapf_env

    env = mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=30, buckets=[0, 1, 2],
                                on_goal="remove")
    stay = mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=30,
                                 buckets=[0, 1, 2])
    for replan in ("every_step", "once"):
        record = run_episode(env, ExpertPolicy("pbs", replan=replan))
        reference = run_episode(stay, ExpertPolicy("pbs", replan="once"))
        assert record.success and record.sum_of_costs <= reference.sum_of_costs


@pytest.mark.parametrize("planner", ["cbs", "pbs"])
def test_expert_real__every_step_reaches_the_known_optimum(planner, warehouse_map,
                                                           warehouse_even1):
    """Standard selection (first 10 rows of even-1): the optimal SOC is 869 (CBSH2-RTC)."""
    import mapf_env

    env = mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=10)
    record = run_episode(env, ExpertPolicy(planner, time_limit=NO_CLOCK))
    assert record.success and record.sum_of_costs == 869
    assert record.steps[0].planner_stats.sum_of_costs == 869


# -- policies from text specs (CLI, GUI) --------------------------------------------------------------
def test_parse_planner_spec():
    from mapf_env.policies import parse_planner_spec

    assert parse_planner_spec("PBS") == ("pbs", {})
    assert parse_planner_spec("cbs:heuristic=wdg:bypass=true:max-nodes=5:w=1.5") == (
        "cbs", {"heuristic": "wdg", "bypass": True, "max_nodes": 5, "w": 1.5})
    with pytest.raises(MapfEnvError, match="key=value"):
        parse_planner_spec("cbs:wdg")


def test_make_policy__names_options_and_errors(tmp_path):
    from mapf_env.policies import make_policy

    policy = make_policy("cbs:heuristic=wdg:reasoning=target", replan="once", time_limit=3.0)
    assert isinstance(policy, ExpertPolicy) and policy.time_limit == 3.0
    assert policy.planner.heuristic == "wdg" and policy.planner.reasoning == ("target",)
    assert policy.name == "cbs:heuristic=wdg:reasoning=target/once"
    assert make_policy("pbs").name == "pbs"
    assert isinstance(make_policy("random", seed=3), RandomPolicy)
    with pytest.raises(PlannerError, match="no_such_option"):
        make_policy("pbs:no_such_option=1")
    with pytest.raises(MapfEnvError, match="expected a policy"):
        make_policy("dijkstra-dreams")
    with pytest.raises(MapfEnvError, match="no such file"):
        make_policy(str(tmp_path / "missing.zip"))


def test_random_policy__same_rollout_with_and_without_observation_windows(warehouse_map) -> None:
    import mapf_env

    assert RandomPolicy.needs_observations is False
    records = []
    for build in (True, False):
        env = mapf_env.parallel_env(warehouse_map, None, num_agents=12, max_cycles=30)
        policy = RandomPolicy()
        policy.needs_observations = not build  # True: the evaluator builds the windows
        records.append(run_episode(env, policy, seed=3))
    with_windows, without = records
    def trace(record):
        return [(s.agents_at_goal, s.collisions, s.invalid_actions) for s in record.steps]

    assert len(with_windows.steps) == 30 and trace(with_windows) == trace(without)
    assert with_windows.sum_of_costs == without.sum_of_costs
