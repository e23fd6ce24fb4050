"""The Tianshou recipe (examples/tianshou_dqn.py): a shared DQN on the AEC env with masks.

Runs where tianshou is installed: ``/work/venvs/clients-tianshou/bin/python -m pytest
tests/test_clients_tianshou.py`` (docs/rl-clients.md, "Testing the clients").
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("tianshou")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _example():
    spec = importlib.util.spec_from_file_location("tianshou_dqn", EXAMPLES / "tianshou_dqn.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["tianshou_dqn"] = module
    spec.loader.exec_module(module)
    return module


def test_shared_dqn_trains_on_the_aec_env_and_respects_masks():
    import torch
    from tianshou.data import Batch

    ex = _example()
    dqn, returns = ex.train(num_agents=3, steps=300, max_cycles=16)
    before = [p.detach().clone() for p in dqn.policy.parameters()]
    assert returns, "at least one episode finished"
    env = ex.make_env(3, max_cycles=16)
    obs, _ = env.reset()
    assert set(obs) == {"agent_id", "obs", "mask"} and obs["agent_id"] == "agent_0"
    only = np.zeros((1, 5), dtype=bool)
    only[0, 2] = True   # pretend "down" is the only legal move
    batch = Batch(obs=Batch(obs=obs["obs"][None], mask=only, agent_id=np.array(["agent_0"])),
                  info=Batch())
    with torch.no_grad():
        assert int(dqn.policy(batch).act[0]) == 2
    assert all(torch.equal(a, b) for a, b in zip(before, dqn.policy.parameters(), strict=True))
