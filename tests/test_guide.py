"""Guide paths for the one-step policies (mapf_env.policies.guide): what the guide move is, how
it ranks, when paths are replanned, and the ``guide`` options of ``pibt`` and ``learned``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from test_shield import FixedScores

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import parallel_env
from mapf_env.errors import MapfEnvError
from mapf_env.policies import make_policy
from mapf_env.policies.guide import GuidePaths, GuidePIBTPolicy, apply_guide
from mapf_env.policies.shield import GreedyScores, ShieldedPolicy

# A ring: the top row is the short way between the two top corners (6 moves), the bottom row
# the long way round (10 moves).
RING = np.array([[1, 1, 1, 1, 1, 1, 1],
                 [1, 0, 0, 0, 0, 0, 1],
                 [1, 1, 1, 1, 1, 1, 1]], dtype=bool)


def _ring_swap() -> Instance:
    """Two agents swap the top corners: both shortest paths are the top row, head-on."""
    grid = GridMap.from_passable(RING)
    return Instance(grid, grid.cell_ids(np.array([[0, 0], [0, 6]])),
                    grid.cell_ids(np.array([[0, 6], [0, 0]])))


def _run(policy, inst: Instance, max_cycles: int = 40) -> tuple[list[np.ndarray], int | None]:
    """The positions at every step and the SOC (None: not every agent on its goal at the end)."""
    env = parallel_env(inst.grid, None, num_agents=inst.num_agents, max_cycles=max_cycles,
                       observations=False)
    env.reset(seed=0, options={"instance": inst})
    policy.reset(env, seed=0)
    trail = [env.unwrapped.positions.copy()]
    while env.agents:
        env.step(policy.act(env, {a: None for a in env.agents}))
        trail.append(env.unwrapped.positions.copy())
    if not env.unwrapped.at_goal.all():
        return trail, None
    soc = 0
    for i in range(inst.num_agents):   # last arrival step of each agent
        arrived = [t for t, p in enumerate(trail) if p[i] != inst.goals[i]]
        soc += (arrived[-1] + 1) if arrived else 0
    return trail, soc


def _walk(guide: GuidePaths, neighbors, row: int, cell: int) -> list[int]:
    path = [cell]
    while True:
        nxt = int(guide.next_cells(np.array([row]), np.array([path[-1]]))[0])
        if nxt < 0:
            return path
        assert neighbors[path[-1]].tolist().count(nxt) >= 1
        path.append(nxt)


def test_guide_paths_split_a_head_on_meeting_on_the_ring():
    """Scatter sends one agent the long way round (no collision in lockstep): guide paths of
    7 and 11 cells, and pibt:guide=true follows them exactly, SOC 6 + 10, no wait."""
    inst = _ring_swap()
    grid = inst.grid
    dist = grid.distance_matrix(inst.goals)
    guide = GuidePaths(2, grid.num_cells, seed=0)
    assert guide.update(grid.neighbors, dist, np.arange(2), inst.starts, inst.goals) == 2
    paths = [_walk(guide, grid.neighbors, i, int(inst.starts[i])) for i in range(2)]
    assert sorted(len(p) for p in paths) == [7, 11]
    for i, p in enumerate(paths):
        assert p[0] == inst.starts[i] and p[-1] == inst.goals[i] and len(set(p)) == len(p)
    trail, soc = _run(GuidePIBTPolicy(seed=0), inst)
    assert soc == 16 and len(trail) == 11
    for i, p in enumerate(paths):
        walked = [int(t[i]) for t in trail]
        assert walked[:len(p)] == p and set(walked[len(p):]) <= {p[-1]}
    # without guide paths PIBT meets head-on, and here it livelocks (40 steps, not solved)
    assert _run(make_policy("pibt", seed=0), inst)[1] is None


def test_guide_first_overrides_any_scores_on_the_path():
    """With guide_weight = inf, an agent on its guide path takes its guide move whatever the
    model scores say (here: random ones), so the ring episode is the guide paths again."""
    inst = _ring_swap()
    _, soc = _run(ShieldedPolicy(FixedScores(1, ties=False), guide=True), inst)
    assert soc == 16


def test_apply_guide_ranks_the_guide_move():
    scores = np.array([[0.0, -1.0, -np.inf, 2.0, 1.0], [0.0, -1.0, -2.0, -3.0, -4.0],
                       [0.5, 0.0, 0.0, 0.0, 0.0]])
    moves = np.array([1, -1, 4])
    top = scores.copy()
    apply_guide(top, moves)
    assert top[0].argmax() == 1 and np.argsort(-top[0])[1:].tolist() == [3, 4, 0, 2]
    np.testing.assert_array_equal(top[1], scores[1])
    assert top[2].argmax() == 4
    some = scores.copy()
    apply_guide(some, moves, weight=2.5)
    assert some[0, 1] == 1.5 and some[0].argmax() == 3   # raised, but not above a 2.0
    zero = scores.copy()
    apply_guide(zero, moves, weight=0.0)
    np.testing.assert_array_equal(zero, scores)


def test_a_changed_goal_replans_that_agent_only_from_its_cell():
    grid = GridMap.from_passable(np.ones((5, 5), dtype=bool))
    guide = GuidePaths(3, grid.num_cells, seed=0)
    goals = np.array([4, 20, 24])
    cells = np.array([0, 2, 12])
    assert guide.update(grid.neighbors, grid.distance_matrix(goals), np.arange(3), cells,
                        goals) == 3
    assert guide.update(grid.neighbors, grid.distance_matrix(goals), np.arange(3), cells,
                        goals) == 0
    before = [_walk(guide, grid.neighbors, i, int(cells[i])) for i in (0, 1)]
    goals2 = goals.copy()
    goals2[2] = 10
    cells2 = np.array([0, 2, 13])
    assert guide.update(grid.neighbors, grid.distance_matrix(goals2), np.arange(3), cells2,
                        goals2) == 1
    assert [_walk(guide, grid.neighbors, i, int(cells[i])) for i in (0, 1)] == before
    path = _walk(guide, grid.neighbors, 2, 13)
    assert path[-1] == 10 and len(path) == 1 + grid.distances(10)[13]   # alone: shortest
    # off its path an agent has no guide move
    assert guide.moves(grid.neighbors, np.array([2]), np.array([0]))[0] == -1


def test_release_drops_the_guide_move_until_the_goal_changes():
    grid = GridMap.from_passable(np.ones((1, 8), dtype=bool))
    guide = GuidePaths(1, grid.num_cells, seed=0, release_after=3)
    row, cell = np.array([0]), np.array([0])
    guide.update(grid.neighbors, grid.distance_matrix([7]), row, cell, np.array([7]))
    assert guide.moves(grid.neighbors, row, cell)[0] == 4   # right, along the row
    for d in (7, 7, 6, 6, 6, 6):   # a new minimum at the third step, then three without one
        assert guide.moves(grid.neighbors, row, cell)[0] == 4
        guide.observe(row, np.array([d]))
    assert guide.moves(grid.neighbors, row, cell)[0] == -1 and guide.released[0]
    guide.observe(row, np.array([0]))     # on the goal: counted afresh, but still released
    assert guide.released[0]
    guide.update(grid.neighbors, grid.distance_matrix([5]), row, np.array([7]), np.array([5]))
    assert not guide.released[0] and guide.moves(grid.neighbors, row, np.array([7]))[0] == 3


def test_greedy_shield_with_guide_equals_pibt_guide(data_dir):
    """The shield with greedy scores and guide paths is pibt:guide=true, step for step; with
    the guide off it stays PIBTPolicy (tests/test_shield.py)."""
    envs = [parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                         num_agents=60, max_cycles=40, observations=False) for _ in range(2)]
    shield = ShieldedPolicy(GreedyScores(), guide=True)
    pibt = GuidePIBTPolicy()
    for env, pol in zip(envs, (shield, pibt), strict=True):
        env.reset(seed=3)
        pol.reset(env, seed=3)
    while envs[0].agents:
        a = shield.act(envs[0], {x: None for x in envs[0].agents})
        b = pibt.act(envs[1], {x: None for x in envs[1].agents})
        assert a == b
        envs[0].step(a)
        envs[1].step(b)


def test_guide_specs():
    assert isinstance(make_policy("pibt:guide=true"), GuidePIBTPolicy)
    assert type(make_policy("pibt:guide=false")).__name__ == "PIBTPolicy"
    pol = make_policy("learned:guide=true:guide_weight=2")
    assert pol.guide and pol.guide_weight == 2.0
    assert make_policy("learned:guide=true").guide_weight == float("inf")
    assert make_policy("learned").guide and not make_policy("learned:guide=false").guide
    assert make_policy("learned:guide=true:guide_release=16").guide_release == 16
    assert make_policy("pibt:guide=true:guide_release=16").release_after == 16
    with pytest.raises(MapfEnvError):
        make_policy("pibt:guide_release=16")
    with pytest.raises(MapfEnvError):
        make_policy("pibt:guide=true:lanes=2")
    with pytest.raises(MapfEnvError):
        make_policy("learned:guide=maybe")


POGEMA_TEXT = (Path(os.environ.get("MAPF_ENV_POGEMA", Path(__file__).resolve().parents[1] / ".."
                                   / "shared" / "pogema-warehouse")) / "wfi_warehouse.pogema.txt")


@pytest.mark.skipif(not POGEMA_TEXT.exists(), reason="needs ../shared/pogema-warehouse")
def test_guide_planning_returns_where_scatters_pass_rule_does_not_stop():
    """On this instance Scatter's collision total goes negative after two passes, and its
    stop rule alone never fires (docs/rl.md); GuidePaths bounds the passes, so it returns and
    every agent has a guide path from its start."""
    from mapf_env.maps.pogema import experiment_layout, parse_pogema_map, pogema_instance

    pmap = parse_pogema_map(experiment_layout(POGEMA_TEXT.read_text()), name="wfi_warehouse")
    grid = pmap.grid
    starts, seqs = pogema_instance(pmap, 128, 1005, lifelong=False)
    inst = Instance(grid, grid.cell_ids(np.array(starts)),
                    grid.cell_ids(np.array([q[0] for q in seqs])))
    guide = GuidePaths(128, grid.num_cells, seed=5)
    rows = np.arange(128)
    assert guide.update(grid.neighbors, inst.goal_distances(), rows, inst.starts,
                        inst.goals) == 128
    nxt = guide.next_cells(rows, inst.starts)
    assert (nxt >= 0).all()
