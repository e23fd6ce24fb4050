"""The evaluator: per-step records, cost definition, CSV/JSON round trip, plots, evaluate()."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import needs
from evaluation_fakes import ScriptedPlanner, TinyEnv, straight_paths

from mapf_env.core.grid import GridMap
from mapf_env.errors import MapfEnvError
from mapf_env.evaluation import (
    EpisodeRecord,
    StepRecord,
    plots,
    read_csv,
    read_json,
    run_episode,
    save_records,
    selection_kwargs,
    steps_path_for,
    thesis_buckets,
    write_csv,
    write_json,
)
from mapf_env.planners.base import PlannerStats
from mapf_env.policies import CallablePolicy, ExpertPolicy

CORRIDOR = GridMap.from_ascii("""
.......
.......
""", name="corridor")
g = CORRIDOR.cell_id


def corridor_env(**kwargs) -> TinyEnv:
    return TinyEnv(CORRIDOR, [g(0, 0), g(1, 6)], [g(0, 4), g(1, 2)], **kwargs)


# -- cost definition -------------------------------------------------------------------------------
def test_run_episode__costs_follow_the_design_definition():
    # agent 0 starts on its goal and stays (cost 0); agent 1 walks 3 cells (cost 3);
    # agent 2 starts on its goal, steps aside and comes back (cost 2: last arrival at t=2)
    starts = [g(0, 0), g(1, 0), g(0, 6)]
    goals = [g(0, 0), g(1, 3), g(0, 6)]

    def solver(instance):
        paths = straight_paths(instance)
        if instance.starts[2] == g(0, 6):
            paths[2] = np.array([g(0, 6), g(0, 5), g(0, 6)])
        return paths

    env = TinyEnv(CORRIDOR, starts, goals)
    record = run_episode(env, ExpertPolicy(ScriptedPlanner(solver), replan="once"))
    assert record.success and record.terminated and not record.truncated
    assert record.agent_costs == [0, 3, 2]
    assert record.sum_of_costs == 5 and record.makespan == 3 and record.num_steps == 3
    assert record.lower_bound_soc == 3
    assert [s.agents_at_goal for s in record.steps] == [1, 2, 3]


def test_run_episode__options_reach_the_env_reset():
    """``options={"instance": inst}`` runs that instance in a package env (whatever its seed);
    without options the env draws its own."""
    import mapf_env
    from mapf_env.core.instance import Instance

    grid = GridMap.from_ascii("......\n......\n......", name="open")
    inst = Instance(grid, np.array([0, 17]), np.array([5, 12]), name="given")
    env = mapf_env.parallel_env(grid, None, num_agents=2, max_cycles=20, observations=False)
    from mapf_env.policies import make_policy

    record = run_episode(env, make_policy("pbs"), seed=3, options={"instance": inst})
    assert record.success and record.lower_bound_soc == 10
    np.testing.assert_array_equal(env.unwrapped.positions, inst.goals)
    drawn = run_episode(env, make_policy("pbs"), seed=3)
    assert drawn.scenario != "given"


def test_run_episode__unfinished_agents_cost_the_episode_length():
    env = corridor_env(max_cycles=5)
    waiter = CallablePolicy(lambda obs: {a: 0 for a in obs}, name="wait")
    record = run_episode(env, waiter)
    assert not record.success and record.truncated and record.num_steps == 5
    assert record.agent_costs == [5, 5] and record.planner_calls == 0
    assert all(s.planner_stats is None and s.plan_source == "policy" for s in record.steps)
    assert math.isnan(record.max_step_runtime_s)


def test_run_episode__every_step_records_stats_per_step_and_timing():
    record = run_episode(corridor_env(), ExpertPolicy(ScriptedPlanner(straight_paths)), seed=3)
    assert record.seed == 3 and record.policy == "scripted" and record.num_agents == 2
    assert [s.step for s in record.steps] == [0, 1, 2, 3]
    assert all(s.planner_called and s.planner_stats is not None for s in record.steps)
    assert [s.planner_stats.sum_of_costs for s in record.steps] == [8, 6, 4, 2]
    for s in record.steps:
        assert 0 <= s.planner_wall_s <= s.action_time_s and s.env_step_time_s >= 0
        assert s.overhead_s >= 0
    assert record.planner_time_s <= record.action_time_s <= record.wall_time_s
    assert 0 < record.overhead_fraction <= 1
    assert record.params["replan"] == "every_step" and record.params["planner"] == "scripted"
    assert record.max_step_runtime_s == pytest.approx(1e-4)


def test_run_episode__max_planner_failures_aborts():
    planner = ScriptedPlanner(straight_paths, ["timeout"])
    record = run_episode(corridor_env(), ExpertPolicy(planner), max_planner_failures=2)
    assert record.num_steps == 2 and record.aborted.startswith("2 planner call(s) failed")
    assert not record.success and record.planner_failures == 2


# -- records round trip ----------------------------------------------------------------------------
def sample_records() -> list[EpisodeRecord]:
    first = run_episode(corridor_env(), ExpertPolicy(ScriptedPlanner(straight_paths,
                                                                      ["solve", "timeout"])), seed=1)
    first.steps[0].planner_stats.phase_s = {"path_finding": 0.25, "conflicts": 1 / 3}
    first.steps[0].planner_stats.extra = {"restarts": 2, "note": "a, \"quoted\"\nline"}
    second = run_episode(corridor_env(max_cycles=3),
                         CallablePolicy(lambda obs: {a: 0 for a in obs}, name="wait, really"))
    second.params["weird"] = [1, 2.5, None]
    return [first, second]


def test_records__json_round_trip(tmp_path):
    records = sample_records()
    path = write_json(records, tmp_path / "r.json")
    assert read_json(path) == records


def test_records__csv_round_trip(tmp_path):
    records = sample_records()
    path = write_csv(records, tmp_path / "r.csv")
    assert steps_path_for(path).name == "r_steps.csv"
    back = read_csv(path)
    assert back == records
    assert back[0].steps[1].planner_stats is not None and back[1].steps[0].planner_stats is None


def test_records__csv_append_keeps_one_header(tmp_path):
    records = sample_records()
    path = tmp_path / "r.csv"
    write_csv(records[:1], path, append=True)
    write_csv(records[1:], path, append=True)
    assert read_csv(path) == records
    assert path.read_text().count("policy,") == 1


def test_records__save_records_writes_all_three(tmp_path):
    paths = save_records(sample_records(), tmp_path / "out")
    assert all(p.exists() and p.stat().st_size > 0 for p in paths.values())


def test_records__dict_round_trip_by_hand():
    stats = PlannerStats("pbs", runtime_s=0.5, sum_of_costs=10, makespan=4, hl_generated=3)
    step = StepRecord(step=0, action_time_s=0.6, planner_called=True, planner_status="solved",
                      planner_wall_s=0.55, plan_source="new", planner_stats=stats)
    assert StepRecord.from_dict(step.to_dict()) == step
    assert step.overhead_s == pytest.approx(0.05) and step.planner_runtime_s == 0.5


def test_records__bad_files_raise(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(MapfEnvError, match="invalid JSON"):
        read_json(bad)
    bad.write_text('{"format": "other"}')
    with pytest.raises(MapfEnvError, match="mapf_env.records"):
        read_json(bad)
    csv_path = tmp_path / "bad.csv"
    csv_path.write_text("episode,policy\n0,x\n")
    with pytest.raises(MapfEnvError, match="line 2"):
        read_csv(csv_path)


# -- plots ------------------------------------------------------------------------------------------
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _assert_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 2000


@needs("matplotlib", "viz")
def test_plots__write_non_empty_pngs(tmp_path):
    records = sample_records()
    for name, fn in (("runtime", plots.plot_runtime_over_steps), ("soc", plots.plot_soc_over_steps),
                     ("nodes", plots.plot_nodes_over_steps), ("summary", plots.plot_summary)):
        _assert_png(fn(records, tmp_path / f"{name}.png"))
    for path in plots.write_thesis_charts(records, tmp_path / "thesis", prefix="x_").values():
        _assert_png(path)


@needs("matplotlib", "viz")
def test_plots__one_line_per_record_with_planner_calls():
    records = sample_records()
    fig = plots.plot_runtime_over_steps(records)
    ax = fig.axes[0]
    assert len(ax.get_lines()) == 1 + 3   # one data line; three failure markers (steps 1-3)
    xs, ys = ax.get_lines()[0].get_data()
    assert list(xs) == [0, 1, 2, 3] and ax.get_legend() is not None
    fig = plots.plot_soc_over_steps(records)
    xs, ys = fig.axes[0].get_lines()[0].get_data()
    assert list(xs) == [0] and list(ys) == [8]   # failed calls carry no SOC


def test_plots__summary_table():
    records = sample_records()
    table = plots.summarize(records)
    assert table["scripted"][2]["success_rate"] == 1.0
    assert table["scripted"][2]["soc"] == 8
    assert table["wait, really"][2]["success_rate"] == 0.0
    assert math.isnan(table["wait, really"][2]["soc"])


def test_plots__labels_show_what_varies():
    a, b = sample_records()
    b.policy = a.policy
    b.num_agents = 5
    b.seed = a.seed
    assert plots.record_labels([a, b]) == ["scripted n=2", "scripted n=5"]


# -- selection ----------------------------------------------------------------------------------------
def test_thesis_buckets__match_the_thesis_table():
    assert thesis_buckets(10) == [0]
    assert thesis_buckets(30) == [0, 1, 2]
    assert thesis_buckets(50) == list(range(5))
    assert thesis_buckets(60) == list(range(6)) and thesis_buckets(80) == list(range(8))
    assert thesis_buckets(100) == list(range(10)) and thesis_buckets(95) == list(range(10))
    assert selection_kwargs("first-n", 30) == {"num_agents": 30}
    assert selection_kwargs("buckets", 30) == {"num_agents": 30, "buckets": [0, 1, 2]}
    with pytest.raises(MapfEnvError, match="selection"):
        selection_kwargs("middle", 3)


# -- the real env ------------------------------------------------------------------------------------
def reference_costs(positions: list[np.ndarray], goals: np.ndarray) -> list[int]:
    """DESIGN.md's cost, straight from a trajectory: the last time an agent arrives on its goal
    and stays; 0 if it never leaves it; the episode length if it is not there at the end."""
    steps = len(positions) - 1
    costs = []
    for i, goal in enumerate(goals.tolist()):
        cells = [int(p[i]) for p in positions]
        if cells[-1] != goal:
            costs.append(steps)
            continue
        t = steps
        while t > 0 and cells[t - 1] == goal:
            t -= 1
        costs.append(t)
    return costs


@pytest.mark.parametrize("policy_name", ["random", "pbs"])
def test_run_episode_real__costs_match_an_independent_reference(policy_name, warehouse_map,
                                                                warehouse_even1):
    import mapf_env
    from mapf_env.policies import RandomPolicy

    env = mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=20, buckets=[0, 1],
                                max_cycles=40)
    policy = RandomPolicy() if policy_name == "random" else ExpertPolicy("pbs")
    trajectory = []
    record = run_episode(env, policy, seed=5,
                         on_reset=lambda e: trajectory.append(e.unwrapped.positions),
                         on_step=lambda e, s: trajectory.append(e.unwrapped.positions))
    goals = env.unwrapped.goals
    assert record.agent_costs == reference_costs(trajectory, goals)
    assert record.num_steps == len(trajectory) - 1
    assert [s.agents_at_goal for s in record.steps] == [
        int((p == goals).sum()) for p in trajectory[1:]]
    if policy_name == "pbs":
        assert record.success
    else:
        assert record.truncated and record.num_steps == 40 and not record.success


def test_evaluate_real__grid_of_runs_and_skip_after_failure(warehouse_map, data_dir, tmp_path):
    from mapf_env.evaluation import evaluate

    scens = [data_dir / "scen-even" / f"warehouse-10-20-10-2-1-even-{k}.scen" for k in (1, 2)]
    seen = []
    records = evaluate(warehouse_map, scens, agent_counts=[5, 10],
                       policies=[ExpertPolicy("pbs"), ExpertPolicy("cbs", replan="once")],
                       selection="buckets", progress=False, on_episode=seen.append)
    assert len(records) == 2 * 2 * 2 == len(seen)
    assert {(r.scenario, r.num_agents, r.policy) for r in records} == {
        (s.stem, n, p) for s in scens for n in (5, 10) for p in ("pbs", "cbs/once")}
    assert all(r.success and r.selection == "buckets 0" for r in records)
    write_csv(records, tmp_path / "grid.csv")
    assert read_csv(tmp_path / "grid.csv") == records

    def hopeless():
        return [CallablePolicy(lambda obs: {a: 0 for a in obs}, name="wait")]

    skipped = evaluate(warehouse_map, scens[:1], agent_counts=[5, 10, 20], policies=hopeless,
                       max_cycles=3, skip_larger_after_failure=True, progress=False)
    assert [r.num_agents for r in skipped] == [5, 10, 20]
    assert skipped[0].num_steps == 3 and not skipped[0].aborted
    for r in skipped[1:]:
        assert r.aborted == "not run: failed with 5 agents" and not r.success and not r.steps
    from mapf_env.evaluation.plots import summarize

    assert summarize(skipped)["wait"][20]["success_rate"] == 0.0


def test_run_episode__env_without_at_goal_infos():
    class Quiet(TinyEnv):
        def _infos(self):
            return {a: {} for a in self.agents}

    normal = run_episode(corridor_env(), ExpertPolicy(ScriptedPlanner(straight_paths)))
    quiet = run_episode(Quiet(CORRIDOR, [g(0, 0), g(1, 6)], [g(0, 4), g(1, 2)]),
                        ExpertPolicy(ScriptedPlanner(straight_paths)))
    assert quiet.agent_costs == normal.agent_costs == [4, 4] and quiet.success
    assert [s.agents_at_goal for s in quiet.steps] == [s.agents_at_goal for s in normal.steps]


def test_run_episode_real__observations_off_only_for_policies_that_do_not_need_them(
        warehouse_map, warehouse_even1):
    import mapf_env

    env = mapf_env.parallel_env(warehouse_map, warehouse_even1, num_agents=10, buckets=[0],
                                max_cycles=40)
    seen: list[tuple[bool, object]] = []

    class Watching(ExpertPolicy):
        def act(self, env, observations):
            seen.append((env.unwrapped.build_observations, next(iter(observations.values()))))
            return super().act(env, observations)

    expert = Watching("pbs")
    assert expert.needs_observations is False
    off = run_episode(env, expert, seed=0)
    assert seen and all(flag is False and obs is None for flag, obs in seen)
    assert env.unwrapped.build_observations is True  # restored after the episode

    seen.clear()
    expert.needs_observations = True   # a policy that reads them gets the windows
    on = run_episode(env, expert, seed=0)
    assert all(flag is True and isinstance(obs, np.ndarray) for flag, obs in seen)
    assert on.agent_costs == off.agent_costs and on.success and off.success

    def wait(observations):
        assert all(isinstance(o, np.ndarray) for o in observations.values())
        return {a: 0 for a in observations}

    run_episode(env, CallablePolicy(wait), seed=0)   # no needs_observations: observations on
    env.unwrapped.build_observations = False         # as parallel_env(..., observations=False)
    run_episode(env, CallablePolicy(wait), seed=0)   # turned on for the policy that needs them
    assert env.unwrapped.build_observations is False
