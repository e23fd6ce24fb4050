"""Episode fingerprints of the parallel and the AEC env: seeded runs hashed step by step.

Each fingerprint is a SHA-256 over every step's positions, rewards, terminations, truncations,
infos and observations (quantised to 1/1000, so a last-bit difference of float arithmetic
between CPUs cannot change it) of seeded episodes with random actions (invalid moves and
conflicts included). The golden values were recorded before the one-call step
(``MAPFParallelEnv._advance_fast``) existed; the step's speed-ups must leave them unchanged.
The same runs are also compared with the general step path in the same process. Also here:
the world's views stay on their blocks after pickling, the compiled-entry fallback, and the AEC
env's forwarding of the core's read-outs.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import mapf_env
from mapf_env.core.grid import GridMap

ROOM = GridMap.from_ascii("......\n.@..@.\n......\n..@...\n......", name="room5")

CONFIGS = {
    "stay": dict(map=ROOM, num_agents=6, max_cycles=40),
    "remove": dict(map=ROOM, num_agents=6, max_cycles=40, on_goal="remove"),
    "mask_in_obs": dict(map=ROOM, num_agents=5, max_cycles=30, action_mask_in_obs=True,
                        obs_radius=2),
    "warehouse": dict(map="warehouse-10-20-10-2-1", num_agents=60, max_cycles=25,
                      scenario_kind="even"),
    "warehouse_remove": dict(map="warehouse-10-20-10-2-1", num_agents=40, max_cycles=25,
                             on_goal="remove", obs_radius=3),
}

GOLDEN = {
    "mask_in_obs": "56afbcc5c53042e39032c7f100437ea5cef8c70f6a52228b5509b1e851768d03",
    "remove": "b3e0301e50aa1692d73cd8490118732bc8e8cc4a70f553d9bd0b4c3c9ff39b9f",
    "stay": "8e783433330b4bc325536c28199778fa0e670e7f90d60f99cc3a04f35212faf6",
    "warehouse": "b36837ba9c9388016ed42d53ec5efd17eb251cc8893c71d86faa59ce9ef3a813",
    "warehouse_remove": "b86070a0406f4d8cee07ba3f33051f8f3487f66f112140ab0581a0597a30aff3",
    "aec_stay": "3f6af004cb936c8c9da896f6015471c2bcecb2e14ae07fb9d7fc6b091a11229e",
    "aec_remove": "b1fbdb22843be22cf5185acfd753e2b1894bc8b32f40bb9d335cfb991deedcc0",
    "aec_mask_in_obs": "446b02849916e29ef9b6701c37211cb4ec449c86bd28ac2b4a1774a7dfa807a1",
}


def _feed(h, value) -> None:
    if isinstance(value, dict):
        for k in value:
            h.update(repr(k).encode())
            _feed(h, value[k])
    elif isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            value = np.rint(value * 1000).astype(np.int32)
        h.update(str(value.dtype).encode() + repr(value.shape).encode() + value.tobytes())
    else:
        h.update(repr((type(value).__name__, value)).encode())


def parallel_fingerprint(kwargs: dict, episodes: int = 3, general: bool = False) -> str:
    env = mapf_env.parallel_env(**kwargs)
    if general:
        env._fast = False
    rng = np.random.default_rng(7)
    h = hashlib.sha256()
    for episode in range(episodes):
        obs, infos = env.reset(seed=episode)
        _feed(h, obs)
        _feed(h, infos)
        while env.agents:
            acts = dict(zip(env.agents, rng.integers(0, 5, len(env.agents)).tolist(),
                            strict=True))
            for out in env.step(acts):
                _feed(h, out)
            _feed(h, env.positions)
            _feed(h, list(env.agents))
    return h.hexdigest()


def aec_fingerprint(kwargs: dict, episodes: int = 2, general: bool = False) -> str:
    env = mapf_env.env(**kwargs)
    if general:
        env.parallel._fast = False
    rng = np.random.default_rng(11)
    h = hashlib.sha256()
    for episode in range(episodes):
        env.reset(seed=episode)
        for agent in env.agent_iter():
            obs, reward, term, trunc, info = env.last()
            _feed(h, agent)
            _feed(h, {"obs": obs, "reward": reward, "term": term, "trunc": trunc,
                      "info": info})
            env.step(None if term or trunc else int(rng.integers(0, 5)))
        _feed(h, env.positions)
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_parallel_fingerprint_unchanged(name):
    assert parallel_fingerprint(CONFIGS[name]) == GOLDEN[name]


@pytest.mark.parametrize("name", ["stay", "remove", "mask_in_obs"])
def test_aec_fingerprint_unchanged(name):
    assert aec_fingerprint(CONFIGS[name]) == GOLDEN["aec_" + name]


@pytest.mark.parametrize("name", ["stay", "remove", "mask_in_obs", "warehouse_remove"])
def test_one_call_step_equals_the_general_path(name):
    assert parallel_fingerprint(CONFIGS[name], episodes=2) == parallel_fingerprint(
        CONFIGS[name], episodes=2, general=True)


def test_world_views_stay_on_their_blocks_after_pickling():
    import pickle

    env = mapf_env.parallel_env(**CONFIGS["stay"])
    env.reset(seed=0)
    env.step({})
    for world in (env._world, pickle.loads(pickle.dumps(env))._world):
        assert np.shares_memory(world.positions, world.agent_i32)
        assert np.shares_memory(world.live_rows, world.agent_bool)
        assert np.shares_memory(world.agent_grid, world.pad_maps)
        assert world.tables is not None and np.shares_memory(world._dist_rows, world.tables)
        assert np.shares_memory(world.distances_t, world.tables)


def test_compiled_entry_matches_types_or_falls_back():
    from mapf_env.envs import kernels

    env = mapf_env.parallel_env(**CONFIGS["stay"])
    env.reset(seed=0)
    env.step({})
    env.step({})
    assert env._fast_fn is not kernels.single_step_kernel   # the entry point is in use
    w = env._world
    keys = np.zeros(w.num_agents, dtype=np.int64)
    call = (env._info.cell_pattern, w.positions, w.at_goal, w.collided, w.invalid,
            w.task_cursor, True, keys)
    kernels.info_keys_kernel(*call)   # compiled for these types
    assert kernels.compiled_entry(kernels.info_keys_kernel, call) is not kernels.info_keys_kernel
    wrong = (env._info.cell_pattern.astype(np.int32), *call[1:])   # a type never compiled
    assert kernels.compiled_entry(kernels.info_keys_kernel, wrong) is kernels.info_keys_kernel
    assert kernels.compiled_entry(len, call) is len   # not a dispatcher: itself


def test_aec_env_reaches_every_public_read_out_of_the_core():
    from pettingzoo import AECEnv

    env = mapf_env.env(**CONFIGS["stay"])
    env.reset(seed=0)
    core = env.parallel
    for name in dir(core):
        if name.startswith("_") or hasattr(AECEnv, name) or name in vars(env):
            continue
        assert hasattr(env, name), name
        if not callable(getattr(core, name)):
            assert np.all(getattr(env, name) == getattr(core, name)), name
    assert env.instance().num_agents == core.instance().num_agents
