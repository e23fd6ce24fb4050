"""Goals reached and throughput in the evaluator's records (hand-made, exact)."""

from __future__ import annotations

import numpy as np

import mapf_env
from mapf_env import GridMap
from mapf_env.evaluation import run_episode
from mapf_env.evaluation.records import read_csv, read_json, write_csv, write_json
from mapf_env.policies import ExpertPolicy

LINE = GridMap.from_ascii(".....", name="line-5")


class Script:
    """Plays fixed joint actions (then waits)."""

    name = "script"
    needs_observations = False

    def __init__(self, moves):
        self.moves = moves
        self.t = 0

    def reset(self, env, seed=None):
        self.t = 0

    def act(self, env, observations):
        joint = self.moves[self.t] if self.t < len(self.moves) else (0,) * len(observations)
        self.t += 1
        return dict(zip(env.unwrapped.possible_agents, joint, strict=True))


def test_throughput__one_shot_checkpoints_exact():
    # agent 0: (0,1) then (0,3); agent 1 starts on its only checkpoint (0,4) and waits
    env = mapf_env.parallel_env(LINE, None, starts=[(0, 0), (0, 4)],
                                goals=[[(0, 1), (0, 3)], [(0, 4)]], max_cycles=10)
    rec = run_episode(env, Script([(4, 0), (4, 0), (4, 0)]), seed=0)
    # step 1: agent 0 visits (0,1), agent 1 visits (0,4) by standing there; step 3: (0,3)
    assert [s.goals_reached for s in rec.steps] == [2, 0, 1]
    assert rec.goals_reached == [2, 1] and rec.num_steps == 3 and rec.success
    assert rec.throughput == 3 / 3
    assert rec.agent_costs == [3, 0] and rec.sum_of_costs == 3
    assert rec.lower_bound_soc == 1 + 2 + 0   # legs start->(0,1)->(0,3), and 0
    np.testing.assert_allclose(rec.throughput_over_steps(), [2.0, 1.0, 1.0])


def test_throughput__lifelong_runs_to_max_cycles():
    env = mapf_env.parallel_env(GridMap.from_ascii(".."), None, num_agents=1, goals="random",
                                task_mode="lifelong", max_cycles=6)

    class Shuttle(Script):
        def act(self, env, observations):
            return {"agent_0": 4 if env.unwrapped.positions[0] == 0 else 3}

    rec = run_episode(env, Shuttle([]), seed=1)
    assert rec.task_mode == "lifelong" and rec.num_steps == 6 and rec.success
    assert rec.goals_reached == [6] and rec.throughput == 1.0
    assert [s.goals_reached for s in rec.steps] == [1] * 6


def test_records__round_trip_keeps_goals(tmp_path):
    env = mapf_env.parallel_env(LINE, None, starts=[(0, 0)], goals=[[(0, 2), (0, 0)]],
                                task_mode="lifelong", max_cycles=5)
    rec = run_episode(env, Script([(4,), (4,), (3,), (3,)]), seed=0)
    assert rec.goals_reached == [2] and rec.throughput == 2 / 5
    for write, read, name in ((write_json, read_json, "r.json"), (write_csv, read_csv, "r.csv")):
        back = read(write([rec], tmp_path / name))[0]
        assert back.goals_reached == [2] and back.throughput == rec.throughput
        assert back.task_mode == "lifelong"
        assert [s.goals_reached for s in back.steps] == [s.goals_reached for s in rec.steps]


def test_expert_replans_toward_each_current_checkpoint():
    grid = GridMap.from_ascii("....\n....\n....")
    env = mapf_env.parallel_env(grid, None, starts=[(0, 0), (2, 3)],
                                goals=[[(0, 3), (2, 0), (0, 0)], [(0, 0), (2, 3)]], max_cycles=40)
    for replan in ("every_step", "on_deviation", "once"):
        rec = run_episode(env, ExpertPolicy("pbs", replan=replan), seed=0)
        assert rec.success, replan
        assert rec.goals_reached == [3, 2]


def test_pibt_runs_lifelong_warehouse_streams():
    from mapf_env.policies import make_policy

    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    env = mapf_env.parallel_env(grid, None, num_agents=20, goals="warehouse",
                                task_mode="lifelong", max_cycles=80)
    rec = run_episode(env, make_policy("pibt"), seed=4)
    assert rec.num_steps == 80 and rec.success and rec.task_mode == "lifelong"
    assert sum(rec.goals_reached) > 20 and rec.throughput == sum(rec.goals_reached) / 80
    assert sum(s.collisions for s in rec.steps) == 0


def test_lifelong_charts_write_pngs(tmp_path):
    from mapf_env.evaluation import plots

    env = mapf_env.parallel_env(GridMap.from_ascii("...\n..."), None, num_agents=2,
                                goals="random", task_mode="lifelong", max_cycles=30)
    recs = [run_episode(env, Script([]), seed=s) for s in (0, 1)]
    recs.append(run_episode(env, __import__("mapf_env.policies", fromlist=["x"]).make_policy(
        "pibt"), seed=0))
    out = plots.write_lifelong_charts(recs, tmp_path)
    for path in out.values():
        assert path.stat().st_size > 1000 and path.read_bytes()[:4] == b"\x89PNG"
