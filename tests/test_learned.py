"""The learned policy: dense observation golden values, the model file and card, the factory specs,
the bundled model (numpy only, no SB3), and a tiny run of the training pipeline."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from mapf_env.core.grid import GridMap
from mapf_env.envs import parallel_env
from mapf_env.envs.dense import DENSE_CHANNELS, DenseObserver
from mapf_env.errors import MapfEnvError
from mapf_env.policies import make_policy
from mapf_env.policies.learned import (
    LearnedPolicy,
    MLPScorer,
    bundled_dense_path,
    bundled_model_path,
    card_path,
)
from mapf_env.policies.shield import ShieldedPolicy

GRID = GridMap.from_ascii("....\n.@..\n....")   # (1, 1) blocked


def test_dense_window_golden_values():
    obs = DenseObserver(GRID, radius=1)
    # agent 0 at (0, 0) -> goal (2, 3); agent 1 at (0, 1), on its goal
    positions = np.array([GRID.cell_id(0, 0), GRID.cell_id(0, 1)])
    goals = np.array([GRID.cell_id(2, 3), GRID.cell_id(0, 1)])
    w = obs.observe(positions, goals, step=0)
    c = {name: k for k, name in enumerate(DENSE_CHANNELS)}
    a0 = w[0]
    # window row 0 and column 0 are off the map; (1, 1) is blocked
    np.testing.assert_array_equal(a0[c["obstacles"]], [[1, 1, 1], [1, 0, 0], [1, 0, 1]])
    np.testing.assert_array_equal(a0[c["agents"]], [[0, 0, 0], [0, 0, 1], [0, 0, 0]])
    np.testing.assert_array_equal(a0[c["neighbour_at_goal"]], [[0, 0, 0], [0, 0, 1], [0, 0, 0]])
    # distance 5 from (0,0); (0,1) has 4 and (1,0) has 4: -1/2 each (scale 1/(2r) = 1/2)
    assert a0[c["cost_to_go"], 1, 2] == -0.5 and a0[c["cost_to_go"], 2, 1] == -0.5
    assert a0[c["cost_to_go"], 1, 1] == 0.0 and a0[c["cost_to_go"], 2, 2] == 1.0  # blocked
    # the goal (2, 3) projected onto the window's bottom-right corner
    assert a0[c["goal"], 2, 2] == 1.0 and a0[c["goal"]].sum() == 1.0
    # agent 1 stays on its goal: it wants its own cell, nobody wants agent 0's neighbours but
    # agent 0 itself (its own greedy cell is not shown)
    assert a0[c["neighbour_next"]].sum() == 1.0 and a0[c["neighbour_next"], 1, 2] == 1.0
    assert a0[c["neighbour_togo"], 1, 2] == 0.0
    # stalled: 0 before the first step, then one per step without a move
    assert a0[c["stalled"]].sum() == 0.0
    w = obs.observe(positions, goals, step=1)
    assert w[0, c["stalled"], 1, 1] == 1 / 8 and w[0, c["stalled"], 1, 2] == 1 / 8
    w = obs.observe(positions, goals, step=1)   # same step: not counted twice
    assert w[0, c["stalled"], 1, 1] == 1 / 8


def test_dense_matches_default_window(data_dir):
    env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1", num_agents=60)
    observations, _ = env.reset(seed=0)
    base = env.unwrapped
    dense = DenseObserver(base.grid, 5).observe(base.positions, base.goals, step=0)
    default = np.stack([observations[a] for a in base.possible_agents])
    np.testing.assert_array_equal(dense[:, 0], default[:, 0])
    np.testing.assert_array_equal(dense[:, 1], default[:, 1])
    np.testing.assert_allclose(dense[:, 2], default[:, 3], atol=1e-6)
    np.testing.assert_array_equal(dense[:, 3], default[:, 2])


def _tiny_scorer(radius=2, channels=DENSE_CHANNELS, seed=0):
    rng = np.random.default_rng(seed)
    d = len(channels) * (2 * radius + 1) ** 2
    layers = [(rng.normal(size=(d, 8)), rng.normal(size=8)), (rng.normal(size=(8, 5)),
                                                              np.zeros(5))]
    return MLPScorer(layers, radius, tuple(channels))


def test_model_round_trip_and_card(tmp_path):
    scorer = _tiny_scorer()
    path = scorer.save(tmp_path / "m.npz", card={"seed": 3})
    again = MLPScorer.load(path)
    x = np.random.default_rng(1).random((4, *DenseObserver(GRID, 2).shape)).astype(np.float32)
    np.testing.assert_allclose(again.scores(x), scorer.scores(x), rtol=1e-6)
    card = json.loads(card_path(path).read_text())
    assert card["seed"] == 3 and card["model"]["parameters"] == scorer.num_parameters
    with pytest.raises(MapfEnvError):
        MLPScorer.load(tmp_path / "missing.npz")


def test_factory_specs(tmp_path):
    path = _tiny_scorer().save(tmp_path / "m.npz", card={"shield": {"heuristic_weight": 2.0,
                                                                   "fallback_after": 3,
                                                                   "team_fallback_after": 5}})
    shielded = make_policy(f"learned:model={path}")
    assert isinstance(shielded, ShieldedPolicy) and shielded.name == "learned"
    assert shielded.heuristic_weight == 2.0 and shielded.fallback_after == 3
    assert shielded.team_fallback_after == 5
    assert make_policy(f"learned:model={path}:team_fallback_after=0").team_fallback_after == 0
    shipped = make_policy("learned")  # the bundled card's shield settings
    assert (shipped.heuristic_weight, shipped.fallback_after, shipped.team_fallback_after) == (
        10.0, 8, 4)
    assert shipped.guide and shipped.guide_weight == float("inf") and shipped.guide_release == 16
    assert not make_policy(f"learned:model={path}").guide   # a card without guide entries
    assert make_policy(f"learned:model={path}:swap=false").swap is False
    plain = make_policy(f"learned:model={path}:shield=none")
    assert isinstance(plain, LearnedPolicy) and plain.name == "learned:shield=none"
    with pytest.raises(MapfEnvError):
        make_policy(f"learned:model={path}:colour=blue")
    with pytest.raises(MapfEnvError):
        make_policy(f"learned:model={path}:shield=maybe")


def test_unshielded_policy_runs_and_is_seeded(data_dir):
    from mapf_env.evaluation import run_episode

    path = bundled_dense_path()
    records = []
    for _ in range(2):
        env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                           num_agents=30, max_cycles=20)
        records.append(run_episode(env, make_policy(f"learned:model={path}:shield=none"),
                                   seed=4))
    assert records[0].agent_costs == records[1].agent_costs


def test_bundled_model_loads_with_numpy_only_and_matches_card():
    """The shipped model needs neither SB3 nor torch at decision time, and its card describes it."""
    path = bundled_model_path()
    assert path.is_file(), "the bundled model is package data"
    code = ("import sys; import mapf_env.policies as p; pol = p.make_policy('learned'); "
            "assert 'stable_baselines3' not in sys.modules and 'torch' not in sys.modules; "
            "print(pol.name)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "learned"
    for model in (path, bundled_dense_path()):   # the shipped model and the dense one
        card = json.loads(card_path(model).read_text())
        scorer = MLPScorer.load(model)
        assert card["model"]["parameters"] == scorer.num_parameters
        assert card["model"]["radius"] == scorer.radius
        assert tuple(card["model"]["channels"]) == scorer.channels
        assert card["model"]["file"] == model.name
        assert card["model"]["sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
        for key in ("command", "seed", "commit", "data", "results"):
            assert key in card
        assert model.stat().st_size <= 5 * 2**20


def test_tiny_training_run_lowers_the_loss():
    pytest.importorskip("torch")
    from mapf_env.rl.dense_imitation import ScorerNet, fit, record

    data = record("warehouse:2-2-4-1-1", 6, 2, seed=0, radius=2, time_limit=5.0,
                  max_cycles=40)
    assert len(data) > 50 and data.meta["solved"] == 2
    net = ScorerNet(data.windows[0].size, (32,))
    history = fit(net, data, epochs=6, batch_size=64, lr=3e-3, seed=0)
    assert history[-1]["loss"] < history[0]["loss"]
    scorer = net.export(2, DENSE_CHANNELS)
    x = data.windows[:5].astype(np.float32) / data.scale.reshape(1, -1, 1, 1)
    import torch

    with torch.no_grad():
        ref = net(torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(scorer.scores(x), ref, rtol=1e-4, atol=1e-5)


def test_continued_training_starts_from_the_saved_weights(tmp_path):
    """``--init``: the torch twin of a saved model scores exactly as the model, and a tiny
    continued run (DAgger only, on one chosen cell) records its parent in the card."""
    pytest.importorskip("torch")
    from mapf_env.errors import DatasetError
    from mapf_env.rl.dense_imitation import ScorerNet, parse_cells, run_pipeline

    scorer = MLPScorer.load(bundled_dense_path())
    twin = ScorerNet.from_scorer(scorer).export(scorer.radius, scorer.channels)
    x = np.random.default_rng(0).random((3, len(scorer.channels), 9, 9)).astype(np.float32)
    np.testing.assert_allclose(twin.scores(x), scorer.scores(x), rtol=1e-5, atol=1e-5)
    assert parse_cells("warehouse:2-2-4-1-1=6,8;room-32-32-4=60") == (
        ("warehouse:2-2-4-1-1", (6, 8)), ("room-32-32-4", (60,)))
    with pytest.raises(DatasetError):
        parse_cells("warehouse:2-2-4-1-1")
    parent = tmp_path / "parent.npz"
    _tiny_scorer().save(parent, card={"command": "tiny", "seed": 1})
    from mapf_env.rl.dense_imitation import record

    record("warehouse:2-2-4-1-1", 6, 1, seed=0, radius=2, max_cycles=30).save(
        tmp_path / "demos.npz")
    _, card = run_pipeline(tmp_path / "child.npz", budget_s=4.0, dagger_rounds=1, radius=2,
                           init=parent, dataset=tmp_path / "demos.npz",
                           dagger_maps=(("warehouse:2-2-4-1-1", (6,)),), label_every=4,
                           device="cpu", log=lambda s: None)
    assert card["parent"]["command"] == "tiny" and card["fit"] == []
    assert card["dagger"][0]["new"][0]["agents"] == 6
