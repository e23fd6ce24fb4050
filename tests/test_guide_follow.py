"""Unshielded guide-path followers (mapf_env.policies.guide_follow): the rules on hand-made
meetings, the follower on the ring, and the ``pibt:guide=true:shield=none`` spec."""

from __future__ import annotations

import numpy as np
import pytest
from test_guide import POGEMA_TEXT, _ring_swap, _run

from mapf_env.core.grid import GridMap
from mapf_env.envs import parallel_env
from mapf_env.errors import MapfEnvError
from mapf_env.policies import make_policy
from mapf_env.policies.guide_follow import (
    GuideFollowerPolicy,
    jitter_moves,
    local_rule,
    yield_rule,
)

# A corridor with one side pocket under its middle cell:
#   row 0: cells 0..4 (a one-cell corridor), row 1: only column 2 free (the pocket, cell 7)
POCKET = np.array([[0, 0, 0, 0, 0],
                   [1, 1, 0, 1, 1]], dtype=bool)
UP, DOWN, LEFT, RIGHT = 1, 2, 3, 4


def _grid(blocked: np.ndarray) -> GridMap:
    return GridMap.from_passable(~blocked)


def _prefs(n: int) -> np.ndarray:
    return np.zeros((n, 5))


@pytest.mark.parametrize("rule", [yield_rule, lambda *a: local_rule(*a, yield_moves=True)])
def test_head_on_the_lower_priority_steps_into_the_pocket(rule):
    grid = _grid(POCKET)
    cells = np.array([2, 3])                       # agent 0 on the pocket's cell, 1 east of it
    act = np.array([RIGHT, LEFT])                  # head-on
    out = rule(grid.neighbors, cells, _prefs(2), act, np.array([1.0, 2.0]))
    assert out.tolist() == [DOWN, LEFT]            # 0 (lower) steps aside, 1 goes on
    out = rule(grid.neighbors, cells, _prefs(2), act, np.array([2.0, 1.0]))
    assert out.tolist() == [RIGHT, RIGHT]          # 1 (lower) backs off east to cell 4


def test_yield_boxed_in_lower_makes_the_higher_step_aside():
    grid = _grid(POCKET)
    cells = np.array([2, 1, 0])                    # 1 is boxed in between 0 and 2
    act = np.array([LEFT, RIGHT, 0])               # 0 and 1 head-on, 2 waits (its goal)
    out = yield_rule(grid.neighbors, cells, _prefs(3), act, np.array([2.0, 1.0, 0.0]))
    assert out.tolist() == [DOWN, 0, 0]            # the higher one (0) takes the pocket


def test_vertex_keeps_the_higher_claimant_only():
    grid = _grid(np.zeros((1, 3), dtype=bool))
    cells = np.array([0, 2])
    act = np.array([RIGHT, LEFT])                  # both want cell 1
    for rule in (yield_rule, lambda *a: local_rule(*a, yield_moves=False)):
        assert rule(grid.neighbors, cells, _prefs(2), act, np.array([1.0, 3.0])).tolist() \
            == [0, LEFT]


def test_a_waiting_agent_steps_aside_for_a_higher_one():
    grid = _grid(POCKET)
    cells = np.array([1, 2])                       # 1 sits on the pocket's cell (its goal)
    act = np.array([RIGHT, 0])
    out = yield_rule(grid.neighbors, cells, _prefs(2), act, np.array([5.0, 0.0]))
    assert out.tolist() == [RIGHT, DOWN]           # 1 steps into the pocket (first free cell)
    prefs = _prefs(2)
    prefs[1, RIGHT] = 1.0                          # it prefers cell 3, also free
    assert yield_rule(grid.neighbors, cells, prefs, act, np.array([5.0, 0.0])).tolist() \
        == [RIGHT, RIGHT]


def test_jitter_moves_only_released_waiting_agents_to_free_cells():
    grid = _grid(np.zeros((1, 3), dtype=bool))
    cells = np.array([0, 1])
    act = np.array([0, 0])
    rng = np.random.default_rng(0)
    out = jitter_moves(grid.neighbors, cells, act, np.array([True, True]), 1.0, rng)
    assert out.tolist() == [0, RIGHT]              # 0 is boxed in; 1's only free cell is 2
    out = jitter_moves(grid.neighbors, cells, act, np.array([False, False]), 1.0, rng)
    assert out.tolist() == [0, 0]


@pytest.mark.parametrize("rule", ["none", "vertex", "local", "yield"])
def test_the_follower_walks_the_guide_paths_on_the_ring(rule):
    """On the ring the guide paths do not meet, so every rule follows them: SOC 6 + 10; with
    the model for agents off their paths too (both stay on theirs)."""
    assert _run(GuideFollowerPolicy(rule=rule, seed=0), _ring_swap())[1] == 16
    assert _run(make_policy(f"learned:shield=none:guide=true:rule={rule}", seed=0),
                _ring_swap())[1] == 16


@pytest.mark.skipif(not POGEMA_TEXT.exists(), reason="needs ../shared/pogema-warehouse")
def test_yield_solves_a_pogema_draw_the_pure_follower_deadlocks_on():
    """POGEMA validation draw 1003 (128 agents, experiment marking, 128 steps): the pure follower
    ends with agents stuck head-on; the yield rule solves it with fewer cancelled moves. Same
    seed, same episode."""
    from mapf_env.core.instance import Instance
    from mapf_env.maps.pogema import experiment_layout, parse_pogema_map, pogema_instance

    pmap = parse_pogema_map(experiment_layout(POGEMA_TEXT.read_text()), name="wfi_warehouse")
    starts, seqs = pogema_instance(pmap, 128, 1003, lifelong=False)
    grid = pmap.grid
    inst = Instance(grid, grid.cell_ids(np.array(starts)),
                    grid.cell_ids(np.array([q[0] for q in seqs])))

    def episode(spec):
        env = parallel_env(grid, None, num_agents=128, max_cycles=128, observations=False)
        env.reset(seed=3, options={"instance": inst})
        pol = make_policy(spec, seed=3)
        pol.reset(env, seed=3)
        trail, collisions = [], 0
        while env.agents:
            _, _, _, _, infos = env.step(pol.act(env, {a: None for a in env.agents}))
            collisions += sum(int(i["collisions"]) for i in infos.values())
            trail.append(env.unwrapped.positions.copy())
        return np.array(trail), collisions, bool(env.unwrapped.at_goal.all())

    a, ca, solved_a = episode("pibt:guide=true:shield=none:rule=none")
    b, _, _ = episode("pibt:guide=true:shield=none:rule=none")
    np.testing.assert_array_equal(a, b)
    _, cy, solved_y = episode("pibt:guide=true:shield=none")
    assert not solved_a and solved_y and cy < ca


def test_follower_specs():
    pol = make_policy("pibt:guide=true:shield=none")
    assert isinstance(pol, GuideFollowerPolicy) and pol.rule == "yield"
    assert pol.release_after == 16 and pol.jitter == 0.0
    pol = make_policy("pibt:guide=true:shield=none:rule=local:jitter=0.2:guide_release=0")
    assert pol.rule == "local" and pol.jitter == 0.2 and pol.release_after == 0
    assert not isinstance(make_policy("pibt:guide=true"), GuideFollowerPolicy)
    pol = make_policy("learned:shield=none:guide=true:jitter=0.2")
    assert isinstance(pol, GuideFollowerPolicy) and pol.rule == "yield" and pol.jitter == 0.2
    assert type(pol.off_path).__name__ == "LearnedPolicy"
    assert pol.name == "learned:shield=none:guide=true:jitter=0.2"
    assert type(make_policy("learned:shield=none:guide=false")).__name__ == "LearnedPolicy"
    # the bundled guide-imitation model takes a rule unshielded (tests/test_learned_guide.py)
    assert make_policy("learned:shield=none:rule=yield").rule == "yield"
    for bad in ("pibt:guide=true:shield=none:rule=maybe",
                "learned:shield=none:guide=true:guide_weight=2", "learned:jitter=0.2",
                "learned:shield=lacam:guide=true", "pibt:guide=true:shield=lacam",
                "pibt:guide=true:rule=yield", "pibt:shield=none",
                "pibt:guide=true:shield=none:jitter=2", "pibt:guide=true:shield=none:swap=false",
                "learned:shield=none:swap=false", "learned:shield=none:guide=true:heuristic_weight=3"):
        with pytest.raises(MapfEnvError):
            make_policy(bad)
