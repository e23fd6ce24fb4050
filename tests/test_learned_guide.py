"""A guide-imitation model in the guided shield and unshielded: conflict-free joint moves, the
guide channels it sees match the shield's own guide state, the specs and the card defaults,
the bundled model behind both ``learned`` and ``learned:shield=none``, and a tiny run of the
training command (``mapf_env.rl.ship_model``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapf_env.envs import parallel_env
from mapf_env.envs.dense import DENSE_CHANNELS
from mapf_env.errors import MapfEnvError
from mapf_env.policies import make_policy
from mapf_env.policies.learned import (
    GUIDE_CHANNELS,
    MLPScorer,
    bundled_dense_path,
    bundled_model_path,
    card_path,
)
from mapf_env.policies.learned_guide import (
    GUIDE_SHIELD_DEFAULTS,
    GuideModelShield,
    is_guide_model,
)
from tests.test_shield import _assert_moves_are_executed_exactly, _random_instance

CHANNELS = (*DENSE_CHANNELS, *GUIDE_CHANNELS)


def _guide_model(seed: int = 0, radius: int = 2, hidden: int = 8) -> MLPScorer:
    """A random guide-imitation model (numpy weights, no torch)."""
    rng = np.random.default_rng(seed)
    inputs = len(CHANNELS) * (2 * radius + 1) ** 2
    layers = [(rng.normal(size=(inputs, hidden)), rng.normal(size=hidden)),
              (rng.normal(size=(hidden, 5)), rng.normal(size=5))]
    return MLPScorer(layers, radius, CHANNELS)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), size=st.integers(3, 7), agents=st.integers(1, 16),
       walls=st.sampled_from([0.0, 0.15, 0.3]), swap=st.booleans(),
       weight=st.sampled_from([0.0, 10.0]), fallback=st.sampled_from([0, 2]),
       team=st.sampled_from([0, 4]), release=st.sampled_from([0, 3]))
def test_guide_model_shield_moves_are_executed_exactly(seed, size, agents, walls, swap, weight,
                                                       fallback, team, release):
    inst = _random_instance(seed, size, agents, walls)
    env = parallel_env(inst.grid, None, num_agents=inst.num_agents, max_cycles=12,
                       observations=False)
    env.reset(seed=0, options={"instance": inst})
    policy = GuideModelShield(_guide_model(seed), swap=swap, heuristic_weight=weight,
                              fallback_after=fallback, team_fallback_after=team,
                              guide_release=release)
    policy.reset(env, seed=0)
    _assert_moves_are_executed_exactly(env, policy, inst.grid, invalid_checked=False)


class _Recording:
    """Wraps a scorer and keeps the windows it was given."""

    def __init__(self, scorer: MLPScorer) -> None:
        self.inner = scorer
        self.radius, self.channels = scorer.radius, scorer.channels
        self.seen: list[np.ndarray] = []

    def scores(self, x: np.ndarray) -> np.ndarray:
        self.seen.append(np.array(x))
        return self.inner.scores(x)


@pytest.mark.parametrize("release", [0, 2])
def test_the_model_sees_the_shields_guide_moves_and_priorities(data_dir, release):
    """Every step the model's ``guide_self`` channel marks exactly the guide move the shield
    then applies (after its own update and release count), and ``priority_above`` marks the
    agents whose priority this step is higher."""
    env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-random-1",
                       num_agents=40, max_cycles=30, observations=False)
    env.reset(seed=1)
    policy = GuideModelShield(_guide_model(1, radius=4), guide_release=release,
                              heuristic_weight=10.0)
    policy.reset(env, seed=1)
    spy = _Recording(policy.scorer.scorer)
    policy.scorer.scorer = spy   # type: ignore[assignment]
    base = env.unwrapped
    neighbors = base.grid.neighbors
    k_self = CHANNELS.index("guide_self")
    k_prio = CHANNELS.index("priority_above")
    released = 0
    while env.agents:
        agents = list(env.agents)
        cells = base.positions[[base.agent_index(a) for a in agents]]
        actions = policy.act(env, {a: None for a in agents})
        rows = np.array([policy._index[a] for a in agents])
        x = spy.seen[-1]
        guide = policy.guide_paths
        assert guide is not None
        released += int(guide.released.sum())
        moves = guide.moves(neighbors, rows, cells)   # the shield's, after its observe
        for i in range(len(agents)):
            marked = np.argwhere(x[i, k_self] > 0)
            if moves[i] < 0:
                assert marked.size == 0
            else:
                target = neighbors[cells[i], moves[i]]
                r, c = divmod(int(target), base.grid.width)
                r0, c0 = divmod(int(cells[i]), base.grid.width)
                assert marked.tolist() == [[r - r0 + 4, c - c0 + 4]]
        prio = policy._priorities[rows]
        centre_above = x[:, k_prio, 4, 4]
        assert not centre_above.any()   # one's own cell is never above oneself
        for i, j in ((0, 1), (1, 0)):
            dr, dc = np.subtract(divmod(int(cells[j]), base.grid.width),
                                 divmod(int(cells[i]), base.grid.width))
            if abs(dr) <= 4 and abs(dc) <= 4:
                assert bool(x[i, k_prio, dr + 4, dc + 4]) == bool(prio[j] > prio[i])
        env.step(actions)
    if release:
        assert released > 0, "the release case was not exercised"


def test_specs_of_a_guide_model_and_its_card(tmp_path):
    from mapf_env.policies.guide_imitation import GuideImitationPolicy

    path = _guide_model(2, radius=4).save(tmp_path / "g.npz", card={
        "kind": "guide-imitation", "shield": {**GUIDE_SHIELD_DEFAULTS, "heuristic_weight": 4.0},
        "unshielded": {"rule": "yield", "deterministic": True}})
    shielded = make_policy(f"learned:model={path}")
    assert isinstance(shielded, GuideModelShield) and shielded.name == "learned"
    assert shielded.heuristic_weight == 4.0 and shielded.guide and shielded.guide_release == 16
    assert shielded.fallback_after == 8 and shielded.team_fallback_after == 4
    assert make_policy(f"learned:model={path}:swap=false").swap is False
    assert make_policy(f"learned:model={path}:heuristic_weight=2").heuristic_weight == 2.0
    plain = make_policy(f"learned:model={path}:shield=none")
    assert isinstance(plain, GuideImitationPolicy) and plain.rule == "yield"
    assert plain.name == "learned:shield=none"
    assert make_policy(f"learned:model={path}:shield=none:rule=none").rule == "none"
    for bad in ("guide=false", "rule=yield", "shield=lacam", "shield=none:guide=true",
                "shield=none:jitter=0.1", "temperature=0.5", "shield=none:swap=false"):
        with pytest.raises(MapfEnvError):
            make_policy(f"learned:model={path}:{bad}")
    # a card without the entries (an experiment's model): unshielded rule none, shield defaults
    bare = _guide_model(3, radius=4).save(tmp_path / "bare.npz")
    assert make_policy(f"learned:model={bare}:shield=none").rule == "none"
    assert make_policy(f"learned:model={bare}").heuristic_weight == 10.0


def _model_of(policy) -> MLPScorer:
    inner = policy.scorer if hasattr(policy, "scorer") else None
    while inner is not None and not isinstance(inner, MLPScorer):
        inner = getattr(inner, "scorer", None)
    assert inner is not None
    return inner


def test_learned_and_unshielded_run_the_same_bundled_model():
    bundled = MLPScorer.load(bundled_model_path())
    for spec in ("learned", "learned:shield=none"):
        model = _model_of(make_policy(spec))
        assert len(model.layers) == len(bundled.layers)
        for (w, b), (w0, b0) in zip(model.layers, bundled.layers, strict=True):
            np.testing.assert_array_equal(w, w0)
            np.testing.assert_array_equal(b, b0)
    card = json.loads(card_path(bundled_model_path()).read_text())
    assert card.get("kind", "dense") == ("guide-imitation" if is_guide_model(bundled)
                                         else "dense")
    # the dense-only variants run the bundled dense model
    dense = MLPScorer.load(bundled_dense_path())
    assert not is_guide_model(dense)
    assert _model_of(make_policy("learned:shield=none:guide=true").off_path).channels == \
        dense.channels


def test_tiny_ship_model_run_writes_a_card_both_specs_load(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    from mapf_env.errors import DatasetError
    from mapf_env.rl import ship_model

    monkeypatch.setattr(ship_model, "POGEMA_COUNTS", (8,))
    monkeypatch.setattr(ship_model, "WAREHOUSE_CELLS", (("warehouse:2-2-4-1-1", (6,)),))
    out = tmp_path / "m.npz"
    ship_model.main(["--out", str(out), "--episodes", "1", "--warehouse-episodes", "2",
                     "--epochs", "2", "--hidden", "16", "--dagger-rounds", "1",
                     "--dagger-episodes", "1", "--validate-pogema", "0",
                     "--validate-warehouse", "0", "--device", "cpu"])
    card = json.loads(card_path(out).read_text())
    assert card["kind"] == "guide-imitation" and card["unshielded"]["rule"] == "yield"
    assert card["shield"] == GUIDE_SHIELD_DEFAULTS and card["chosen_round"] in (0, 1)
    assert [r["round"] for r in card["rounds"]] == [0, 1]
    first = card["rounds"][0]["fit"]
    assert first[-1]["loss"] < first[0]["loss"]
    assert isinstance(make_policy(f"learned:model={out}"), GuideModelShield)
    assert make_policy(f"learned:model={out}:shield=none").rule == "yield"
    with pytest.raises(DatasetError):
        ship_model.training_instances("warehouse:2-2-4-1-1", 4, 1, seed=1999)


def test_prepare_fills_the_distance_rows_and_changes_no_move(data_dir):
    """``prepare(env)`` (called by a shield at reset) fills the window's distance rows; the
    moves are the same with and without it."""
    runs = []
    for prepare in (False, True):
        env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-random-1",
                           num_agents=20, max_cycles=6, observations=False)
        env.reset(seed=2)
        policy = GuideModelShield(_guide_model(4, radius=4))
        policy.reset(env, seed=2)
        if prepare:
            policy.scorer.prepare(env)
            observer = policy.scorer._observer
            assert observer is not None and (observer._goals == env.unwrapped.goals).all()
        moves = []
        while env.agents:
            actions = policy.act(env, {a: None for a in env.agents})
            moves.append(sorted(actions.items()))
            env.step(actions)
        runs.append(moves)
    assert runs[0] == runs[1]
