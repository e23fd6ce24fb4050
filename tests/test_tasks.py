"""Checkpoint sequences and lifelong goals in the env (rules of mapf_env.envs.tasks)."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env import EnvConfigError, GridMap
from mapf_env.envs.tasks import warehouse_cells
from mapf_env.types import Action

OPEN = GridMap.from_ascii("....\n....\n....", name="open-3-4")
LINE = GridMap.from_ascii(".....", name="line-5")
TWO = GridMap.from_ascii("..", name="two")
R, L, W, U, D = int(Action.RIGHT), int(Action.LEFT), int(Action.WAIT), int(Action.UP), \
    int(Action.DOWN)


def _env(grid, starts, goals, **kw):
    env = mapf_env.parallel_env(grid, None, starts=starts, goals=goals, **kw)
    obs, infos = env.reset(seed=0)
    return env, infos


def _step(env, *actions):
    return env.step(dict(zip(env.possible_agents, actions, strict=False)))


def test_checkpoints__visited_in_order_only():
    # checkpoint 1 (0, 2) is passed before checkpoint 0 (0, 4): passing does not count
    env, _ = _env(LINE, [(0, 0)], [[(0, 4), (0, 2)]])
    for _ in range(3):
        _step(env, R)
    assert env.unwrapped.task_state().cursor.tolist() == [0]
    _, _, _, _, infos = _step(env, R)   # on (0, 4): visits checkpoint 0
    assert infos["agent_0"]["goal_index"] == 1 and infos["agent_0"]["checkpoints_visited"] == 1
    assert env.unwrapped.goals.tolist() == [2]
    assert infos["agent_0"]["at_goal"] is False
    _step(env, L)
    _, _, terms, _, infos = _step(env, L)
    assert infos["agent_0"]["checkpoints_visited"] == 2 and infos["agent_0"]["goal_index"] == 1
    assert terms["agent_0"] is True and infos["agent_0"]["at_goal"] is True


def test_checkpoints__visiting_needs_standing_there_after_a_step():
    # a start on the first checkpoint visits it at the end of step 1, not at reset
    env, infos = _env(LINE, [(0, 0), (0, 1)], [[(0, 0), (0, 3)], [(0, 2)]])
    assert infos["agent_0"]["checkpoints_visited"] == 0 and env.unwrapped.goals[0] == 0
    # agent 0 moves right into agent 1, who waits: blocked, so it stays on (0, 0) -> visit
    _, rewards, _, _, infos = _step(env, R, W)
    assert infos["agent_0"]["collisions"] == 1
    assert infos["agent_0"]["checkpoints_visited"] == 1 and env.unwrapped.goals[0] == 3
    # a blocked move onto a checkpoint does not visit it
    env, _ = _env(LINE, [(0, 0), (0, 1)], [[(0, 1)], [(0, 4)]])
    _, _, _, _, infos = _step(env, R, W)
    assert infos["agent_0"]["checkpoints_visited"] == 0


def test_checkpoints__consecutive_same_cell_visited_in_one_step():
    env, _ = _env(LINE, [(0, 0)], [[(0, 1), (0, 1), (0, 3)]])
    _, _, _, _, infos = _step(env, R)
    assert infos["agent_0"]["checkpoints_visited"] == 2 and env.unwrapped.goals[0] == 3


def test_one_shot__ends_when_all_visited_and_on_last_at_once():
    env, _ = _env(LINE, [(0, 0), (0, 4)], [[(0, 1), (0, 0)], [(0, 3)]], max_cycles=20)
    _, _, terms, _, _ = _step(env, R, L)   # agent 0 visits (0, 1); agent 1 on its last goal
    assert not any(terms.values()) and env.agents
    _, _, terms, _, infos = _step(env, L, W)
    assert all(terms.values()) and not env.agents
    assert [infos[a]["checkpoints_visited"] for a in env.possible_agents] == [2, 1]


def test_one_shot__remove_only_after_the_last_checkpoint():
    env, _ = _env(LINE, [(0, 0)], [[(0, 1), (0, 2)]], on_goal="remove")
    _, _, terms, _, _ = _step(env, R)
    assert not terms["agent_0"] and env.agents == ["agent_0"]
    _, _, terms, _, _ = _step(env, R)
    assert terms["agent_0"] and env.agents == []


def test_rewards__a_visit_scores_as_on_goal_with_the_arrival_bonus():
    env = mapf_env.parallel_env(LINE, None, starts=[(0, 0)], goals=[[(0, 1), (0, 3)]],
                                reward={"arrival": 5.0})
    env.reset(seed=0)
    _, rewards, _, _, _ = _step(env, R)
    assert rewards["agent_0"] == 5.0   # on goal (0) + arrival
    _, rewards, _, _, _ = _step(env, R)
    assert rewards["agent_0"] == -1.0


def test_lifelong__explicit_sequence_end_keeps_the_last_goal():
    env, _ = _env(LINE, [(0, 0)], [[(0, 1)]], task_mode="lifelong", max_cycles=4)
    _, _, terms, truncs, infos = _step(env, R)
    assert infos["agent_0"]["checkpoints_visited"] == 1 and infos["agent_0"]["at_goal"]
    assert not terms["agent_0"] and not truncs["agent_0"]
    for _ in range(2):
        _step(env, W)
    assert env.unwrapped.goals_reached.tolist() == [1]
    _, _, terms, truncs, _ = _step(env, W)
    assert truncs["agent_0"] and not terms["agent_0"] and not env.agents


def test_lifelong__no_remove():
    with pytest.raises(EnvConfigError):
        mapf_env.parallel_env(LINE, None, starts=[(0, 0)], goals=[[(0, 1)]],
                              task_mode="lifelong", on_goal="remove")


def test_lifelong__generated_goals_grow_the_sequences_and_alternate():
    # two cells: every generated goal is the other cell, so the agent visits one per step
    env = mapf_env.parallel_env(TWO, None, num_agents=1, goals="random", task_mode="lifelong",
                                max_cycles=50)
    env.reset(seed=3)
    start = int(env.unwrapped.positions[0])
    assert env.unwrapped.goals[0] == 1 - start
    for t in range(40):
        move = R if env.unwrapped.positions[0] == 0 else L
        _, _, _, _, infos = _step(env, move)
        assert infos["agent_0"]["checkpoints_visited"] == t + 1
    state = env.unwrapped.task_state()
    cells = state.checkpoints(0)
    assert cells.shape[0] == 41 and state.cursor.tolist() == [40]     # past the capacity 16
    assert cells.tolist() == [(1 - start + k) % 2 for k in range(41)]
    assert state.mode == "lifelong" and state.source == "random"


def _sequences(env, seed, steps, policy_seed):
    env.reset(seed=seed)
    rng = np.random.default_rng(policy_seed)
    for _ in range(steps):
        env.step({a: int(rng.integers(5)) for a in env.agents})
    state = env.unwrapped.task_state()
    return [state.checkpoints(i).tolist() for i in range(state.num_agents)], \
        env.unwrapped.positions


def test_lifelong__goal_sequences_depend_on_the_reset_seed_only():
    env = mapf_env.parallel_env(OPEN, None, num_agents=3, goals="random", task_mode="lifelong",
                                max_cycles=400)
    a, _ = _sequences(env, 7, 300, policy_seed=1)
    b, _ = _sequences(env, 7, 300, policy_seed=2)   # other moves, other visit times
    for x, y in zip(a, b, strict=True):
        k = min(len(x), len(y))
        assert k >= 2 and x[:k] == y[:k]
    c, _ = _sequences(env, 8, 300, policy_seed=1)
    assert a != c
    for seq in a:   # never the same goal twice in a row
        assert all(p != q for p, q in zip(seq, seq[1:], strict=False))


def test_one_shot__generated_checkpoints_and_reproducible_starts():
    env = mapf_env.parallel_env(OPEN, None, num_agents=2, goals="random", num_checkpoints=3)
    env.reset(seed=5)
    s1 = env.unwrapped.task_state()
    p1 = env.unwrapped.positions
    env.reset(seed=5)
    s2 = env.unwrapped.task_state()
    assert s1.cells.tolist() == s2.cells.tolist() and s1.lengths.tolist() == [3, 3]
    assert env.unwrapped.positions.tolist() == p1.tolist()
    assert env.unwrapped.goals.tolist() == s1.cells[s1.offsets[:-1]].tolist()


def test_warehouse__goals_alternate_pick_and_station():
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    picks, stations = warehouse_cells(grid)
    assert picks.size and stations.size and not np.intersect1d(picks, stations).size
    cols = grid.coords(stations)[:, 1]
    assert set(cols.tolist()) == {1, grid.width - 2}
    env = mapf_env.parallel_env(grid, None, num_agents=4, goals="warehouse",
                                num_checkpoints=6)
    env.reset(seed=0)
    state = env.unwrapped.task_state()
    for i in range(4):
        seq = state.checkpoints(i)
        assert np.isin(seq[0::2], picks).all() and np.isin(seq[1::2], stations).all()


def test_observation_goal_channel_follows_the_current_goal():
    env, _ = _env(LINE, [(0, 0)], [[(0, 1), (0, 4)]], obs_radius=2)
    obs, *_ = _step(env, R)
    single = mapf_env.parallel_env(LINE, None, starts=[(0, 1)], goals=[[(0, 4)]], obs_radius=2)
    ref, _ = single.reset(seed=0)
    np.testing.assert_array_equal(obs["agent_0"], ref["agent_0"])


def test_instance_gives_current_goals():
    env, _ = _env(LINE, [(0, 0)], [[(0, 1), (0, 4)]])
    _step(env, R)
    inst = env.unwrapped.instance()
    assert inst.starts.tolist() == [1] and inst.goals.tolist() == [4]


def test_task_state__contract():
    env, _ = _env(OPEN, [(0, 0), (2, 3)], [[(0, 2), (2, 0)], [(2, 2)]])
    s = env.unwrapped.task_state()
    assert s.cells.dtype == np.int32 and s.offsets.dtype == np.int32
    assert s.cursor.dtype == np.int32
    assert s.offsets.tolist() == [0, 2, 3] and s.cells.tolist() == [2, 8, 10]
    assert s.visited(0).tolist() == [False, False]
    s.cells[0] = 99   # a snapshot
    assert env.unwrapped.task_state().cells[0] == 2


@pytest.mark.parametrize("kwargs, match", [
    ({"starts": [(0, 0)], "goals": [[(0, 9)]]}, "inside"),
    ({"starts": [(0, 0), (0, 0)], "goals": [[(0, 1)], [(0, 2)]]}, "distinct starts"),
    ({"starts": [(0, 0)], "goals": [[]]}, "at least one checkpoint"),
    ({"starts": [(0, 0)], "goals": [[(0, 1)], [(0, 2)]]}, "one checkpoint list"),
    ({"goals": [[(0, 1)]]}, "starts="),
    ({"starts": [(0, 0)]}, "goals="),
    ({"starts": [(0, 0)], "goals": "nearby"}, "random"),
    ({"starts": [(0, 0)], "goals": [[(0, 1)]], "task_mode": "forever"}, "task_mode"),
])
def test_explicit__bad_input(kwargs, match):
    with pytest.raises(EnvConfigError, match=match):
        mapf_env.parallel_env(LINE, None, **kwargs)


def test_explicit__unreachable_and_blocked_checkpoints():
    grid = GridMap.from_ascii("..@..")
    with pytest.raises(EnvConfigError, match="reachable"):
        mapf_env.parallel_env(grid, None, starts=[(0, 0)], goals=[[(0, 1), (0, 4)]])
    with pytest.raises(EnvConfigError, match="blocked"):
        mapf_env.parallel_env(grid, None, starts=[(0, 0)], goals=[[(0, 2)]])


@pytest.mark.parametrize("source", ["warehouse", "random"])
def test_upcoming_goals__equal_the_goals_the_env_then_assigns(source):
    from mapf_env.evaluation import run_episode
    from mapf_env.policies import make_policy

    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    env = mapf_env.parallel_env(grid, None, num_agents=20, goals=source, task_mode="lifelong",
                                max_cycles=120)
    seen = []

    def look(e, _step):
        if e.unwrapped.num_steps in (0, 30):
            seen.append(e.unwrapped.upcoming_goals(12))

    env.reset(seed=4)
    seen.append(env.unwrapped.upcoming_goals(12))
    before = env.unwrapped.task_state()
    assert np.array_equal(env.unwrapped.task_state().cells, before.cells)   # nothing changed
    run_episode(env, make_policy("pibt"), seed=4, on_step=look)
    final = env.unwrapped.task_state()
    assert len(seen) == 2 and final.cursor.max() >= 3   # the env generated goals past the first ones
    for ahead in seen:
        for i in range(20):
            mine, theirs = ahead.checkpoints(i), final.checkpoints(i)
            n = min(len(mine), len(theirs))
            assert len(mine) >= ahead.cursor[i] + 12
            assert mine[:n].tolist() == theirs[:n].tolist()
    # explicit sequences come back as they are
    explicit = mapf_env.parallel_env(OPEN, None, starts=[(0, 0)], goals=[[(2, 3), (0, 3)]],
                                     task_mode="lifelong")
    explicit.reset(seed=0)
    assert explicit.unwrapped.upcoming_goals(5).cells.tolist() == \
        explicit.unwrapped.task_state().cells.tolist()
