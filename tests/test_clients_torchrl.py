"""The TorchRL recipe (examples/torchrl_rollout.py); runs where torchrl is installed.

``/work/venvs/clients-torchrl/bin/python -m pytest tests/test_clients_torchrl.py`` (any venv with
``torchrl``; docs/rl-clients.md, "Testing the clients").
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("torchrl")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example():
    spec = importlib.util.spec_from_file_location("torchrl_rollout", EXAMPLES / "torchrl_rollout.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["torchrl_rollout"] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("on_goal", ["stay", "remove"])
@pytest.mark.parametrize("per_agent", [False, True])
def test_torchrl_wrapper_resets_and_rolls_out_with_masks(on_goal, per_agent):
    ex = _example()
    env = ex.make_env(4, on_goal=on_goal, one_group_per_agent=per_agent, max_cycles=30)
    td = env.reset()
    groups = ["agents"] if not per_agent else [f"agent_{i}" for i in range(4)]
    for g in groups:
        assert td[g, "action_mask"].dtype.is_floating_point is False
    rollout = env.rollout(40, ex.masked_random_policy, break_when_any_done=False)
    assert rollout.batch_size[0] == 40
    # the masked random policy never chose a move into a wall (the env would flag it)
    for g in groups:
        assert not rollout["next", g, "info", "invalid_action"].any()


def test_the_mask_in_both_places_is_what_breaks_torchrl():
    """The reason for info_action_mask=False (a TorchRL bug, issue 16)."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import mapf_env

    par = mapf_env.parallel_env("empty-8-8", None, num_agents=3, action_mask_in_obs=True)
    with pytest.raises(TypeError):
        PettingZooWrapper(env=par, use_mask=True, categorical_actions=True).reset()
