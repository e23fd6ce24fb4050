"""Run policies through the env and record what happened.

:func:`run_episode` drives one episode: ``env.reset(seed=seed)``, ``policy.reset(env, seed)``,
then ``act`` / ``env.step`` until the env has no live agents. Each ``act`` call and each
``env.step`` is timed with ``time.perf_counter``; the policy's ``last_info`` (planner status,
wall time and :class:`~mapf_env.planners.base.PlannerStats`) goes into the step's
:class:`~mapf_env.evaluation.records.StepRecord`. Costs follow DESIGN.md and are computed from the
env's trajectory (see :mod:`mapf_env.evaluation.records`).

:func:`evaluate` runs every combination of scenario x agent count x policy x seed.

Agent selection (``selection=``):

* ``"first-n"`` — the first N rows of the scenario file (the standard MovingAI protocol);
* ``"buckets"`` — the thesis's selection: rows of buckets ``0..k-1`` with ``k = ceil(N / 10)``
  (file order), then the first N of those; for the thesis's counts (multiples of 10) that is all
  10k agents of those buckets. THESIS.md lists "10 (bucket 0), 30 (0-2), 50 (0-4), 60, 70,
  80 (0-7), 90, 100 (0-9)"; we read the ranges as belonging to 10, 30, 50, 80 and 100 only, since
  the thesis's step counts fit buckets 0-5 for 60 robots (30 steps; first 60 rows of buckets 0-7
  would take 35-43) and 0-6 for 70 (33 steps).
"""

from __future__ import annotations

import contextlib
import math
import operator
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numba as nb
import numpy as np

from mapf_env.errors import MapfEnvError
from mapf_env.evaluation.progress import progress_bar
from mapf_env.evaluation.records import EpisodeRecord, StepRecord
from mapf_env.policies.base import instance_agents, needs_observations, policy_name, reset_policy
from mapf_env.types import EnvLike

if TYPE_CHECKING:
    from mapf_env.render.trajectory import Trajectory

SELECTIONS: tuple[str, ...] = ("first-n", "buckets")


def thesis_buckets(num_agents: int) -> list[int]:
    """Buckets of the thesis's selection for ``num_agents`` robots: ``0 .. ceil(N/10) - 1``."""
    return list(range(math.ceil(int(num_agents) / 10)))


def selection_kwargs(selection: str, num_agents: int) -> dict[str, Any]:
    """``parallel_env`` keyword arguments for an agent selection (module docstring)."""
    if selection == "first-n":
        return {"num_agents": int(num_agents)}
    if selection == "buckets":
        return {"num_agents": int(num_agents), "buckets": thesis_buckets(num_agents)}
    raise MapfEnvError(f"expected selection in {list(SELECTIONS)}, found {selection!r}")


def selection_label(selection: str, num_agents: int) -> str:
    if selection == "buckets":
        buckets = thesis_buckets(num_agents)
        return f"buckets {buckets[0]}-{buckets[-1]}" if len(buckets) > 1 else f"buckets {buckets[0]}"
    return selection


# ---------------------------------------------------------------------------------------------
# one episode
# ---------------------------------------------------------------------------------------------
def _goal_flags(env: EnvLike, infos: dict[str, Any], agents: list[str], index: dict[str, int],
                previous: np.ndarray) -> np.ndarray:
    """Whether each agent (possible_agents order) is on its goal now.

    Uses ``infos[agent]["at_goal"]``; an agent absent from ``infos`` after the first step was
    removed by the env (``on_goal="remove"``) and keeps its previous flag. Envs without
    ``at_goal`` in their infos are read through ``env.unwrapped.instance()``.
    """
    try:
        if len(infos) == len(agents) and list(infos) == agents:   # the common case: one pass
            return np.fromiter(map(_AT_GOAL, infos.values()), dtype=bool, count=len(agents))
        flags = previous.copy()
        for agent, info in infos.items():
            flags[index[agent]] = bool(info["at_goal"])
        return flags
    except KeyError:
        instance = env.unwrapped.instance()
        flags = previous.copy()
        for row, agent in enumerate(instance_agents(env, instance)):
            flags[index[agent]] = bool(instance.starts[row] == instance.goals[row])
        return flags


@nb.njit(cache=True, nogil=True)
def _track_arrivals(now, at_goal, arrival, t):
    """``arrival[i] = t`` where agent ``i`` is on its goal ``now`` and was not; ``at_goal``
    becomes ``now``; returns the number on their goals (one call instead of four numpy ops)."""
    count = 0
    for i in range(now.shape[0]):
        if now[i]:
            count += 1
            if not at_goal[i]:
                arrival[i] = t
        at_goal[i] = now[i]
    return count


_AT_GOAL = operator.itemgetter("at_goal")
_COLLISIONS = operator.itemgetter("collisions")
_INVALID = operator.itemgetter("invalid_action")


def _counts(infos: dict[str, Any]) -> tuple[int, int]:
    """Collisions and invalid actions of one step, summed over ``infos`` (0 where absent)."""
    values = infos.values()
    try:   # C-level loops; this runs once per step in every timed episode
        return int(sum(map(_COLLISIONS, values))), int(sum(map(_INVALID, values)))
    except KeyError:
        return (sum([info.get("collisions", 0) for info in values]),
                sum([info.get("invalid_action", 0) for info in values]))


def _policy_params(policy: Any) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for key in ("replan", "switch", "time_limit", "seed"):
        if hasattr(policy, key):
            params[key] = getattr(policy, key)
    planner = getattr(policy, "planner", None)
    if planner is not None:
        params["planner"] = str(getattr(planner, "name", type(planner).__name__))
    return params


def run_episode(env: EnvLike, policy: Any, seed: int | None = None, *,
                max_planner_failures: int | None = None, scenario: str | None = None,
                selection: str = "", progress: Any = None,
                on_reset: Callable[[Any], None] | None = None,
                on_step: Callable[[Any, StepRecord], None] | None = None,
                options: dict[str, Any] | None = None) -> EpisodeRecord:
    """Run one episode of ``policy`` in ``env`` (a PettingZoo ``ParallelEnv`` of this package).

    Args:
        env: the env; it is reset with ``seed``.
        policy: a :class:`~mapf_env.policies.base.Policy`.
        seed: passed to ``env.reset`` and ``policy.reset``.
        max_planner_failures: stop the episode (``aborted`` set, not a success unless all agents
            are on their goals) once this many planner calls failed; None never stops. The thesis
            benchmark uses 1: "fails the one-minute limit".
        scenario, selection: labels stored in the record (default: the env instance's name).
        progress: optional bar with ``update()`` called once per step.
        on_reset: optional ``on_reset(env)`` called after the resets, before the first step.
        on_step: optional ``on_step(env, step_record)`` called after every ``env.step`` (outside
            the timed sections), e.g. to grab rendered frames.
        options: passed to ``env.reset``, e.g. ``{"instance": inst}`` to run a given instance.

    The env builds observations exactly when the policy needs them: one that declares
    ``needs_observations = False`` (an expert) runs with ``env.unwrapped.build_observations``
    off, so ``env.step`` does only what such a policy uses, and any other policy with it on,
    even in an env made with ``observations=False``; the setting is restored afterwards (see
    :mod:`mapf_env.policies.base`).

    Returns:
        the :class:`EpisodeRecord`.
    """
    with _observations_for(env, policy):
        return _run_episode(env, policy, seed, max_planner_failures, scenario, selection,
                            progress, on_reset, on_step, options)


@contextlib.contextmanager
def _observations_for(env: EnvLike, policy: Any) -> Iterator[None]:
    """Let the env build observations exactly when ``policy`` needs them, while it runs."""
    base = env.unwrapped
    wanted = needs_observations(policy)
    if not hasattr(base, "build_observations") or base.build_observations == wanted:
        yield
        return
    previous = base.build_observations
    base.build_observations = wanted
    try:
        yield
    finally:
        base.build_observations = previous


def _run_episode(env: EnvLike, policy: Any, seed: int | None, max_planner_failures: int | None,
                 scenario: str | None, selection: str, progress: Any,
                 on_reset: Callable[[Any], None] | None,
                 on_step: Callable[[Any, StepRecord], None] | None,
                 options: dict[str, Any] | None) -> EpisodeRecord:
    observations, infos = (env.reset(seed=seed) if options is None
                           else env.reset(seed=seed, options=options))
    base = env.unwrapped
    agents = list(base.possible_agents)
    index = {agent: i for i, agent in enumerate(agents)}
    first = base.instance()
    reset_policy(policy, env, seed)
    if on_reset is not None:
        on_reset(env)

    at_goal = first.starts == first.goals
    arrival = np.zeros(len(agents), dtype=np.int64)   # last step at which each agent arrived
    reached_total = 0
    has_goals = hasattr(base, "goals_reached")
    steps: list[StepRecord] = []
    failures = 0
    aborted = ""
    terminated = truncated = False
    excluded = 0.0   # time in on_step callbacks, left out of the wall time
    t_start = time.perf_counter()
    while env.agents:
        t0 = time.perf_counter()
        actions = policy.act(env, observations)
        t1 = time.perf_counter()
        observations, _rewards, terms, truncs, infos = env.step(actions)
        t2 = time.perf_counter()
        t = len(steps) + 1
        now = _goal_flags(env, infos, agents, index, at_goal)
        collisions, invalid = _counts(infos)
        on_goal = _track_arrivals(now, at_goal, arrival, t)
        info = getattr(policy, "last_info", None)
        step = StepRecord(step=t - 1, action_time_s=t1 - t0, env_step_time_s=t2 - t1,
                          agents_at_goal=on_goal, collisions=collisions, invalid_actions=invalid)
        if has_goals:
            total = int(base.goals_reached.sum())
            step.goals_reached = total - reached_total
            reached_total = total
        if info is not None:
            step.planner_called = info.planner_called
            step.planner_status = info.planner_status
            step.planner_wall_s = info.planner_wall_s
            step.plan_source = info.plan_source
            step.failure = info.failure
            step.plan_cost = info.plan_cost
            step.planner_stats = info.planner_stats
            failures += bool(info.failure)
        steps.append(step)
        terminated = bool(terms) and all(terms.values())
        truncated = bool(truncs) and any(truncs.values())
        if progress is not None:
            progress.update(1)
        if on_step is not None:
            t3 = time.perf_counter()
            on_step(env, step)
            excluded += time.perf_counter() - t3
        if max_planner_failures is not None and failures >= max_planner_failures and env.agents:
            aborted = f"{failures} planner call(s) failed ({step.failure})"
            break
    wall = time.perf_counter() - t_start - excluded

    num_steps = len(steps)
    costs = np.where(at_goal, arrival, num_steps)
    task_mode = str(getattr(base, "task_mode", "one_shot"))
    reached = (base.goals_reached if has_goals else at_goal.astype(np.int64)).tolist()
    success = bool(at_goal.all()) if task_mode != "lifelong" else (truncated and not aborted)
    record = EpisodeRecord(
        policy=policy_name(policy), map_name=first.grid.name,
        scenario=scenario if scenario is not None else first.name.split("@t=")[0],
        num_agents=len(agents), selection=selection, seed=seed,
        success=success, sum_of_costs=int(costs.sum()),
        makespan=int(costs.max()) if costs.size else 0, num_steps=num_steps,
        terminated=terminated, truncated=truncated, aborted=aborted, wall_time_s=wall,
        action_time_s=float(sum(s.action_time_s for s in steps)),
        planner_time_s=float(sum(s.planner_wall_s for s in steps)),
        env_step_time_s=float(sum(s.env_step_time_s for s in steps)),
        planner_calls=sum(s.planner_called for s in steps), planner_failures=failures,
        lower_bound_soc=_lower_bound(base, first, task_mode),
        agent_costs=[int(c) for c in costs], task_mode=task_mode,
        goals_reached=[int(c) for c in reached],
        throughput=float(sum(reached)) / num_steps if num_steps else 0.0,
        params={**_policy_params(policy), "max_cycles": getattr(base, "max_cycles", None)},
        steps=steps,
    )
    return record


def _lower_bound(base: Any, first: Any, task_mode: str) -> int:
    """Sum over agents of the shortest-path lengths of their legs (start -> checkpoint 0 ->
    checkpoint 1 ...); 0 in lifelong mode, where sequences never end (and a table per agent
    would cost ~1 GB at 4,000 agents on a 164 x 340 map)."""
    if task_mode == "lifelong":
        return 0
    task_state = getattr(base, "task_state", None)
    if task_state is None:
        return int(first.shortest_path_lengths().sum())
    tasks = task_state()
    if tasks.cells.shape[0] == first.num_agents:
        return int(first.shortest_path_lengths().sum())
    grid = first.grid
    total = 0
    for i in range(first.num_agents):
        prev = int(first.starts[i])
        for cell in tasks.checkpoints(i).tolist():
            total += int(grid.distances(cell)[prev])
            prev = cell
    return total


# ---------------------------------------------------------------------------------------------
# many episodes
# ---------------------------------------------------------------------------------------------
def _name_of(spec: Any) -> str:
    """A label for a map / scenario spec: the file stem of a path or name, else ``spec.name``."""
    if isinstance(spec, str | os.PathLike):
        return Path(spec).stem if str(spec).endswith((".scen", ".map")) else Path(spec).name
    return str(getattr(spec, "name", "") or type(spec).__name__)


def evaluate(map: Any, scenarios: Iterable[Any], *, agent_counts: Sequence[int],
             policies: Sequence[Any] | Callable[[], Sequence[Any]],
             seeds: Sequence[int | None] = (None,), selection: str = "first-n",
             max_cycles: int = 256, env_kwargs: dict[str, Any] | None = None,
             max_planner_failures: int | None = None, skip_larger_after_failure: bool = False,
             progress: bool = True, step_progress: bool = False,
             on_episode: Callable[[EpisodeRecord], None] | None = None) -> list[EpisodeRecord]:
    """Run every scenario x agent count x policy x seed; one :class:`EpisodeRecord` each.

    Args:
        map: the map (path, name or GridMap), shared by all scenarios.
        scenarios: scenario specs (paths, names or Scenario objects).
        agent_counts: numbers of agents, ascending for ``skip_larger_after_failure``.
        policies: policy objects (each is reset before every episode).
        seeds: ``env.reset`` seeds; None means the scenario's own instance.
        selection: ``"first-n"`` or ``"buckets"`` (module docstring).
        max_cycles: episode length limit of the env.
        env_kwargs: further ``parallel_env`` keyword arguments.
        max_planner_failures: see :func:`run_episode`.
        skip_larger_after_failure: once a policy fails on a scenario at N agents, skip that
            policy on that scenario for larger N (the thesis's tables stop there too); a skipped
            run still gets a record (not a success, no steps, ``aborted`` starting with
            ``"not run"``), so success rates count it as a failure.
        progress: a progress bar over episodes (tqdm when installed).
        step_progress: also a bar over each episode's steps.
        on_episode: called with each record as soon as it exists (e.g. to append to a CSV).
    """
    import mapf_env

    if selection not in SELECTIONS:
        raise MapfEnvError(f"expected selection in {list(SELECTIONS)}, found {selection!r}")
    scenarios = list(scenarios)
    policies = list(policies() if callable(policies) else policies)
    seeds = list(seeds)
    total = len(scenarios) * len(agent_counts) * len(policies) * len(seeds)
    failed_at: dict[tuple[int, int], int] = {}   # (scenario, policy) -> smallest failing N
    records: list[EpisodeRecord] = []
    with progress_bar(total, "episodes", enabled=progress) as bar:
        for s_index, scen in enumerate(scenarios):
            for n in agent_counts:
                env = mapf_env.parallel_env(map, scen, max_cycles=max_cycles,
                                            **selection_kwargs(selection, n), **(env_kwargs or {}))
                try:
                    for p_index, policy in enumerate(policies):
                        for seed in seeds:
                            bar.set_postfix_str(f"{_name_of(scen)} n={n} {policy_name(policy)}")
                            smallest = failed_at.get((s_index, p_index), math.inf)
                            if n > smallest:
                                record = _not_run(env, policy, seed, scen, selection, n,
                                                  int(smallest))
                                records.append(record)
                                if on_episode is not None:
                                    on_episode(record)
                                bar.update(1)
                                continue
                            record = _one(env, policy, seed, scen, selection, n,
                                          max_planner_failures, step_progress)
                            records.append(record)
                            if not record.success and skip_larger_after_failure:
                                failed_at.setdefault((s_index, p_index), n)
                            if on_episode is not None:
                                on_episode(record)
                            bar.update(1)
                finally:
                    env.close()
    return records


NOT_RUN = "not run"


def _not_run(env: EnvLike, policy: Any, seed: int | None, scen: Any, selection: str, n: int,
             failed_with: int) -> EpisodeRecord:
    """The record of an episode skipped because the policy failed with fewer agents: not a
    success, no steps, ``aborted`` says why (so success rates count it as a failure)."""
    return EpisodeRecord(
        policy=policy_name(policy), map_name=getattr(getattr(env.unwrapped, "grid", None), "name", ""),
        scenario=_name_of(scen), num_agents=n, selection=selection_label(selection, n), seed=seed,
        aborted=f"{NOT_RUN}: failed with {failed_with} agents",
        params={**_policy_params(policy), "max_cycles": getattr(env.unwrapped, "max_cycles", None)})


def _one(env: EnvLike, policy: Any, seed: int | None, scen: Any, selection: str, n: int,
         max_planner_failures: int | None, step_progress: bool) -> EpisodeRecord:
    max_cycles = getattr(env.unwrapped, "max_cycles", None)
    with progress_bar(max_cycles, f"{policy_name(policy)} n={n}", enabled=step_progress,
                      leave=False) as steps_bar:
        return run_episode(env, policy, seed, max_planner_failures=max_planner_failures,
                           scenario=_name_of(scen), selection=selection_label(selection, n),
                           progress=steps_bar)


def record_episode(env: EnvLike, policy: Any, seed: int | None = None, **run_kwargs: Any,
                   ) -> tuple[EpisodeRecord, Trajectory]:
    """:func:`run_episode` that also returns the episode's
    :class:`~mapf_env.render.trajectory.Trajectory` (positions and plans per step, for
    :func:`~mapf_env.render.save_animation` and the GUI's replays)."""
    from mapf_env.render.trajectory import TrajectoryLog

    log = TrajectoryLog(policy)
    record = run_episode(env, policy, seed, on_reset=log.on_reset, on_step=log.on_step,
                         **run_kwargs)
    return record, log.trajectory(getattr(record, "label", "") or "")
