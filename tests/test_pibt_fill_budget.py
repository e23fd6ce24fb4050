"""PIBTPolicy's row budget: at most k distance rows refilled per step, the rest wait (zero row)."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env.core.distance import DistanceRows
from mapf_env.errors import MapfEnvError
from mapf_env.evaluation import run_episode
from mapf_env.policies import make_policy
from mapf_env.policies.pibt import PIBTPolicy


def _env(steps=40):
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    return mapf_env.parallel_env(grid, None, num_agents=12, goals="warehouse",
                                 task_mode="lifelong", max_cycles=steps)


def test_budget_bounds_the_fills_per_step(monkeypatch):
    fills: list[int] = []
    real = DistanceRows.assign

    def counting(self, sources, rows=None):
        changed = real(self, sources, rows)
        fills.append(int(changed.size))
        return changed

    monkeypatch.setattr(DistanceRows, "assign", counting)
    policy = make_policy("pibt:fill_budget=3")
    assert isinstance(policy, PIBTPolicy) and policy.fill_budget == 3
    rec = run_episode(_env(), policy, seed=4)
    assert max(fills) <= 3 and fills[:4] == [3, 3, 3, 3]   # 12 first rows over 4 steps
    assert sum(s.collisions for s in rec.steps) == 0 and sum(rec.goals_reached) > 0
    dist = policy._dist
    assert dist is not None and (dist.table[dist.num_rows - 1] == 0).all()   # the zero row


def test_large_budget_is_plain_pibt():
    env = _env()
    plain = run_episode(env, make_policy("pibt"), seed=2)
    budget = run_episode(env, make_policy("pibt:fill_budget=12"), seed=2)
    assert plain.goals_reached == budget.goals_reached
    assert [s.agents_at_goal for s in plain.steps] == [s.agents_at_goal for s in budget.steps]


def test_budget_checked():
    with pytest.raises(MapfEnvError):
        PIBTPolicy(fill_budget=0)
    with pytest.raises(MapfEnvError):
        make_policy("pibt:radius=3")
    assert np.isclose(run_episode(_env(10), make_policy("pibt:fill_budget=1"), seed=0).num_steps, 10)
