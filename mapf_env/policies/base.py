"""The policy protocol: what drives an env through its step loop.

A policy is any object with

* ``name`` — a label used in records and plots,
* ``reset(env, seed=None)`` — called once after ``env.reset`` and before the first ``act`` of an
  episode (``seed`` is the episode's seed, for policies with randomness of their own),
* ``act(env, observations) -> {agent: action}`` — one action (an int in ``0..4``, see
  :class:`mapf_env.types.Action`) for every agent in ``observations``.

A policy may also expose ``last_info`` (an :class:`ActInfo`, or None): what its latest ``act`` did
— whether a planner was called, that call's :class:`~mapf_env.planners.base.PlannerStats`, where the
actions came from, and the failure if the call failed. The evaluator copies it into each step's
:class:`~mapf_env.evaluation.records.StepRecord`; policies without planners leave it None.

A policy may declare ``needs_observations = False`` (default True when absent): it never reads
the observations passed to ``act`` beyond their keys (an expert reads the state through
``env.unwrapped.instance()``). :func:`mapf_env.evaluation.run_episode` then turns the env's
observation building off for the episode (``build_observations``, see
:mod:`mapf_env.envs.parallel`), and ``act`` receives ``None`` for every agent's observation;
for every other policy it makes sure they are built.

``reset(env)`` without a ``seed`` parameter is accepted too: :func:`reset_policy` calls whichever
form the policy implements.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from mapf_env.errors import MapfEnvError
from mapf_env.planners.base import PlannerStats
from mapf_env.types import NUM_ACTIONS, EnvLike

#: Where a step's actions came from: a plan computed in this step (``"new"``), an earlier plan
#: (``"previous"``), all agents waiting because no usable plan existed (``"wait"``), or a policy
#: without plans (``"policy"``).
PlanSource = Literal["new", "previous", "wait", "policy"]


@dataclass
class ActInfo:
    """What one ``act`` call of a planning policy did (the thesis's per-step ``StatisticInfo``).

    Attributes:
        planner_called: whether the planner ran in this step.
        planner_status: the call's status (``"solved"``, ``"timeout"``, ...), ``""`` when not called.
        planner_wall_s: wall time of the ``solve`` call measured by the policy (perf_counter);
            0 when not called. The planner's own ``stats.runtime_s`` is kept as well.
        planner_stats: the call's statistics, None when not called.
        plan_source: where the actions came from (see :data:`PlanSource`).
        failure: ``""``, or why the step could not use a fresh plan (e.g. ``"timeout"``).
        plan_cost: sum of costs of the plan being followed, from this step on (-1 without one).
    """

    planner_called: bool = False
    planner_status: str = ""
    planner_wall_s: float = 0.0
    planner_stats: PlannerStats | None = None
    plan_source: PlanSource = "policy"
    failure: str = ""
    plan_cost: int = -1


@runtime_checkable
class Policy(Protocol):
    """Anything with ``name``, ``reset(env, seed=None)`` and ``act(env, observations)``."""

    name: str

    def reset(self, env: EnvLike, seed: int | None = None) -> None: ...

    def act(self, env: EnvLike, observations: dict[str, Any]) -> dict[str, int]: ...


def reset_policy(policy: Any, env: EnvLike, seed: int | None = None) -> None:
    """Call ``policy.reset`` with the seed when its signature takes one, else ``reset(env)``."""
    reset = policy.reset
    try:
        params = inspect.signature(reset).parameters
        takes_seed = "seed" in params or any(
            p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    except (TypeError, ValueError):  # builtins without a signature: try the richer form
        takes_seed = True
    if takes_seed:
        reset(env, seed=seed)
    else:
        reset(env)


def needs_observations(policy: Any) -> bool:
    """``policy.needs_observations`` when present (module docstring), else True."""
    return bool(getattr(policy, "needs_observations", True))


def policy_name(policy: Any) -> str:
    """``policy.name`` when present, else the class name."""
    name = getattr(policy, "name", None)
    return str(name) if name else type(policy).__name__


def instance_agents(env: EnvLike, instance: Any) -> list[str]:
    """The agent name of each row of ``env.unwrapped.instance()``.

    The env lists all ``possible_agents``; with ``on_goal="remove"`` only the agents still on the
    map (``env.agents``, same order).
    """
    base = env.unwrapped
    if instance.num_agents == len(base.possible_agents):
        return list(base.possible_agents)
    live = list(env.agents)
    if instance.num_agents != len(live):
        raise MapfEnvError(
            f"expected env.unwrapped.instance() to hold all {len(base.possible_agents)} agents or "
            f"the {len(live)} live ones, found {instance.num_agents}")
    return live


def action_masks(env: EnvLike, observations: dict[str, Any], infos: dict[str, Any] | None = None,
                 ) -> dict[str, np.ndarray]:
    """Per-agent boolean masks of the actions that do not run into a wall or off the map.

    Looked up in order: an ``"action_mask"`` entry of each observation (Dict observations), of
    each agent's ``infos``, then computed from the env's current positions and the grid's
    neighbour table (column ``a`` of ``GridMap.neighbors`` is -1 where action ``a`` is not allowed).
    """
    masks: dict[str, np.ndarray] = {}
    missing: list[str] = []
    for agent, obs in observations.items():
        mask = obs.get("action_mask") if isinstance(obs, dict) else None
        if mask is None and infos is not None:
            mask = infos.get(agent, {}).get("action_mask")
        if mask is None:
            missing.append(agent)
        else:
            masks[agent] = np.asarray(mask, dtype=bool).reshape(NUM_ACTIONS)
    if missing:
        base = env.unwrapped
        instance = base.instance()
        allowed = instance.grid.neighbors[instance.starts] >= 0
        index = {a: i for i, a in enumerate(instance_agents(env, instance))}
        for agent in missing:
            masks[agent] = allowed[index[agent]].copy()
    return masks
