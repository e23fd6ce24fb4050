"""The RLlib recipe (examples/rllib_ppo.py): shared, masked PPO on a local Ray (2 CPUs).

Runs where ``ray[rllib]`` is installed: ``/work/venvs/clients-rllib/bin/python -m pytest
tests/test_clients_rllib.py`` (docs/rl-clients.md, "Testing the clients").
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example():
    spec = importlib.util.spec_from_file_location("rllib_ppo", EXAMPLES / "rllib_ppo.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["rllib_ppo"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def local_ray():
    import os

    import ray

    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    path = os.pathsep.join([str(EXAMPLES.parent), str(EXAMPLES),
                            os.environ.get("PYTHONPATH", "")])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield
    ray.shutdown()


@pytest.mark.parametrize("layout", ["flat", "hwc"])
def test_rllib_env_adapter_shapes_and_masks(layout):
    ex = _example()
    env = ex.MAPFRLlibEnv({"num_agents": 3, "layout": layout, "seed": 0})
    obs, infos = env.reset()
    o = obs["agent_0"]
    assert env.observation_spaces["agent_0"].contains(o)
    assert o["observations"].shape == ((4 * 5 * 5,) if layout == "flat" else (5, 5, 4))
    np.testing.assert_array_equal(o["action_mask"], infos["agent_0"]["action_mask"])
    done = False
    while not done:
        obs, rew, term, trunc, infos = env.step({a: 0 for a in env.agents})
        done = term["__all__"] or trunc["__all__"]
    assert trunc["__all__"] and env.agents == []


def test_shared_masked_ppo_trains_one_iteration(local_ray):
    import torch
    from ray.rllib.core.columns import Columns

    ex = _example()
    algo = ex.ppo_config({"num_agents": 3, "max_cycles": 16}, env_runners=0, train_batch=256,
                         minibatch=64, epochs=1).build_algo()
    try:
        result = algo.train()
        assert result["env_runners"]["num_env_steps_sampled_lifetime"] >= 256
        module = algo.get_module(ex.MODULE_ID)
        mask = torch.zeros(1, 5)
        mask[0, 3] = 1.0   # only "left" allowed
        batch = {Columns.OBS: {"observations": torch.zeros(1, 4 * 5 * 5), "action_mask": mask}}
        with torch.no_grad():
            logits = module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS]
        assert int(logits.argmax(-1)[0]) == 3
    finally:
        algo.stop()
