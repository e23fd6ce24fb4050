"""The guide-imitation experiment (mapf_env.policies.guide_imitation, mapf_env.rl.guide_imitation):
the guide channels, the teacher mode equal to pibt:guide=true:guide_release=16, the training
seed guard, and a tiny training run whose model loads and runs unshielded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import parallel_env
from mapf_env.envs.dense import DENSE_CHANNELS
from mapf_env.errors import DatasetError, MapfEnvError
from mapf_env.policies.guide import GuidePIBTPolicy
from mapf_env.policies.guide_imitation import GuideImitationPolicy, guide_windows
from mapf_env.policies.learned import GUIDE_CHANNELS, MLPScorer, load_learned
from mapf_env.rl.dense_imitation import ScorerNet, fit
from mapf_env.rl.guide_imitation import record


def test_guide_windows_golden_values():
    """Own guide cell, the others' intentions (not its own), higher priorities, on a 5 x 5."""
    grid = GridMap.from_passable(np.ones((5, 5), dtype=bool))
    cells = grid.cell_ids(np.array([[2, 2], [2, 3], [0, 0]]))
    nxt = np.array([grid.cell_ids(np.array([[2, 3]]))[0],      # 0 intends 1's cell
                    grid.cell_ids(np.array([[2, 3]]))[0] - 5,   # 1 intends (1, 3)
                    -1])                                        # 2 has no guide move
    out = guide_windows(grid, 1, cells, nxt, np.array([1.0, 2.0, 0.5]))
    assert out.shape == (3, 3, 3, 3)
    # agent 0 (centre (2, 2)): own move right, agent 1's intention up-right, 1 ranks above
    assert out[0, 0].tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    assert out[0, 1].tolist() == [[0, 0, 1], [0, 0, 0], [0, 0, 0]]
    assert out[0, 2].tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    # agent 1 (centre (2, 3)): agent 0 intends its own cell; nobody ranks above it
    assert out[1, 1].tolist() == [[0, 0, 0], [0, 1, 0], [0, 0, 0]]
    assert out[1, 2].sum() == 0
    assert out[2, 0].sum() == 0


def _small() -> list[Instance]:
    grid = GridMap.from_passable(np.ones((6, 6), dtype=bool))
    out = []
    for s in range(2):
        env = parallel_env(grid, None, num_agents=8, max_cycles=30, observations=False)
        env.reset(seed=s)
        out.append(env.unwrapped.instance())
        env.close()
    return out


def test_teacher_mode_is_guided_pibt_step_for_step():
    inst = _small()[0]
    envs = [parallel_env(inst.grid, None, num_agents=8, max_cycles=30, observations=False)
            for _ in range(2)]
    pols = [GuideImitationPolicy(None, seed=1), GuidePIBTPolicy(release_after=16, seed=1)]
    for env, pol in zip(envs, pols, strict=True):
        env.reset(seed=1, options={"instance": inst})
        pol.reset(env, seed=1)
    while envs[0].agents:
        a = pols[0].act(envs[0], {x: None for x in envs[0].agents})
        b = pols[1].act(envs[1], {x: None for x in envs[1].agents})
        assert a == b
        assert pols[0].last_features is not None
        assert pols[0].last_features.shape[1] == 8 + len(GUIDE_CHANNELS)
        envs[0].step(a)
        envs[1].step(b)


def test_training_seeds_below_2000_are_refused():
    with pytest.raises(DatasetError, match="2000"):
        record(64, 1, seed=1000)


def test_tiny_training_run_loads_and_runs_unshielded(tmp_path):
    torch.manual_seed(0)
    data = record(8, 2, seed=0, instances=_small(), sample_rate=1.0)
    assert len(data) > 0 and data.windows.shape[1:] == (11, 9, 9)
    net = ScorerNet(data.windows[0].size, (16,))
    hist = fit(net, data, epochs=4, seed=0)
    assert hist[-1]["loss"] < hist[0]["loss"]
    scorer = net.export(4, (*DENSE_CHANNELS, *GUIDE_CHANNELS))
    path = scorer.save(tmp_path / "m.npz", {"name": "test"})
    loaded = MLPScorer.load(path)
    assert loaded.channels[-3:] == GUIDE_CHANNELS
    inst = _small()[1]
    env = parallel_env(inst.grid, None, num_agents=8, max_cycles=30, observations=False)
    env.reset(seed=0, options={"instance": inst})
    for rule in ("none", "yield"):
        pol = GuideImitationPolicy(loaded, rule=rule, seed=0)
        pol.reset(env, seed=0)
        acts = pol.act(env, {a: None for a in env.agents})
        assert set(acts) == set(env.agents) and all(0 <= v <= 4 for v in acts.values())
    # DAgger: the student drives, the teacher labels
    more = record(8, 1, seed=0, instances=_small()[:1], learner=loaded)
    assert more.meta["driver"] == "student (DAgger)" and len(more) > 0
    # a dense-only model is refused by the student
    with pytest.raises(MapfEnvError, match="guide_self"):
        GuideImitationPolicy(load_learned().scorer)


def test_spec_of_a_guide_imitation_model(tmp_path):
    from mapf_env.policies import make_policy

    net = ScorerNet(11 * 81, (8,))
    path = net.export(4, (*DENSE_CHANNELS, *GUIDE_CHANNELS)).save(tmp_path / "g.npz")
    pol = make_policy(f"learned:shield=none:model={path}:rule=yield", seed=0)
    assert isinstance(pol, GuideImitationPolicy) and pol.rule == "yield"
    # with the shield it is the guided shield ranking by the model (tests/test_learned_guide.py)
    from mapf_env.policies.learned_guide import GuideModelShield

    assert isinstance(make_policy(f"learned:model={path}"), GuideModelShield)
    with pytest.raises(MapfEnvError, match="jitter"):
        make_policy(f"learned:shield=none:model={path}:jitter=0.1")


def _episode_moves(pol, inst, *, walls_checked: bool) -> list[dict]:
    """Every step's moves of ``pol`` in a 30-step episode of ``inst`` (seed 3); with
    ``walls_checked`` no move may leave the free cells."""
    env = parallel_env(inst.grid, None, num_agents=8, max_cycles=30, observations=False)
    env.reset(seed=3, options={"instance": inst})
    pol.reset(env, seed=3)
    moves = []
    while env.agents:
        acts = pol.act(env, {a: None for a in env.agents})
        if walls_checked:
            cells = env.unwrapped.positions
            for a, m in acts.items():
                assert inst.grid.neighbors[cells[env.unwrapped.agent_index(a)], m] >= 0
        moves.append(acts)
        env.step(acts)
    return moves


def test_sampled_student_is_seeded_and_never_walks_into_walls(tmp_path):
    """``deterministic=False`` (the session-6 setting): the same seed gives the same episode,
    the moves differ from the argmax somewhere, and no move leaves the free cells."""
    from mapf_env.policies import make_policy

    torch.manual_seed(0)
    net = ScorerNet(11 * 81, (8,))
    path = net.export(4, (*DENSE_CHANNELS, *GUIDE_CHANNELS)).save(tmp_path / "g.npz")
    inst = _small()[1]
    runs = []
    for spec in ("deterministic=false", "deterministic=false", "deterministic=true"):
        pol = make_policy(f"learned:shield=none:model={path}:rule=yield:{spec}", seed=3)
        assert pol.deterministic == (spec == "deterministic=true")
        runs.append(_episode_moves(pol, inst, walls_checked=True))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    # sample_after=K: only agents K steps without a new least distance sample; with K past
    # the episode's length nobody does, so the moves are the argmax's
    pol = GuideImitationPolicy(MLPScorer.load(path), rule="yield", deterministic=False,
                               sample_after=1000, seed=3)
    assert _episode_moves(pol, inst, walls_checked=False) == runs[2]


def test_validation_seeds_outside_1000_1127_are_refused(capsys):
    from mapf_env.rl.guide_imitation import main

    with pytest.raises(SystemExit):
        main(["--out", "x.npz", "--validate-seeds", "0-127", "--dataset", "missing.npz",
              "--agents", "8", "--episodes", "0"])
    assert "1000-1127" in capsys.readouterr().err
