"""The learned model inside LaCAM: the hook's None is today's LaCAM; learned-guided plans are
valid and the env executes them without a cancelled move."""

from __future__ import annotations

import numpy as np
import pytest
from planner_instances import random_instance, warehouse

from mapf_env.envs import parallel_env
from mapf_env.errors import MapfEnvError
from mapf_env.evaluation import run_episode
from mapf_env.planners import validate_solution
from mapf_env.planners.lacam import LaCAM
from mapf_env.planners.pibt import greedy_preferences
from mapf_env.policies import make_policy
from mapf_env.policies.learned import MLPScorer, bundled_dense_path
from mapf_env.policies.learned_lacam import LearnedPreferences


@pytest.fixture(scope="module")
def scorer() -> MLPScorer:
    return MLPScorer.load(bundled_dense_path())


def _same(a, b) -> None:
    assert a.status == b.status
    assert a.stats.sum_of_costs == b.stats.sum_of_costs
    assert a.stats.extra.get("first_sum_of_costs") == b.stats.extra.get("first_sum_of_costs")
    assert len(a.paths) == len(b.paths)
    for p, q in zip(a.paths, b.paths, strict=True):
        np.testing.assert_array_equal(p, q)


def test_hook_none_is_todays_lacam(data_dir):
    inst = warehouse(1, 60)
    for polish in (0, 40):
        _same(LaCAM(polish=polish).solve(inst, seed=3),
              LaCAM(polish=polish, preferences=None).solve(inst, seed=3))
    for seed in range(8):
        small = random_instance(seed)
        _same(LaCAM().solve(small, seed=seed), LaCAM(preferences=None).solve(small, seed=seed))


def test_preferences_rank_moves_and_forbid_walls(data_dir, scorer):
    inst = warehouse(2, 50)
    prefs = LearnedPreferences(scorer, heuristic_weight=3.0)
    out = prefs(inst.grid, inst.starts, inst.goals)
    assert out.shape == (50, 5)
    walls = inst.grid.neighbors[inst.starts] < 0
    assert np.isneginf(out[walls]).all()
    assert np.isfinite(out[~walls]).all() and (out[~walls] <= 0).all()  # guide paths stay first
    # a configuration LaCAM comes back to: its own ranking, distance plus noise in [0, 1)
    again = prefs(inst.grid, inst.starts, inst.goals)
    assert prefs.calls == 1 and prefs.hits == 1
    dist = greedy_preferences(inst.grid.neighbors, inst.starts, inst.grid.distance_matrix(
        inst.goals))
    noise = dist[~walls] - again[~walls]
    assert ((noise >= 0) & (noise < 1)).all() and np.isneginf(again[walls]).all()
    model = LearnedPreferences(scorer, revisit="model")
    first = model(inst.grid, inst.starts, inst.goals)
    assert model(inst.grid, inst.starts, inst.goals) is first  # cached per configuration
    np.testing.assert_array_equal(first, out)
    # w = 0: the model's own log-probabilities (each row sums to 1 in probability)
    raw = LearnedPreferences(scorer, heuristic_weight=0.0)(inst.grid, inst.starts, inst.goals)
    np.testing.assert_allclose(np.exp(raw).sum(axis=1), 1.0, rtol=1e-6)


def test_learned_lacam_plans_are_valid(data_dir, scorer):
    for seed in range(6):
        small = random_instance(seed)
        prefs = LearnedPreferences(scorer)
        result = LaCAM(preferences=prefs).solve(small, seed=seed)
        if result.status == "infeasible":
            continue
        assert result.solved
        assert validate_solution(small, result.paths) == []
    inst = warehouse(3, 60)
    prefs = LearnedPreferences(scorer)
    for scatter in (True, False):
        result = LaCAM(preferences=prefs, scatter=scatter, polish=0).solve(inst, seed=0)
        assert result.solved and validate_solution(inst, result.paths) == []
    assert prefs.calls > 0  # the model ranked the moves


def test_learned_lacam_policy_episode(data_dir):
    env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1", num_agents=40,
                       max_cycles=256, observations=False)
    policy = make_policy("learned:shield=lacam:polish=0", seed=0)
    assert policy.name == "learned:shield=lacam:polish=0"
    rec = run_episode(env, policy, seed=0)
    assert rec.success
    assert sum(s.collisions for s in rec.steps) == 0
    assert sum(s.invalid_actions for s in rec.steps) == 0
    assert rec.planner_calls == 1  # planned at the first step and followed
    assert rec.sum_of_costs >= rec.lower_bound_soc


def test_lacam_only_options_need_shield_lacam():
    with pytest.raises(MapfEnvError):
        make_policy("learned:polish=0")
    with pytest.raises(MapfEnvError):
        make_policy("learned:shield=lacam:bogus=1")
    with pytest.raises(MapfEnvError):
        make_policy("learned:shield=lacam:revisit=sometimes")
