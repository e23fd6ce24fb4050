"""SIPP through goal sequences (RHCR's low level): SIPP's result with one goal, the earliest
ordered visit of every goal against hard paths (checked by brute force), and RHCR plans through
upcoming goals that stay conflict-free within the window."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env import Instance, PlannerError
from mapf_env.maps.scenarios import generate_instance
from mapf_env.planners import make_planner, validate_solution
from mapf_env.planners.reservation import ROLE_HARD, ROLE_IGNORE, ROLE_SOFT, PathTable
from mapf_env.planners.rhcr import RHCR
from mapf_env.planners.sipp import SIPP
from mapf_env.planners.sipp_chain import ChainSIPP

GRID = mapf_env.maps.random_map(9, 9, 0.2, seed=4)


def _others(seed: int, n: int = 8):
    """A solved instance of ``n`` agents: their paths are the table's."""
    for draw in range(seed, seed + 1000, 50):   # the first draw that PP solves
        inst = generate_instance(GRID, n, seed=draw)
        result = make_planner("pp").solve(inst, time_limit=60.0, seed=draw)
        if result.status == "solved":
            break
    assert result.status == "solved"
    table = PathTable(GRID.num_cells, n + 1)
    for k, path in enumerate(result.paths):
        table.set_path(k, np.asarray(path, dtype=np.int32))
    return inst, [np.asarray(p) for p in result.paths], table


def _free_cells(avoid):
    return [c for c in np.flatnonzero(GRID.passable.reshape(-1)) if c not in set(avoid)]


def _brute_force(start, goals, hard, limit=80):
    """Earliest step at which an agent from ``start`` has visited ``goals`` in order and may
    stay on the last one, avoiding the ``hard`` paths (vertex and swap; they rest at their
    ends forever); None if not within ``limit``."""
    def at(path, t):
        return int(path[min(t, len(path) - 1)])

    holding = 0
    for path in hard:
        if int(path[-1]) == goals[-1]:
            return None
        visits = [t for t in range(len(path)) if int(path[t]) == goals[-1]]
        if visits:
            holding = max(holding, max(visits) + 1)
    nbrs = GRID.neighbors
    frontier = {(int(start), 0)}
    for t in range(limit):
        for cell, leg in frontier:
            if leg == len(goals) - 1 and cell == goals[-1] and t >= holding:
                return t
        nxt = set()
        for cell, leg in frontier:
            for a in range(5):
                y = int(nbrs[cell, a])
                if y < 0:
                    continue
                if any(at(p, t + 1) == y or (at(p, t) == y and at(p, t + 1) == cell)
                       for p in hard):
                    continue
                new_leg = leg + 1 if leg < len(goals) - 1 and y == goals[leg] else leg
                nxt.add((y, new_leg))
        frontier = nxt
    return None


def _visits_in_order(path, goals):
    if len(goals) == 1 and int(path[-1]) == goals[0]:
        return True   # one goal: the path ends there (a start on it needs no move)
    k = 0
    for cell in path[1:]:
        if k < len(goals) and int(cell) == goals[k]:
            k += 1
    return k == len(goals) and int(path[-1]) == goals[-1]


@pytest.mark.parametrize("seed", range(6))
def test_one_goal__same_as_sipp(seed):
    inst, paths, table = _others(seed)
    rng = np.random.default_rng(seed)
    free = _free_cells(inst.starts.tolist())
    start, goal = rng.choice(free, size=2, replace=False)
    one = Instance.trusted(GRID, np.append(inst.starts, start), np.append(inst.goals, goal))
    role = np.full(len(paths) + 1, ROLE_SOFT, dtype=np.int8)
    role[: len(paths) // 2] = ROLE_HARD
    role[-1] = ROLE_IGNORE
    me = len(paths)
    table.set_path(me, None)
    plain = SIPP(one).plan(me, table, role)
    seqs = [np.array([g], dtype=np.int32) for g in one.goals]
    chain = ChainSIPP(one, seqs).plan(me, table, role)
    assert chain.status == plain.status
    assert (chain.generated, chain.expanded, chain.conflicts) == (
        plain.generated, plain.expanded, plain.conflicts)
    if plain.path is not None:
        assert chain.path.tolist() == plain.path.tolist()


@pytest.mark.parametrize("seed", range(8))
def test_goal_sequence__earliest_ordered_visit_against_hard_paths(seed):
    inst, paths, table = _others(seed, n=6)
    rng = np.random.default_rng(100 + seed)
    free = _free_cells(inst.starts.tolist())
    cells = [int(c) for c in rng.choice(free, size=4, replace=False)]
    start, goals = cells[0], cells[1:]
    one = Instance.trusted(GRID, np.append(inst.starts, start), np.append(inst.goals, goals[0]))
    role = np.full(len(paths) + 1, ROLE_HARD, dtype=np.int8)
    role[-1] = ROLE_IGNORE
    seqs = [np.array([g], dtype=np.int32) for g in inst.goals] + [np.array(goals, np.int32)]
    result = ChainSIPP(one, seqs).plan(len(paths), table, role)
    expected = _brute_force(start, goals, paths)
    if expected is None:
        assert result.path is None
        return
    assert result.status == "found" and len(result.path) - 1 == expected
    assert _visits_in_order(result.path, goals)
    moves_ok = [int(b) in GRID.neighbors[int(a)].tolist()
                for a, b in zip(result.path[:-1], result.path[1:], strict=True)]
    assert all(moves_ok)
    assert table.colliding(result.path, role == ROLE_HARD).size == 0


def test_goal_sequence__empty_table_is_the_sum_of_legs():
    inst = generate_instance(GRID, 1, seed=0)
    free = _free_cells([int(inst.starts[0])])
    goals = [int(inst.goals[0])] + [c for c in free[:3] if c != int(inst.goals[0])][:2]
    chain = ChainSIPP(inst, [np.array(goals, dtype=np.int32)])
    table = PathTable(GRID.num_cells, 1)
    result = chain.plan(0, table, np.array([ROLE_IGNORE], dtype=np.int8))
    legs = [int(inst.starts[0])] + goals
    total = sum(int(GRID.distances(b)[a]) for a, b in zip(legs[:-1], legs[1:], strict=True))
    assert len(result.path) - 1 == total and _visits_in_order(result.path, goals)


def test_bad_sequences_refused():
    inst = generate_instance(GRID, 2, seed=1)
    g = inst.goals.astype(np.int32)
    with pytest.raises(PlannerError):
        ChainSIPP(inst, [g[:1]])                                   # one sequence for two agents
    with pytest.raises(PlannerError):
        ChainSIPP(inst, [g[1:], g[:1]])                            # not starting at the goal
    with pytest.raises(PlannerError):
        ChainSIPP(inst, [np.array([g[0], g[0]]), g[1:]])           # a repeated goal
    on_goal = Instance.trusted(GRID, inst.starts, inst.starts)   # standing on their goals
    with pytest.raises(PlannerError):
        ChainSIPP(on_goal, [np.array([inst.starts[0], g[0]], np.int32),
                            np.array([inst.starts[1]], np.int32)])


@pytest.mark.parametrize("window", [2, 4, 8])
def test_rhcr_through_sequences__conflict_free_within_the_window(window):
    grid = mapf_env.maps.random_map(12, 12, 0.2, seed=3)
    for seed in range(3):
        inst = generate_instance(grid, 20, seed=seed)
        rng = np.random.default_rng(seed)
        free = np.flatnonzero(grid.passable.reshape(-1))
        seqs = []
        for i in range(inst.num_agents):
            seq = [int(inst.goals[i])]
            for _ in range(int(rng.integers(0, 3))):
                cell = int(rng.choice(free))
                if cell != seq[-1]:
                    seq.append(cell)
            if int(inst.starts[i]) == seq[0]:
                seq = seq[:1]
            seqs.append(np.array(seq, dtype=np.int32))
        result = RHCR(window=window, period=1).solve_sequences(inst, seqs, time_limit=600.0)
        assert result.status == "solved"
        ends = Instance.trusted(grid, inst.starts, np.array([s[-1] for s in seqs]))
        assert validate_solution(ends, result.paths, window=window) == []
        for path, seq in zip(result.paths, seqs, strict=True):
            assert _visits_in_order(path, [int(c) for c in seq])


def test_rhcr_one_goal_sequences__same_plan_as_current_goals():
    grid = mapf_env.maps.random_map(12, 12, 0.2, seed=3)
    for seed in range(3):
        inst = generate_instance(grid, 20, seed=seed)
        planner = RHCR(window=5, period=5)
        plain = planner.solve(inst, time_limit=600.0)
        seqs = [np.array([g], dtype=np.int32) for g in inst.goals]
        chained = planner.solve_sequences(inst, seqs, time_limit=600.0)
        assert chained.status == plain.status
        assert [p.tolist() for p in chained.paths] == [p.tolist() for p in plain.paths]
        assert chained.stats.hl_expanded == plain.stats.hl_expanded
