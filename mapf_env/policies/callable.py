"""CallablePolicy: wrap any function of observations as a :class:`~mapf_env.policies.base.Policy`.

Two shapes are supported:

* ``per_agent=False`` (default): ``fn(observations) -> {agent: action}``, the whole dict at once
  (a centralised or batched policy);
* ``per_agent=True``: ``fn(observation) -> action``, called once per agent with its own observation
  (a decentralised, parameter-shared policy).

Actions may be Python ints or numpy integers/0-d arrays; they are returned as ints. Agents missing
from the function's answer are an error (a silent wait would hide a bug in the wrapped function).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mapf_env.errors import MapfEnvError
from mapf_env.types import EnvLike


class CallablePolicy:
    """A policy around ``fn``.

    Args:
        fn: the function (see module docstring).
        per_agent: call ``fn`` once per agent instead of once per step.
        name: label in records; default the function's ``__name__``.
        on_reset: optional ``on_reset(env, seed)`` hook called by :meth:`reset`.
    """

    def __init__(self, fn: Callable[..., Any], *, per_agent: bool = False, name: str | None = None,
                 on_reset: Callable[[Any, int | None], None] | None = None) -> None:
        if not callable(fn):
            raise MapfEnvError(f"expected a callable, found {type(fn).__name__}")
        self.fn = fn
        self.per_agent = bool(per_agent)
        self.name = name or getattr(fn, "__name__", type(fn).__name__)
        self.on_reset = on_reset
        self.last_info = None

    def reset(self, env: EnvLike, seed: int | None = None) -> None:
        if self.on_reset is not None:
            self.on_reset(env, seed)

    def act(self, env: EnvLike, observations: dict[str, Any]) -> dict[str, int]:
        if self.per_agent:
            return {agent: int(self.fn(obs)) for agent, obs in observations.items()}
        answer = self.fn(observations)
        if not hasattr(answer, "get"):
            raise MapfEnvError(
                f"expected {self.name} to return a dict of actions per agent, found "
                f"{type(answer).__name__} (use per_agent=True for a function of one observation)")
        missing = [agent for agent in observations if agent not in answer]
        if missing:
            raise MapfEnvError(f"expected an action for every agent, found none for {missing[:5]}"
                               + (" ..." if len(missing) > 5 else ""))
        return {agent: int(answer[agent]) for agent in observations}
