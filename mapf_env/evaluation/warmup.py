"""The package's one warm-up: run planner policies once, untimed, before anything is timed.

numba compiles a kernel (or loads it from its cache) on its first call, and the kernels touch
their buffers the first time; without a warm-up that cost is the first step's runtime (a spike at
step 0 of every runtime chart). The CLI, the thesis reproduction, the benchmarks and the GUI's
episode worker all call :func:`warm_up`. After the episodes each planner also solves three tiny
hand-made instances (a corridor, a goal inside a corridor, a rectangle crossing) whose conflict
reasoning an easy episode never reaches: on a fresh install the first CBS step of the demo
otherwise spent seconds compiling the corridor-target kernel.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from mapf_env.errors import MapfEnvError

__all__ = ["own_one_step_policy", "warm_up"]

#: built-in planner classes already warmed up in this process (for ``once=True``)
_WARMED: set[type] = set()
_WARM_LOCK = threading.Lock()


def _tiny_map() -> Any:
    from mapf_env.core.grid import GridMap

    return GridMap.from_ascii("\n".join(["." * 8] * 8), name="warm-up")


def _builtin_planner(policy: Any) -> bool:
    planner = getattr(policy, "planner", None)
    return planner is not None and type(planner).__module__.startswith("mapf_env.planners.")


def own_one_step_policy(policy: Any) -> bool:
    """A policy class of :mod:`mapf_env.policies` that drives no planner and has kernels of
    its own (PIBT, lanes, guide paths, the learned shield; not random or a wrapped callable)."""
    module = type(policy).__module__
    return getattr(policy, "planner", None) is None and module.startswith(
        "mapf_env.policies.") and module not in ("mapf_env.policies.random",
                                                 "mapf_env.policies.callable")


def _warm_key(policy: Any) -> type:
    """What ``once`` remembers: the planner class, or the policy class for one-step policies."""
    return type(policy.planner) if _builtin_planner(policy) else type(policy)


def warm_up(policies: Sequence[Any], map: Any = None, scenario: Any = None, *,
            num_agents: int = 5, step_agents: int | None = 30, max_cycles: int = 64,
            time_limit: float = 10.0, once: bool = False,
            env_options: dict[str, Any] | None = None, one_step_policies: bool = False) -> bool:
    """Run each policy through untimed episodes; returns whether any ran.

    Args:
        policies: policy specs (``"pbs"``, ``"cbs:heuristic=wdg"``: built with
            :func:`~mapf_env.policies.make_policy` and ``time_limit``) or policy objects. Only
            policies that drive a built-in planner (``mapf_env.planners``) are run, and with
            ``one_step_policies`` also the package's own policies without one (PIBT, guide
            paths, the learned shield: their numba kernels compile on the first step);
            random, callable and foreign policies never.
        map, scenario: where to run (path, name or object, as the env takes them); ``map=None``
            is an empty 8x8 map with a generated scenario.
        num_agents: agents of the first episode (``max_cycles`` steps); where the map or the
            scenario has fewer, all of them (a generated scenario on a small map: one agent).
        step_agents: agents of a second, one-step episode (a first call on a larger instance is
            still slower than the next ones), at most one per 8 free cells of the map; None
            skips it.
        once: skip a policy whose planner class was warmed up in this process already (the
            GUI's rule: every run would otherwise pay an episode).
        env_options: further :func:`mapf_env.parallel_env` arguments of both episodes, e.g.
            ``goals="warehouse", task_mode="lifelong"``: the env's goal-stream kernels
            (:mod:`mapf_env.envs.tasks`), which a one-shot episode never calls, then compile
            here and not inside a timed lifelong run.
    """
    import mapf_env
    from mapf_env.evaluation.runner import run_episode
    from mapf_env.policies import make_policy

    chosen = [make_policy(p, time_limit=time_limit) if isinstance(p, str) else p for p in policies]
    chosen = [p for p in chosen
              if _builtin_planner(p) or (one_step_policies and own_one_step_policy(p))]
    if once:
        with _WARM_LOCK:
            fresh = [p for p in chosen if _warm_key(p) not in _WARMED]
            _WARMED.update(_warm_key(p) for p in fresh)
        chosen = fresh
    if not chosen:
        return False
    map = _tiny_map() if map is None else map
    extra = dict(env_options or {})

    def episodes(n: int, cycles: int) -> int:
        """Run every chosen policy once on ``n`` agents; returns the map's free cells."""
        try:
            env = mapf_env.parallel_env(map, scenario, num_agents=n, max_cycles=cycles,
                                        **extra)
        except MapfEnvError:   # a small scenario without that many agents: take all it has;
            # a small map without that many free cells (generated scenario): one agent
            env = mapf_env.parallel_env(map, scenario, max_cycles=cycles,
                                        num_agents=None if scenario is not None else 1, **extra)
        try:
            for policy in chosen:
                run_episode(env, policy, seed=0)   # a real episode resets the policy again
        finally:
            env.close()
        return env.grid.num_free_cells

    free = episodes(num_agents, max_cycles)
    if step_agents:
        # at most one agent per 8 free cells: 30 agents on a small map (an 8x8 room) are a hard
        # instance, and CBS spent its whole time limit there (a minute per sweep worker)
        episodes(min(step_agents, max(1, free // 8)), 1)
    for policy in chosen:
        if _builtin_planner(policy):
            _solve_conflict_patterns(policy.planner, time_limit)
    return True


#: A shelf aisle (row 1, with pockets at the corners) and an open room: the conflict patterns
#: whose reasoning kernels an easy warm-up episode never reaches (corridor, corridor-target,
#: rectangle, target), so that their compilation is not the first real step's runtime.
_AISLE = ".@@@@@@@@@.\n...........\n.@@@@@@@@@."
_PATTERNS: tuple[tuple[str, tuple[tuple[int, int], ...], tuple[tuple[int, int], ...]], ...] = (
    (_AISLE, ((1, 6), (1, 4)), ((0, 0), (2, 10))),              # head-on in a corridor
    (_AISLE, ((1, 5), (1, 6)), ((1, 4), (0, 0))),               # a goal in front of a follower
    ("\n".join(["." * 8] * 8), ((2, 0), (0, 2)), ((5, 6), (6, 5))),   # a rectangle crossing
)


def _solve_conflict_patterns(planner: Any, time_limit: float) -> None:
    import numpy as np

    from mapf_env.core.grid import GridMap
    from mapf_env.core.instance import Instance

    for text, starts, goals in _PATTERNS:
        grid = GridMap.from_ascii(text, name="warm-up")
        inst = Instance(grid, np.array([grid.cell_id(*s) for s in starts]),
                        np.array([grid.cell_id(*g) for g in goals]))
        planner.solve(inst, time_limit=min(time_limit, 10.0))
