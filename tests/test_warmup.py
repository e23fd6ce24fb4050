"""The one warm-up (mapf_env.evaluation.warmup): built-in planners only, once per class on
request, small maps handled."""

from __future__ import annotations

import mapf_env
from mapf_env.core.grid import GridMap
from mapf_env.evaluation import warmup
from mapf_env.policies import ExpertPolicy, PIBTPolicy, RandomPolicy, make_policy


class ForeignPlanner:
    """Not one of mapf_env.planners: nothing to compile, so never warmed up."""

    name = "foreign"

    def __init__(self) -> None:
        self.calls = 0

    def solve(self, instance, *, time_limit=60.0, seed=None):
        raise AssertionError("a foreign planner must not be warmed up")


def test_warm_up__built_in_planners_once_per_process(monkeypatch):
    """The GUI's first run's step 0 must not carry numba's compilation / cache loading."""
    monkeypatch.setattr(warmup, "_WARMED", set())
    kw = {"num_agents": 4, "step_agents": None, "max_cycles": 32, "once": True}
    policy = ExpertPolicy("pbs")
    assert warmup.warm_up([policy], **kw) and policy.calls > 0   # it ran a whole tiny episode
    assert not warmup.warm_up([ExpertPolicy("pbs")], **kw)       # once per planner class
    assert warmup.warm_up([ExpertPolicy("cbs")], **kw)
    foreign = ExpertPolicy(ForeignPlanner(), time_limit=5.0)    # not ours: left alone
    assert not warmup.warm_up([foreign], **kw) and foreign.planner.calls == 0
    assert not warmup.warm_up([RandomPolicy()], **kw)


def test_warm_up__on_a_map_smaller_than_its_default_sizes(monkeypatch):
    sizes, make = [], mapf_env.parallel_env

    def recording(*args, **kwargs):
        env = make(*args, **kwargs)
        sizes.append(len(env.possible_agents))
        return env

    monkeypatch.setattr(mapf_env, "parallel_env", recording)
    warmup.warm_up(["pbs"], GridMap.from_ascii("...\n.@."), None)   # 5 free cells: 30 don't fit
    assert sizes == [5, 1]


def test_warm_up__one_step_episode_has_at_most_one_agent_per_8_free_cells(monkeypatch):
    # 30 agents on an 8x8 room are a hard instance: CBS's warm-up ran to its time limit there
    sizes, make = [], mapf_env.parallel_env

    def recording(*args, **kwargs):
        env = make(*args, **kwargs)
        sizes.append(len(env.possible_agents))
        return env

    monkeypatch.setattr(mapf_env, "parallel_env", recording)
    warmup.warm_up(["cbs"], "empty-8-8", None)
    assert sizes[:2] == [5, 8]



def test_warm_up__env_options_reach_both_episodes(monkeypatch):
    """`mapf-env run --goals ... --task-mode lifelong` warms up on goal streams: the env's
    goal-stream kernels (envs/tasks.py) compile there, not in the timed run (a cold first
    lifelong RHCR run spent 87 % of its episode outside the planner calls without)."""
    modes, make = [], mapf_env.parallel_env

    def recording(*args, **kwargs):
        env = make(*args, **kwargs)
        modes.append((kwargs.get("task_mode"), kwargs.get("goals")))
        return env

    monkeypatch.setattr(mapf_env, "parallel_env", recording)
    policy = make_policy("rhcr")
    assert warmup.warm_up([policy], "empty-8-8", None, max_cycles=16,
                          env_options={"goals": "random", "task_mode": "lifelong"})
    assert modes == [("lifelong", "random")] * 2 and policy.calls > 0


def test_warm_up__one_step_policies_on_request(monkeypatch):
    """PIBT-based policies compile numba kernels on their first step: `mapf-env run` warms them
    up (one_step_policies=True); random and callable policies have nothing to compile."""
    from mapf_env.policies import CallablePolicy

    monkeypatch.setattr(warmup, "_WARMED", set())
    kw = {"num_agents": 3, "step_agents": None, "max_cycles": 8}
    assert not warmup.warm_up(["pibt"], "empty-8-8", **kw)    # planners only by default
    steps, act = [], PIBTPolicy.act

    def counting(self, env, observations):
        steps.append(1)
        return act(self, env, observations)

    monkeypatch.setattr(PIBTPolicy, "act", counting)
    assert warmup.warm_up(["pibt"], "empty-8-8", one_step_policies=True, **kw) and steps
    assert warmup.warm_up(["pibt:guide=true"], "empty-8-8", one_step_policies=True, once=True,
                          **kw)
    assert not warmup.warm_up(["pibt:guide=true"], "empty-8-8", one_step_policies=True,
                              once=True, **kw)                 # once per policy class
    lazy = CallablePolicy(lambda env, obs: {a: 0 for a in env.agents})
    assert not warmup.warm_up([RandomPolicy(), lazy], "empty-8-8", one_step_policies=True, **kw)
    foreign = ExpertPolicy(ForeignPlanner(), time_limit=5.0)  # drives a planner, not ours
    assert not warmup.warm_up([foreign], "empty-8-8", one_step_policies=True, **kw)
