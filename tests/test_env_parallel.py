"""Semantics of MAPFParallelEnv: goals, episode end, rewards, infos, seeding, errors, pickling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import mapf_env
from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import (
    MAPFAECEnv,
    MAPFParallelEnv,
    RewardSpec,
    make,
    parallel_env,
    registered_envs,
)
from mapf_env.errors import EnvConfigError, InvalidActionError, ScenarioError

CORRIDOR = GridMap.from_ascii(".....\n.@@@.\n.....", name="corridor")


def _env(starts, goals, grid=CORRIDOR, **kw):
    inst = Instance(grid, grid.cell_ids(starts), grid.cell_ids(goals))
    env = parallel_env(grid, None, num_agents=len(starts), **kw)
    obs, infos = env.reset(options={"instance": inst})
    return env, obs, infos


# -- goals and episode end -----------------------------------------------------------------------
def test_stay__all_terminated_when_all_on_goal_at_once():
    env, _, infos = _env([(0, 0), (0, 4)], [(0, 1), (0, 4)])
    assert infos["agent_1"]["at_goal"] and not infos["agent_0"]["at_goal"]
    # agent 1 leaves its goal while agent 0 arrives: not all home at the same time
    _, rew, term, trunc, infos = env.step({"agent_0": 4, "agent_1": 2})
    assert rew == {"agent_0": 0.0, "agent_1": -1.0}
    assert not any(term.values()) and not any(trunc.values()) and len(env.agents) == 2
    _, rew, term, trunc, infos = env.step({"agent_0": 0, "agent_1": 1})
    assert all(term.values()) and not any(trunc.values())
    assert env.agents == [] and rew == {"agent_0": 0.0, "agent_1": 0.0}
    with pytest.raises(ResetNeeded):
        env.step({})


def test_stay__truncated_at_max_cycles():
    env, *_ = _env([(0, 0), (2, 0)], [(0, 4), (2, 4)], max_cycles=3)
    for _t in range(3):
        _, rew, term, trunc, _ = env.step({"agent_0": 0})  # agent_1 missing: waits
        assert rew == {"agent_0": -1.0, "agent_1": -1.0}
    assert all(trunc.values()) and not any(term.values()) and env.agents == []
    assert env.num_steps == 3


def test_stay__agents_on_goal_keep_blocking():
    env, *_ = _env([(0, 0), (0, 1)], [(0, 2), (0, 1)])
    _, _, _, _, infos = env.step({"agent_0": 4, "agent_1": 0})
    assert env.positions.tolist() == [0, 1] and infos["agent_0"]["collisions"] == 1


def test_remove__agent_leaves_and_frees_its_cell():
    env, *_ = _env([(0, 0), (0, 2)], [(0, 1), (0, 4)], on_goal="remove")
    obs, rew, term, trunc, infos = env.step({"agent_0": 4, "agent_1": 0})
    assert term == {"agent_0": True, "agent_1": False}
    assert set(obs) == {"agent_0", "agent_1"} and env.agents == ["agent_1"]
    assert not env.present[0] and env.instance().num_agents == 1
    # agent 1 may now walk through the removed agent's goal cell
    obs, _, _, _, _ = env.step({"agent_1": 3})
    assert env.positions[1] == CORRIDOR.cell_id(0, 1)
    assert obs["agent_1"][1].sum() == 0  # the removed agent is not seen
    with pytest.raises(InvalidActionError):
        env.step({"agent_1": 9})
    before = env.positions.copy()
    obs, rew, _, _, _ = env.step({"agent_0": 4, "agent_1": 0})  # removed agent: ignored
    assert set(obs) == set(rew) == {"agent_1"} and env.positions.tolist() == before.tolist()


def test_remove__agent_starting_on_goal_is_removed_after_step_one():
    env, *_ = _env([(0, 0), (0, 4)], [(0, 0), (2, 4)], on_goal="remove")
    assert env.agents == ["agent_0", "agent_1"]
    _, rew, term, _, _ = env.step({"agent_0": 0, "agent_1": 2})
    assert term == {"agent_0": True, "agent_1": False} and rew["agent_0"] == 0.0
    _, _, term, _, _ = env.step({"agent_1": 2})
    assert term == {"agent_1": True} and env.agents == []


def test_remove__agent_starting_on_goal_stays_when_it_moves_away_in_step_one():
    env, *_ = _env([(0, 0), (0, 4)], [(0, 0), (2, 4)], on_goal="remove")
    _, _, term, _, infos = env.step({"agent_0": 4, "agent_1": 2})
    assert term == {"agent_0": False, "agent_1": False} and not infos["agent_0"]["at_goal"]
    assert "agent_0" in env.agents and env.positions[0] == CORRIDOR.cell_id(0, 1)


def test_stay__termination_wins_over_truncation_in_the_same_step():
    env, *_ = _env([(0, 0)], [(0, 1)], max_cycles=1)
    _, _, term, trunc, _ = env.step({"agent_0": 4})
    assert term == {"agent_0": True} and trunc == {"agent_0": False} and env.agents == []


def test_infos__action_mask_shared_by_agents_with_the_same_moves_and_read_only():
    # (0, 1) and (0, 2) both allow wait, left, right only; (0, 0) allows wait, down, right
    env, _, infos = _env([(0, 1), (0, 2), (0, 0)], [(0, 1), (0, 2), (0, 0)])
    m0, m1, m2 = (infos[f"agent_{i}"]["action_mask"] for i in range(3))
    assert m0 is m1 and m0 is not m2
    assert m0.tolist() == [1, 0, 0, 1, 1] and m2.tolist() == [1, 0, 1, 0, 1]
    with pytest.raises(ValueError):
        m0[0] = 0


def test_reset__unknown_option_keys_are_ignored():
    env = parallel_env(CORRIDOR, None, num_agents=2)
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5, options={"not_an_option": 1})
    assert all(np.array_equal(first[a], again[a]) for a in first)


def test_max_cycles__setter_rejects_bad_values_with_the_config_error():
    env = parallel_env(CORRIDOR, None, num_agents=1)
    with pytest.raises(EnvConfigError, match="max_cycles"):
        env.max_cycles = 0
    env.max_cycles = 7
    assert env.max_cycles == 7


def test_remove__truncation_of_the_rest():
    env, *_ = _env([(0, 0), (0, 4)], [(0, 1), (2, 4)], on_goal="remove", max_cycles=2)
    _, _, term, trunc, _ = env.step({"agent_0": 4, "agent_1": 0})
    assert term == {"agent_0": True, "agent_1": False}
    _, _, term, trunc, _ = env.step({"agent_1": 0})
    assert trunc == {"agent_1": True} and term == {"agent_1": False} and env.agents == []


# -- rewards and infos -----------------------------------------------------------------------------
def test_rewards__configurable_terms():
    spec = RewardSpec(off_goal=-0.5, on_goal=0.25, arrival=2.0, collision=-3.0,
                      invalid_action=-7.0)
    env, *_ = _env([(0, 0), (0, 2), (2, 0)], [(0, 1), (0, 3), (2, 2)], reward=spec)
    # agent 0 arrives; agent 1 moves into agent 0's old... no: into the wall below (invalid);
    # agent 2 steps left off the map (invalid)
    _, rew, *_ = env.step({"agent_0": 4, "agent_1": 2, "agent_2": 3})
    assert rew == {"agent_0": 0.25 + 2.0, "agent_1": -0.5 - 7.0, "agent_2": -0.5 - 7.0}
    _, rew, *_ = env.step({"agent_0": 0, "agent_1": 3, "agent_2": 0})  # 1 into waiting 0
    assert rew == {"agent_0": 0.25, "agent_1": -0.5 - 3.0, "agent_2": -0.5}
    env2 = parallel_env(CORRIDOR, None, num_agents=1, reward={"off_goal": -2})
    assert env2.config.reward.off_goal == -2.0
    with pytest.raises(EnvConfigError):
        parallel_env(CORRIDOR, None, num_agents=1, reward={"step": -1})
    with pytest.raises(EnvConfigError):
        RewardSpec(off_goal=float("nan"))


def test_infos__keys_and_types():
    env, _, infos = _env([(0, 0)], [(0, 4)])
    info = infos["agent_0"]
    assert set(info) == {"at_goal", "collisions", "invalid_action", "action_mask", "goal_index",
                         "checkpoints_visited"}
    assert info["goal_index"] == 0 and info["checkpoints_visited"] == 0
    assert info["collisions"] == 0 and info["invalid_action"] is False
    assert info["action_mask"].dtype == np.int8 and info["action_mask"].tolist() == [1, 0, 1, 0, 1]
    with pytest.raises(ValueError):
        info["action_mask"][0] = 0  # shared, read-only


def test_infos__entries_are_fresh_mutable_dicts_with_the_step_values():
    import pickle

    env, _, infos = _env([(0, 0), (2, 0)], [(0, 4), (2, 4)])
    first = infos["agent_0"]
    assert type(first) is dict
    first["wrapper_key"] = 1  # wrappers (aec_to_parallel, black-death...) add keys
    clone = pickle.loads(pickle.dumps(first))
    assert clone.keys() == first.keys() and clone["action_mask"].tolist() == [1, 0, 1, 0, 1]
    _, _, _, _, infos = env.step({"agent_0": 1, "agent_1": 0})  # into the wall: invalid
    assert infos["agent_0"]["invalid_action"] is True and infos["agent_1"]["invalid_action"] is False
    _, _, _, _, infos = env.step({"agent_0": 0, "agent_1": 0})
    assert "wrapper_key" not in infos["agent_0"] and infos["agent_0"] is not first
    assert infos["agent_0"]["invalid_action"] is False
    # an agent's entry of a previous step keeps its own values
    _, _, _, _, later = env.step({"agent_0": 4, "agent_1": 1})
    assert later["agent_0"]["action_mask"].tolist() == [1, 0, 0, 1, 1]  # (0, 1): wall below
    assert first["action_mask"].tolist() == [1, 0, 1, 0, 1]


def test_aec_round_trip_through_aec_to_parallel():
    from pettingzoo.utils.conversions import aec_to_parallel

    import mapf_env

    par = aec_to_parallel(mapf_env.env(CORRIDOR, None, num_agents=2))
    obs, infos = par.reset(seed=3)
    _, _, _, _, infos = par.step({a: 0 for a in par.agents})
    assert set(infos) == set(par.agents)


# -- state, instance, accessors ----------------------------------------------------------------
def test_instance_and_state_reflect_the_current_step():
    env, *_ = _env([(0, 0), (2, 0)], [(0, 4), (2, 4)])
    env.step({"agent_0": 4, "agent_1": 1})
    inst = env.instance()
    assert isinstance(inst, Instance)
    assert inst.starts.tolist() == [CORRIDOR.cell_id(0, 1), CORRIDOR.cell_id(1, 0)]
    assert inst.goals.tolist() == [CORRIDOR.cell_id(0, 4), CORRIDOR.cell_id(2, 4)]
    state = env.state()
    assert state.shape == (3, 3, 5) and env.state_space.contains(state)
    np.testing.assert_array_equal(state[0], ~CORRIDOR.passable)
    assert state[1].sum() == 2 and state[1, 0, 1] == 1 and state[1, 1, 0] == 1
    assert state[2, 0, 4] == 1 and state[2, 2, 4] == 1
    assert env.headings.tolist() == [4, 1]
    assert env.episode_instance.starts.tolist() == [0, 10]


def test_reset_before_use_is_required():
    env = parallel_env(CORRIDOR, None, num_agents=2)
    with pytest.raises(ResetNeeded):
        env.state()
    with pytest.raises(ResetNeeded):
        env.step({})


# -- scenario files, selection, seeding ------------------------------------------------------------
def test_scenario_file__first_rows_whatever_the_seed(warehouse_map, warehouse_even1):
    env = parallel_env(warehouse_map, warehouse_even1, num_agents=12)
    expected = warehouse_even1.instance(warehouse_map, num_agents=12)
    for seed in (None, 0, 7):
        env.reset(seed=seed)
        np.testing.assert_array_equal(env.instance().starts, expected.starts)
        np.testing.assert_array_equal(env.instance().goals, expected.goals)


def test_scenario_file__buckets_and_sampling(warehouse_map, warehouse_even1):
    env = parallel_env(warehouse_map, warehouse_even1, buckets="0-2")
    rows = warehouse_even1.select(buckets=[0, 1, 2])
    assert len(env.possible_agents) == rows.size == 30
    env = parallel_env(warehouse_map, warehouse_even1, num_agents=10, buckets=[5, 6],
                       sample_agents=True)
    pool = {tuple(warehouse_even1.starts[r]) for r in warehouse_even1.select(buckets=[5, 6])}
    env.reset(seed=3)
    first = env.instance().starts.copy()
    assert {tuple(c) for c in warehouse_map.coords(first)} <= pool
    env.reset(seed=4)
    assert not np.array_equal(first, env.instance().starts)
    env.reset(seed=3)
    np.testing.assert_array_equal(first, env.instance().starts)
    with pytest.raises(ScenarioError):
        parallel_env(warehouse_map, warehouse_even1, num_agents=451)
    with pytest.raises(EnvConfigError):
        parallel_env(warehouse_map, warehouse_even1, num_agents=21, buckets=[5, 6],
                     sample_agents=True)


def test_generated__seed_fixes_the_instance():
    grid = GridMap.from_ascii("\n".join(["........"] * 6))
    env = parallel_env(grid, None, num_agents=5)
    env.reset(seed=11)
    a = env.instance()
    env.reset(seed=11)
    b = env.instance()
    env.reset()  # continues the stream: a new instance
    c = env.instance()
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)
    assert not (np.array_equal(a.starts, c.starts) and np.array_equal(a.goals, c.goals))
    other = parallel_env(grid, None, num_agents=5)
    other.reset(seed=11)
    other.reset()
    np.testing.assert_array_equal(other.instance().starts, c.starts)


def test_generated__instance_is_that_of_the_generated_scenario():
    from mapf_env.maps.scenarios import generate, generate_instance

    grid = GridMap.from_ascii("\n".join(["....@...", "..@.....", "........", ".....@.."]))
    for make_seed in (lambda: 3, lambda: np.random.default_rng(4)):
        ref = generate(grid, 5, "random", make_seed()).instance(grid)
        fast = generate_instance(grid, 5, "random", make_seed())
        np.testing.assert_array_equal(fast.starts, ref.starts)
        np.testing.assert_array_equal(fast.goals, ref.goals)
        assert fast.name == ref.name
    # the RNG ends in the same state, so the env's stream of episodes is unchanged
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    generate(grid, 5, "random", a)
    generate_instance(grid, 5, "random", b)
    assert a.random() == b.random()


def test_reset_options_instance_is_checked():
    env = parallel_env(CORRIDOR, None, num_agents=2)
    wrong_size = Instance(CORRIDOR, np.array([0], np.int32), np.array([4], np.int32))
    with pytest.raises(EnvConfigError):
        env.reset(options={"instance": wrong_size})
    other_map = GridMap.from_ascii("...\n...")
    with pytest.raises(EnvConfigError):
        env.reset(options={"instance": Instance(other_map, np.array([0, 1], np.int32),
                                                np.array([2, 3], np.int32))})
    with pytest.raises(EnvConfigError):
        env.reset(options={"instance": "not an instance"})


# -- configuration errors -------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, message", [
    ({"on_goal": "vanish"}, "on_goal"),
    ({"num_agents": 0}, "num_agents >= 1"),
    ({"num_agents": 2, "max_cycles": 0}, "max_cycles"),
    ({"num_agents": 2, "obs_radius": 0}, "obs_radius"),
    ({"num_agents": 2, "render_mode": "video"}, "render_mode"),
    ({"num_agents": 2, "buckets": [1]}, "scenario file"),
    ({"num_agents": 2, "scenario_kind": "odd"}, "scenario_kind"),
    ({}, "num_agents="),
    ({"num_agents": 99}, "at most 12"),
])
def test_config__errors_say_what_was_expected(kwargs, message):
    with pytest.raises(EnvConfigError, match=message):
        parallel_env(CORRIDOR, None, **kwargs)


def test_actions__bad_values_raise():
    env, *_ = _env([(0, 0), (2, 0)], [(0, 4), (2, 4)])
    for bad in ({"agent_0": 5}, {"agent_0": -1}, {"agent_9": 0}, {"agent_0": 1.5},
                {"agent_0": True}, [0, 1], {"agent_0": np.array([1, 2])},
                {"agent_0": np.array([1]), "agent_1": 2}, {"agent_0": "up"}):
        with pytest.raises(InvalidActionError):
            env.step(bad)
    assert env.num_steps == 0  # nothing happened
    env.step({"agent_0": np.int32(4), "agent_1": np.int64(1)})
    env.step({"agent_0": None, "agent_1": np.array(0)})
    assert env.positions.tolist() == [1, 5]


# -- registry, top level, pickling ----------------------------------------------------------------
def test_registry_and_top_level_factories():
    assert "mapf_env/MAPF-v0" in registered_envs()
    env = make("mapf_env/MAPF-v0", map=CORRIDOR, num_agents=2)
    assert isinstance(env, MAPFParallelEnv)
    aec = make("mapf_env/MAPF-v0", map=CORRIDOR, num_agents=2, aec=True)
    aec.reset(seed=0)
    assert aec.unwrapped.__class__ is MAPFAECEnv
    assert aec.unwrapped.parallel.__class__ is MAPFParallelEnv
    assert aec.unwrapped.instance().num_agents == 2
    assert isinstance(mapf_env.parallel_env(CORRIDOR, None, num_agents=1), MAPFParallelEnv)
    mapf_env.env(CORRIDOR, None, num_agents=1).reset(seed=1)
    with pytest.raises(EnvConfigError):
        make("mapf_env/Nope-v0")


def test_entry_point_of_pyproject_resolves():
    import importlib
    import tomllib
    from pathlib import Path

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    spec = tomllib.loads(pyproject.read_text())["project"]["entry-points"]["pettingzoo.envs"]
    module, _, attr = spec["mapf_env/MAPF-v0"].partition(":")
    assert getattr(importlib.import_module(module), attr) is MAPFParallelEnv


def test_pickle__round_trip_continues_the_episode(warehouse_map, warehouse_even1):
    env = parallel_env(warehouse_map, warehouse_even1, num_agents=20, render_mode="rgb_array")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step({a: int(rng.integers(5)) for a in env.agents})
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        actions = {a: int(rng.integers(5)) for a in env.agents}
        out_a = env.step(actions)
        out_b = clone.step(actions)
        for da, db in zip(out_a, out_b, strict=True):
            assert da.keys() == db.keys()
            for k in da:
                if isinstance(da[k], dict):
                    assert da[k].keys() == db[k].keys()
                    for key in da[k]:
                        np.testing.assert_array_equal(da[k][key], db[k][key])
                else:
                    np.testing.assert_array_equal(da[k], db[k])
    np.testing.assert_array_equal(env.render(), clone.render())


# -- observations off (planner-driven episodes) ---------------------------------------------------
def test_observations_off__none_per_agent_everything_else_unchanged(warehouse_map,
                                                                     warehouse_even1):
    on = parallel_env(warehouse_map, warehouse_even1, num_agents=30, on_goal="remove")
    off = parallel_env(warehouse_map, warehouse_even1, num_agents=30, on_goal="remove",
                       observations=False)
    assert on.build_observations and not off.build_observations
    obs_on, infos_on = on.reset(seed=1)
    obs_off, infos_off = off.reset(seed=1)
    assert obs_off == dict.fromkeys(obs_on)
    rng = np.random.default_rng(1)
    for t in range(40):
        if not on.agents:
            break
        actions = {a: int(rng.integers(5)) for a in on.agents}
        out_on, out_off = on.step(actions), off.step(actions)
        assert out_on[0].keys() == out_off[0].keys()
        if not 10 < t <= 20:
            assert all(v is None for v in out_off[0].values())
        for d_on, d_off in zip(out_on[1:4], out_off[1:4], strict=True):
            assert d_on == d_off
        assert out_on[4].keys() == out_off[4].keys()
        for agent, info in out_on[4].items():
            assert info.keys() == out_off[4][agent].keys()
            for key in info:
                np.testing.assert_array_equal(info[key], out_off[4][agent][key])
        np.testing.assert_array_equal(on.state(), off.state())
        if t == 10:  # turned back on between steps: the exact observations again
            off.build_observations = True
        if 10 < t <= 20:
            for agent, window in out_on[0].items():
                np.testing.assert_array_equal(window, out_off[0][agent])
        if t == 20:
            off.build_observations = False
    with pytest.raises(EnvConfigError, match="bool"):
        parallel_env(warehouse_map, warehouse_even1, num_agents=3, observations="no")
    with pytest.raises(EnvConfigError, match="bool"):
        on.build_observations = 0


def test_info_action_mask_false_leaves_the_mask_out_of_the_infos_only():
    env = parallel_env(CORRIDOR, None, num_agents=2, action_mask_in_obs=True,
                       info_action_mask=False)
    obs, infos = env.reset(seed=0)
    assert "action_mask" not in infos["agent_0"] and "at_goal" in infos["agent_0"]
    assert obs["agent_0"]["action_mask"].dtype == np.int8
    _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    assert set(infos["agent_1"]) >= {"at_goal", "collisions", "invalid_action"}
    assert "action_mask" not in infos["agent_1"]
    import pickle

    clone = pickle.loads(pickle.dumps(env))
    assert "action_mask" not in clone.step({a: 0 for a in clone.agents})[4]["agent_0"]
    assert "action_mask" in parallel_env(CORRIDOR, None, num_agents=2).reset(seed=0)[1]["agent_0"]
