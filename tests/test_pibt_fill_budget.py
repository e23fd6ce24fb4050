"""PIBTPolicy's row budget: at most k distance rows filled per step; agents waiting for theirs
rank moves by the Manhattan distance."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env.core.distance import GoalRows
from mapf_env.errors import MapfEnvError
from mapf_env.evaluation import run_episode
from mapf_env.policies import make_policy
from mapf_env.policies.pibt import AUTO_FILL_CELLS, PIBTPolicy


def _env(steps=40):
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    return mapf_env.parallel_env(grid, None, num_agents=12, goals="warehouse",
                                 task_mode="lifelong", max_cycles=steps)


def _count_fills(monkeypatch) -> list[int]:
    fills: list[int] = []
    real = GoalRows.update

    def counting(self, agents, goals, max_fills=None):
        out = real(self, agents, goals, max_fills)
        fills.append(self.filled)
        return out

    monkeypatch.setattr(GoalRows, "update", counting)
    return fills


def test_budget_bounds_the_fills_per_step(monkeypatch):
    fills = _count_fills(monkeypatch)
    policy = make_policy("pibt:fill_budget=3")
    assert isinstance(policy, PIBTPolicy) and policy.fill_budget == 3
    rec = run_episode(_env(), policy, seed=4)
    assert max(fills) == 3 and fills[0] == 3
    assert sum(s.collisions for s in rec.steps) == 0 and sum(rec.goals_reached) > 0
    dist = policy._dist
    assert dist is not None and (dist.table[dist.zero_row] == 0).all()


def test_auto_and_large_budgets_are_plain_pibt(monkeypatch):
    env = _env()
    fills = _count_fills(monkeypatch)
    plain = run_episode(env, make_policy("pibt:fill_budget=all"), seed=2)
    assert max(fills) <= 12 and sum(fills) < len(fills) + 12   # shared and cached rows
    for spec in ("pibt", "pibt:fill_budget=auto", "pibt:fill_budget=12"):
        other = run_episode(env, make_policy(spec), seed=2)
        assert plain.goals_reached == other.goals_reached
        assert [s.agents_at_goal for s in plain.steps] == [s.agents_at_goal for s in other.steps]
    policy = PIBTPolicy()
    run_episode(_env(2), policy, seed=0)
    assert policy._max_fills == AUTO_FILL_CELLS // policy._grid.num_cells


def test_waiting_agent_follows_manhattan_distance():
    grid = mapf_env.maps.empty(9, 9)
    env = mapf_env.parallel_env(grid, None, starts=[(0, 0), (8, 8)],
                                goals=[[(0, 8)], [(4, 8)]], max_cycles=3, observations=False)
    for seed in range(8):   # not the random tie-break: every seed goes straight
        policy = PIBTPolicy(fill_budget=1, seed=seed)
        obs, _ = env.reset(seed=0)
        policy.reset(env, seed=0)
        actions = policy.act(env, obs)
        assert policy._dist is not None and policy._dist.agent_row.tolist()[1] == -1  # no row
        assert actions[env.agents[1]] == 1 and actions[env.agents[0]] == 4   # up / right


def test_budget_checked():
    for bad in (0, -1, True, "some", 1.5):
        with pytest.raises(MapfEnvError):
            PIBTPolicy(fill_budget=bad)
    assert PIBTPolicy(fill_budget="all").fill_budget is None
    assert PIBTPolicy(fill_budget=None).fill_budget is None
    with pytest.raises(MapfEnvError):
        make_policy("pibt:radius=3")
    assert np.isclose(run_episode(_env(10), make_policy("pibt:fill_budget=1"), seed=0).num_steps, 10)
