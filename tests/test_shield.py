"""The collision shield: every joint move it proposes is executed exactly by the env's step rule,
and with greedy preferences it is the PIBT policy step for step."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import parallel_env
from mapf_env.planners.pibt import greedy_preferences
from mapf_env.policies.pibt import PIBTPolicy
from mapf_env.policies.shield import GreedyScores, ScoringPolicy, ShieldedPolicy


class FixedScores:
    """Scores drawn per step from a seeded generator (any ranking, ties included)."""

    name = "fixed"
    needs_observations = False

    def __init__(self, seed: int, ties: bool) -> None:
        self.rng = np.random.default_rng(seed)
        self.ties = ties

    def reset(self, env, seed=None) -> None:
        pass

    def action_scores(self, env, observations) -> np.ndarray:
        scores = self.rng.normal(size=(len(observations), 5))
        if self.ties:
            scores = np.round(scores)
        return scores


def _random_instance(seed: int, size: int, agents: int, walls: float) -> Instance:
    rng = np.random.default_rng(seed)
    passable = rng.random((size, size)) >= walls
    grid = GridMap.from_passable(passable)
    free = np.flatnonzero(passable.reshape(-1))
    n = min(agents, len(free))
    starts = rng.choice(free, n, replace=False)
    goals = rng.choice(free, n, replace=False)
    # unreachable goals are allowed by the shield (the agent just cannot get closer), but the
    # env's instance check rejects them: keep goals in each start's component
    comp = grid.components()
    for i in range(n):
        same = free[comp[free] == comp[starts[i]]]
        choices = np.setdiff1d(same, goals[:i])
        goals[i] = rng.choice(choices) if len(choices) else starts[i]
    _, first = np.unique(goals, return_index=True)
    keep = np.sort(first)
    return Instance(grid, starts[keep], goals[keep])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), size=st.integers(3, 7), agents=st.integers(1, 20),
       walls=st.sampled_from([0.0, 0.15, 0.3]), swap=st.booleans(), ties=st.booleans(),
       weight=st.sampled_from([0.0, 1.0]), fallback=st.sampled_from([0, 2]),
       team=st.sampled_from([0, 1, 4]),
       guide=st.sampled_from([None, float("inf"), 0.5]), release=st.sampled_from([0, 3]),
       budget=st.sampled_from([0, 1, 3]))
def test_shield_moves_are_executed_exactly(seed, size, agents, walls, swap, ties, weight,
                                           fallback, team, guide, release, budget):
    inst = _random_instance(seed, size, agents, walls)
    env = parallel_env(inst.grid, None, num_agents=inst.num_agents, max_cycles=12,
                       observations=False)
    env.reset(seed=0, options={"instance": inst})
    # guide: None = off, else the guide weight (guide paths, mapf_env.policies.guide)
    policy = ShieldedPolicy(FixedScores(seed, ties), swap=swap, heuristic_weight=weight,
                            fallback_after=fallback, team_fallback_after=team,
                            guide=guide is not None, guide_weight=guide or 0.0,
                            guide_release=release, guide_budget=budget)
    policy.reset(env, seed=0)
    _assert_moves_are_executed_exactly(env, policy, inst.grid, invalid_checked=True)


def _assert_moves_are_executed_exactly(env, policy, grid, *, invalid_checked: bool) -> None:
    """Run the episode: every joint move the policy proposes stays on free cells and the env
    executes it unchanged (no collision cancelled it; with ``invalid_checked`` no action was
    invalid)."""
    base = env.unwrapped
    neighbors = grid.neighbors
    while env.agents:
        before = base.positions
        actions = policy.act(env, {a: None for a in env.agents})
        proposed = np.array([neighbors[before[i], actions[a]]
                             for i, a in enumerate(base.possible_agents)])
        assert (proposed >= 0).all(), "a move into a wall"
        _, _, _, _, infos = env.step(actions)
        assert not any(infos[a]["collisions"] for a in infos), "the env cancelled a move"
        if invalid_checked:
            assert not any(infos[a]["invalid_action"] for a in infos)
        np.testing.assert_array_equal(base.positions, proposed)


def test_greedy_shield_equals_pibt_policy(data_dir):
    """ShieldedPolicy(GreedyScores) makes PIBTPolicy's move every step (same tie-break noise)."""
    for swap in (True, False):
        envs = [parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                             num_agents=80, max_cycles=60, observations=False)
                for _ in range(2)]
        shield = ShieldedPolicy(GreedyScores(), swap=swap)
        pibt = PIBTPolicy(swap=swap)
        for env, pol in zip(envs, (shield, pibt), strict=True):
            env.reset(seed=3)
            pol.reset(env, seed=3)
        while envs[0].agents:
            a = shield.act(envs[0], {x: None for x in envs[0].agents})
            b = pibt.act(envs[1], {x: None for x in envs[1].agents})
            assert a == b
            envs[0].step(a)
            envs[1].step(b)
        np.testing.assert_array_equal(envs[0].unwrapped.positions, envs[1].unwrapped.positions)


def test_scoring_protocol_and_names():
    assert isinstance(GreedyScores(), ScoringPolicy)
    assert ShieldedPolicy(GreedyScores()).name == "greedy+shield"
    assert ShieldedPolicy(GreedyScores(), swap=False).name == "greedy+shield:swap=false"
    assert ShieldedPolicy(GreedyScores()).needs_observations is False


class GoalLeaver:
    """Greedy, except that an agent on its goal steps off it whenever the other agent is one
    step from its own goal: the two never stand on their goals together, and each reaches its
    goal every second step, so neither agent's own stall count ever grows (the end-game
    livelock measured on POGEMA's map, in its simplest form)."""

    name = "leaver"
    needs_observations = False

    def reset(self, env, seed=None) -> None:
        pass

    def action_scores(self, env, observations) -> np.ndarray:
        base = env.unwrapped
        grid = base.grid
        dist = grid.distance_matrix(base.goals)
        d_now = dist[np.arange(2), base.positions]
        scores = greedy_preferences(grid.neighbors, base.positions, dist)
        for i in range(2):
            if d_now[i] == 0 and d_now[1 - i] == 1:
                scores[i] = np.where(np.isfinite(scores[i]), -scores[i], -np.inf)
        return scores


def _leaver_episode(**options) -> tuple[bool, int]:
    grid = GridMap.from_passable(np.ones((4, 4), dtype=bool))
    inst = Instance(grid, grid.cell_ids(np.array([[0, 0], [3, 2]])),
                    grid.cell_ids(np.array([[0, 0], [3, 3]])))
    env = parallel_env(grid, None, num_agents=2, max_cycles=40, observations=False)
    env.reset(seed=0, options={"instance": inst})
    policy = ShieldedPolicy(GoalLeaver(), heuristic_weight=0.0, **options)
    policy.reset(env, seed=0)
    steps = 0
    while env.agents:
        env.step(policy.act(env, {a: None for a in env.agents}))
        steps += 1
    return bool(env.unwrapped.at_goal.all()), steps


def test_team_fallback_ends_a_livelock_the_agents_own_counts_miss():
    solved, steps = _leaver_episode(fallback_after=2)
    assert not solved and steps == 40
    solved, steps = _leaver_episode(fallback_after=2, team_fallback_after=4)
    assert solved and steps <= 4 + 3
    solved, _ = _leaver_episode(team_fallback_after=4)
    assert solved


def test_team_fallback_holds_until_the_goal_changes():
    grid = GridMap.from_passable(np.ones((4, 4), dtype=bool))
    inst = Instance(grid, grid.cell_ids(np.array([[0, 0], [3, 2]])),
                    grid.cell_ids(np.array([[0, 0], [3, 3]])))
    env = parallel_env(grid, None, num_agents=2, max_cycles=40, observations=False)
    env.reset(seed=0, options={"instance": inst})
    policy = ShieldedPolicy(GoalLeaver(), team_fallback_after=2)
    policy.reset(env, seed=0)
    for _ in range(3):
        env.step(policy.act(env, {a: None for a in env.agents}))
    assert policy._held.any()
    policy._refresh(np.arange(2, dtype=np.int32), np.array([5, 6], dtype=np.int32),
                    env.unwrapped.positions)
    assert not policy._held.any() and policy._team_stalled == 0
