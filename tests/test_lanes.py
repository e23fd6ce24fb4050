"""Lane costs for PIBT (mapf_env.policies.lanes): corridor directions, cost-to-go, the policy."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env.core.grid import GridMap
from mapf_env.errors import MapfEnvError
from mapf_env.evaluation import run_episode
from mapf_env.policies import make_policy
from mapf_env.policies.lanes import LanePIBTPolicy, lane_costs, lane_distances

# rows 0 and 2 and columns 0 and 3 are through corridors; (1,1), (1,2) are walls
GRID = GridMap.from_ascii("....\n.@@.\n....", name="ring")


def test_corridor_directions_alternate():
    cost = lane_costs(GRID, 2)
    cid = GRID.cell_id
    assert cost[cid(0, 1)].tolist() == [1, 1, 1, 3, 1]   # row 0 eastbound: west costs 3
    assert cost[cid(2, 1)].tolist() == [1, 1, 1, 1, 3]   # row 2 westbound: east costs 3
    assert cost[cid(1, 0)].tolist() == [1, 3, 1, 1, 1]   # column 0 southbound: north costs 3
    assert cost[cid(1, 3)].tolist() == [1, 1, 3, 1, 1]   # column 3 northbound: south costs 3
    assert cost[cid(0, 0)].tolist() == [1, 3, 1, 3, 1]   # a crossing takes both penalties
    assert (lane_costs(GRID, 0) == 1).all()


def test_cost_to_go_golden_and_bfs_without_penalty():
    cost = lane_costs(GRID, 2)
    goal = GRID.cell_id(0, 0)
    d = lane_distances(GRID, cost, [goal])[0]
    # (0,1) -> (0,0) is a west move in an eastbound row (cost 3), cheaper than round the ring
    assert d[GRID.cell_id(0, 1)] == 3
    assert d[GRID.cell_id(1, 0)] == 3   # north in a southbound column
    flat = lane_distances(GRID, lane_costs(GRID, 0), [goal])[0]
    free = GRID.neighbors[:, 0] >= 0
    assert (flat[free] == GRID.distances(goal)[free]).all()


def test_warehouse_bfs_equivalence_with_zero_penalty():
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    goals = grid.free_cells()[:5]
    got = lane_distances(grid, lane_costs(grid, 0), goals)
    for k, g in enumerate(goals.tolist()):
        want = grid.distances(g)
        free = grid.neighbors[:, 0] >= 0
        assert (got[k][free] == want[free]).all()


def _env(steps=60):
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    return mapf_env.parallel_env(grid, None, num_agents=16, goals="warehouse",
                                 task_mode="lifelong", max_cycles=steps)


def test_zero_penalty_is_plain_pibt():
    env = _env()
    plain = run_episode(env, make_policy("pibt"), seed=3)
    lanes = run_episode(env, make_policy("pibt:lanes=0"), seed=3)
    assert plain.goals_reached == lanes.goals_reached
    assert [s.agents_at_goal for s in plain.steps] == [s.agents_at_goal for s in lanes.steps]


def test_lanes_policy_runs_without_collisions():
    policy = make_policy("pibt:lanes=2")
    assert isinstance(policy, LanePIBTPolicy) and policy.penalty == 2
    rec = run_episode(_env(), policy, seed=1)
    assert sum(s.collisions for s in rec.steps) == 0 and sum(rec.goals_reached) > 0


def test_options_checked():
    with pytest.raises(MapfEnvError):
        make_policy("pibt:lanes=2:fill_budget=10")
    with pytest.raises(MapfEnvError):
        LanePIBTPolicy(penalty=-1)
    with pytest.raises(MapfEnvError):
        lane_costs(GRID, -1)
    assert np.issubdtype(lane_costs(GRID, 1).dtype, np.integer)


def test_lane_rows_shared_by_goal_equal_lane_distances():
    env = _env(30)
    policy = make_policy("pibt:lanes=2")
    run_episode(env, policy, seed=5)
    rows = policy._lane_rows
    assert rows is not None and rows.refs.sum() == rows.agent_row.size
    goals = rows.sources[rows.agent_row]
    want = lane_distances(policy._grid, lane_costs(policy._grid, 2), goals)
    assert np.array_equal(rows.table[rows.agent_row], want)
    held = rows.sources[rows.sources >= 0]
    assert np.unique(held).size == held.size           # one row per goal
