"""Rolling guide paths (``guide_budget = K``; mapf_env.planners.rolling_scatter and
mapf_env.policies.guide.RollingGuidePaths): shortest paths at once, at most K searches a step,
Scatter's passes over the following steps, the ring table holding only the future, and the
policies' moves with the setup done at reset equal to the moves without it."""

from __future__ import annotations

import numpy as np
import pytest
from test_guide import _ring_swap, _run, _walk
from test_shield import FixedScores

from mapf_env.core.grid import GridMap
from mapf_env.envs import parallel_env
from mapf_env.errors import MapfEnvError
from mapf_env.planners.rolling_scatter import RollingScatter
from mapf_env.policies import make_policy
from mapf_env.policies.guide import (
    GuidePaths,
    GuidePIBTPolicy,
    RollingGuidePaths,
    make_guide_paths,
)
from mapf_env.policies.shield import ShieldedPolicy


def _open(n: int = 6) -> GridMap:
    return GridMap.from_passable(np.ones((n, n), dtype=bool))


def _four_crossing():
    """``(grid, goals, cells, dist, rows)``: four agents crossing a 6x6 open map corner to
    corner."""
    grid = _open()
    goals = np.array([5, 30, 35, 0])
    cells = np.array([30, 5, 0, 35])
    return grid, goals, cells, grid.distance_matrix(goals), np.arange(4)


def test_first_update_gives_shortest_paths_then_spends_the_budget():
    grid, goals, cells, dist, rows = _four_crossing()
    guide = RollingGuidePaths(4, grid.num_cells, budget=1, seed=0)
    assert guide.update(grid.neighbors, dist, rows, cells, goals) == 4
    assert guide.searches == 0 and guide.rolling is not None and guide.rolling.passes == 1
    for i in range(4):   # the first step: shortest paths only
        assert len(_walk(guide, grid.neighbors, i, int(cells[i]))) == dist[i, cells[i]] + 1
    guide.update(grid.neighbors, dist, rows, cells, goals)
    assert guide.searches == 1
    for i in range(4):
        path = _walk(guide, grid.neighbors, i, int(cells[i]))
        assert path[0] == cells[i] and path[-1] == goals[i] and len(set(path)) == len(path)
        assert len(path) - 1 <= dist[i, cells[i]] + guide.margin
    searched = int(guide.rolling._queue[0])   # the first of the pass's order
    for i in set(range(4)) - {searched}:      # not searched yet: still the shortest path
        assert len(_walk(guide, grid.neighbors, i, int(cells[i]))) == dist[i, cells[i]] + 1
    for step in range(2, 12):   # one search a step, never more
        guide.update(grid.neighbors, dist, rows, cells, goals)
        assert guide.searches <= step
    # the passes stopped (pass 1 found collision-free paths: Scatter's rule) after 4 searches
    assert guide.rolling.totals[0] == 0 and guide.rolling.passes == 1
    assert guide.searches == 4 and guide.rolling._queue.size == 0


def test_the_ring_table_holds_only_the_future():
    grid = _open()
    goals = np.array([5, 30, 35])
    cells = np.array([30, 5, 0])
    dist = grid.distance_matrix(goals)
    planner = RollingScatter(grid.neighbors, 3, 16, rng=np.random.default_rng(1))
    rows = np.arange(3)
    planner.advance(0)
    planner.start(rows, rows, cells, goals, dist)
    planner.refine(2, rows, rows, cells, goals, dist)
    for clock in (1, 3, 6, 9, 30):
        planner.advance(clock)
        held = 0
        for i in range(3):
            n = int(planner.lengths[i])
            future = [t for t in range(n) if planner.t0[i] + t >= clock]
            assert int(planner.retired[i]) == n - len(future)
            held += len(future)
        assert int(planner.count.sum()) == held
        planner.refine(1, rows, rows, cells, goals, dist)


def test_rolling_guide_on_the_ring_goes_round():
    """Step 0: both agents step onto the top row head-on (shortest paths, no search); the
    search at step 1 sends one of them back and the long way round (it sees the other's path):
    12 moves and 6, where Scatter's paths at the start take 10 and 6 (test_guide)."""
    inst = _ring_swap()
    trail, soc = _run(GuidePIBTPolicy(seed=0, guide_budget=1), inst)
    assert soc == 18 and len(trail) == 13
    walked = [int(t[0]) for t in trail]
    assert walked[:3] == [int(inst.starts[0]), int(inst.starts[0]) + 1, int(inst.starts[0])]


def test_budget_moves_are_deterministic_and_conflict_free(data_dir):
    env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                       num_agents=60, max_cycles=60, observations=False)
    runs = []
    for _ in range(2):
        pol = ShieldedPolicy(FixedScores(3, ties=True), guide=True, guide_budget=5,
                             guide_release=16)
        env.reset(seed=2)
        pol.reset(env, seed=2)
        moves = []
        while env.agents:
            before = pol.guide_paths.searches if pol.guide_paths is not None else 0
            act = pol.act(env, {a: None for a in env.agents})
            assert pol.guide_paths.searches - before <= 5
            _, _, _, _, infos = env.step(act)
            assert not any(infos[a]["collisions"] for a in infos)
            moves.append(act)
        runs.append(moves)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("spec", ["pibt", "pibt:guide=true", "learned"])
def test_setup_at_reset_does_not_change_the_moves(spec, data_dir):
    """reset fills the distance rows (prepare); a policy reset before the env (nothing to
    prepare, the first step does it all) makes the same moves."""
    envs = [parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                         num_agents=40, max_cycles=30, observations=False) for _ in range(2)]
    early, late = make_policy(spec, seed=1), make_policy(spec, seed=1)
    early.reset(envs[0], seed=1)   # before the env's first reset
    envs[0].reset(seed=4)
    envs[1].reset(seed=4)
    late.reset(envs[1], seed=1)
    while envs[0].agents:
        a = early.act(envs[0], {x: None for x in envs[0].agents})
        b = late.act(envs[1], {x: None for x in envs[1].agents})
        assert a == b
        envs[0].step(a)
        envs[1].step(b)


def test_guide_budget_is_checked():
    assert type(make_guide_paths(2, 4)) is GuidePaths
    assert isinstance(make_guide_paths(2, 4, budget=3), RollingGuidePaths)
    for bad in (-1, True):
        with pytest.raises(MapfEnvError):
            make_guide_paths(2, 4, budget=bad)
    with pytest.raises(MapfEnvError):
        GuidePIBTPolicy(guide_budget=-2)
    with pytest.raises(MapfEnvError):
        ShieldedPolicy(FixedScores(0, ties=True), guide=True, guide_budget=-1)


def test_one_budget_per_step_however_many_updates():
    """A scorer may update the guide before the policy in the same step (GuideModelScores):
    after begin_step the calls of one step share one budget."""
    grid, goals, cells, dist, rows = _four_crossing()
    guide = RollingGuidePaths(4, grid.num_cells, budget=1, seed=0)
    for step in range(3):
        guide.begin_step()
        for _ in range(3):
            guide.update(grid.neighbors, dist, rows, cells, goals)
        assert guide.searches == step and guide.clock == step   # none at the first step


@pytest.mark.parametrize("budget", [0, 4])
def test_lifelong_goals_are_replanned_within_the_budget(budget, data_dir):
    """Lifelong: new goals get shortest paths at once and one search each later; every move
    is executed (PIBT), agents keep reaching goals."""
    env = parallel_env("warehouse-10-20-10-2-1", None, num_agents=30, max_cycles=120,
                       observations=False, task_mode="lifelong", goals="random")
    pol = GuidePIBTPolicy(seed=0, guide_budget=budget, release_after=16)
    env.reset(seed=1)
    pol.reset(env, seed=1)
    reached = 0
    while env.agents:
        goals = env.unwrapped.goals.copy()
        before = getattr(pol.guide, "searches", 0)
        _, _, _, _, infos = env.step(pol.act(env, {a: None for a in env.agents}))
        assert getattr(pol.guide, "searches", 0) - before <= budget
        assert not any(infos[a]["collisions"] for a in infos)
        reached += int((env.unwrapped.goals != goals).sum())
    assert reached > 30


def test_guide_budget_specs():
    assert make_policy("pibt:guide=true:guide_budget=8").guide_budget == 8
    assert make_policy("pibt:guide=true").guide_budget == 0
    assert make_policy("learned:guide_budget=8").guide_budget == 8
    assert make_policy("learned").guide_budget == 0
    for bad in ("pibt:guide_budget=8", "pibt:guide=true:shield=none:guide_budget=8",
                "learned:shield=none:guide_budget=4", "learned:guide_budget=-1"):
        with pytest.raises(MapfEnvError):
            make_policy(bad)


def test_an_unreachable_goal_gets_no_path_and_no_huge_table():
    """A goal walled off from the agent (the shield allows it): the ring stays sized by the
    reachable agents, the cut-off agent has no guide move, the others are planned."""
    passable = np.ones((3, 5), dtype=bool)
    passable[:, 2] = False   # two halves
    grid = GridMap.from_passable(passable)
    goals = np.array([4, 10])   # agent 0 starts left, its goal is right
    cells = np.array([0, 11])
    dist = grid.distance_matrix(goals)
    guide = RollingGuidePaths(2, grid.num_cells, budget=2, seed=0)
    rows = np.arange(2)
    for _ in range(3):
        guide.update(grid.neighbors, dist, rows, cells, goals)
    assert guide.rolling is not None and guide.rolling.horizon == 1 + 2 * guide.margin + 2
    assert guide.moves(grid.neighbors, rows[:1], cells[:1])[0] == -1
    assert _walk(guide, grid.neighbors, 1, 11) == [11, 10]


def test_guide_cells_stops_starting_searches_once_the_step_expanded_enough():
    """guide_cells = C: no search starts in a step once it expanded C cells per agent; a
    running search is not cut, so with C = 1 every step runs exactly one search."""
    grid, goals, cells, dist, rows = _four_crossing()
    guide = RollingGuidePaths(4, grid.num_cells, cells=1, seed=0)
    guide.update(grid.neighbors, dist, rows, cells, goals)   # the first step: no search
    assert guide.searches == 0
    for step in range(1, 4):
        guide.update(grid.neighbors, dist, rows, cells, goals)
        assert guide.searches == step
    assert guide.rolling.expanded > 4 * 3   # each search passed the step's budget of 4
    wide = RollingGuidePaths(4, grid.num_cells, cells=10_000, seed=0)
    wide.update(grid.neighbors, dist, rows, cells, goals)
    wide.update(grid.neighbors, dist, rows, cells, goals)
    assert wide.searches == 4   # the whole pass in one step
    assert make_policy("pibt:guide=true:guide_cells=50").guide_cells == 50
    assert make_policy("learned:guide_cells=50").guide_cells == 50
    with pytest.raises(MapfEnvError):
        make_policy("learned:guide_cells=-1")


def test_guide_model_shield_with_a_cell_budget(data_dir):
    """A guide-imitation model in the shield (its scorer updates the guide before the shield
    in every step): one budget per step, every move executed."""
    from test_learned_guide import _guide_model

    from mapf_env.policies.learned_guide import GuideModelShield

    env = parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                       num_agents=40, max_cycles=40, observations=False)
    pol = GuideModelShield(_guide_model(2, radius=4), guide_cells=20, guide_release=16)
    env.reset(seed=0)
    pol.reset(env, seed=0)
    assert isinstance(pol.guide_paths, RollingGuidePaths)
    steps = 0
    while env.agents:
        before = pol.guide_paths.rolling.expanded
        act = pol.act(env, {a: None for a in env.agents})
        spent = pol.guide_paths.rolling.expanded - before
        assert spent <= 20 * 40 + env.unwrapped.grid.num_cells   # + one search at most
        _, _, _, _, infos = env.step(act)
        assert not any(infos[a]["collisions"] for a in infos)
        steps += 1
    assert pol.guide_paths.clock == steps - 1 and pol.guide_paths.searches > 0
