"""``mapf_env.parallel_env`` / ``mapf_env.env`` show the env's real arguments (help(), IDEs) and
stay in step with :class:`~mapf_env.envs.parallel.MAPFParallelEnv`."""

from __future__ import annotations

import inspect

import mapf_env
from mapf_env.envs.parallel import MAPFParallelEnv


def _params(fn):
    return [(p.name, p.kind, p.default) for p in inspect.signature(fn).parameters.values()]


def test_factories__have_the_env_constructor_signature():
    expected = _params(MAPFParallelEnv.__init__)[1:]   # without self
    assert _params(mapf_env.parallel_env) == expected, (
        "a MAPFParallelEnv argument was added or changed: repeat it in mapf_env/__init__.py")
    assert _params(mapf_env.env) == expected


def test_factories__forward_every_argument():
    env = mapf_env.parallel_env("empty-8-8", None, num_agents=2, max_cycles=7, obs_radius=2,
                                observations=False)
    assert env.config.max_cycles == 7 and env.config.obs_radius == 2
    assert not env.build_observations
    aec = mapf_env.env("empty-8-8", None, num_agents=2, max_cycles=7)
    assert aec.unwrapped.config.max_cycles == 7
