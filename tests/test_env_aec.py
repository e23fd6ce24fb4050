"""The native AEC env against the form it replaced, turn by turn.

``pettingzoo_aec_env`` is PettingZoo's ``parallel_to_aec`` of the same parallel env inside the
standard wrappers; both are driven with the same actions and every observable of the AEC
protocol is compared after every turn (PettingZoo's api_test runs in test_env_api.py).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import mapf_env
from mapf_env.core.grid import GridMap
from mapf_env.envs import MAPFAECEnv
from mapf_env.envs.aec import pettingzoo_aec_env
from mapf_env.errors import InvalidActionError

ROOM = GridMap.from_ascii("......\n.@..@.\n......\n..@...", name="room")


def _greedy_or_random(env, agent: str, rng: np.random.Generator, greedy: float) -> int:
    """Mostly a shortest-path move (so episodes end in success too), else a random action."""
    if rng.random() >= greedy:
        return int(rng.integers(5))
    core = env.unwrapped.parallel if isinstance(env.unwrapped, MAPFAECEnv) else env.unwrapped
    i = core.agent_index(agent)
    dist = core.episode_instance.heuristics()[i]
    nbrs = core.grid.neighbors[int(core.positions[i])]
    best = [a for a in range(5) if nbrs[a] >= 0]
    return min(best, key=lambda a: dist[nbrs[a]])


def _same(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b and type(a) is type(b), f"{where}: {a!r} != {b!r}"


def _compare(native, ref, where: str) -> None:
    assert native.agents == ref.agents, where
    if not ref.agents:
        return
    assert native.agent_selection == ref.agent_selection, where
    for name in ("rewards", "_cumulative_rewards", "terminations", "truncations", "infos"):
        _same(getattr(native, name), getattr(ref, name), f"{where} {name}")
    for k, (x, y) in enumerate(zip(native.last(), ref.last(), strict=True)):
        _same(x, y, f"{where} last()[{k}]")


def _run_side_by_side(kwargs: dict, episodes: int, seed: int, greedy: float) -> dict[str, int]:
    native, ref = mapf_env.env(**kwargs), pettingzoo_aec_env(**kwargs)
    rng = np.random.default_rng(seed)
    seen = {"terminated": 0, "truncated": 0, "dead_steps": 0, "turns": 0}
    for episode in range(episodes):
        native.reset(seed=seed + episode)
        ref.reset(seed=seed + episode)
        _compare(native, ref, f"episode {episode} reset")
        for turn, agent in enumerate(ref.agent_iter()):
            _, _, term, trunc, _ = ref.last()
            action = None if term or trunc else _greedy_or_random(ref, agent, rng, greedy)
            seen["terminated"] += bool(term)
            seen["truncated"] += bool(trunc)
            seen["dead_steps"] += action is None
            seen["turns"] += 1
            ref.step(action)
            native.step(action)
            _compare(native, ref, f"episode {episode} turn {turn}")
        assert not native.agents
    return seen


@pytest.mark.parametrize("on_goal", ["stay", "remove"])
@pytest.mark.parametrize("dict_obs", [False, True])
def test_native_aec_equals_parallel_to_aec_turn_by_turn(on_goal, dict_obs):
    kwargs = dict(map=ROOM, num_agents=4, max_cycles=25, obs_radius=2, on_goal=on_goal,
                  action_mask_in_obs=dict_obs)
    seen = _run_side_by_side(kwargs, episodes=12, seed=7, greedy=0.85)
    # both ways an episode ends were exercised, with their dead steps
    assert seen["terminated"] > 0 and seen["truncated"] > 0 and seen["dead_steps"] > 0


def test_native_aec_equals_parallel_to_aec_on_a_benchmark_map(warehouse_map, warehouse_even1):
    kwargs = dict(map=warehouse_map, scen=warehouse_even1, num_agents=30, max_cycles=12)
    seen = _run_side_by_side(kwargs, episodes=2, seed=3, greedy=0.5)
    assert seen["truncated"] == 2 * 30


def test_native_aec_without_observations_and_with_rewards():
    kwargs = dict(map=ROOM, num_agents=3, max_cycles=15, observations=False,
                  reward={"arrival": 2.0, "collision": -0.5, "invalid_action": -0.25})
    _run_side_by_side(kwargs, episodes=6, seed=11, greedy=0.6)


def test_order_and_bounds_checks_are_built_in(caplog):
    env = mapf_env.env(ROOM, None, num_agents=2, max_cycles=3)
    with pytest.raises(AttributeError, match="before reset"):
        env.agents  # noqa: B018
    with pytest.raises(AssertionError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (5, -1, 1.0, "up", None):
        with pytest.raises(InvalidActionError):
            env.step(bad)
    env.step(np.int64(4))
    env.step(True)  # an int, as Discrete(5) says
    with pytest.raises(AssertionError, match="step"):
        for _ in env.agent_iter():
            pass  # no step in between
    while env.agents:
        env.step(None if env.terminations[env.agent_selection]
                 or env.truncations[env.agent_selection] else 0)
    env.step(0)  # logged by PettingZoo's EnvLogger, as the order-enforcing wrapper did
    assert "step() called after all agents are terminated" in caplog.text


def test_read_outs_of_the_core_and_pickling():
    env = mapf_env.env(ROOM, None, num_agents=3, max_cycles=10)
    env.reset(seed=2)
    assert env.unwrapped is env and isinstance(env.parallel, mapf_env.envs.MAPFParallelEnv)
    assert env.instance().num_agents == 3 and env.grid is ROOM and env.num_steps == 0
    env.max_cycles = 7
    assert env.parallel.max_cycles == 7
    for _ in range(3):
        env.step(0)
    assert env.num_steps == 1
    clone = pickle.loads(pickle.dumps(env))
    assert clone.agents == env.agents and clone.agent_selection == env.agent_selection
    np.testing.assert_array_equal(clone.last()[0], env.last()[0])
