"""The AEC form of the MAPF env and the env registry (``mapf_env/MAPF-v0``).

:func:`env` (and :func:`raw_env`) build the native AEC env
:class:`~mapf_env.envs.aec_env.MAPFAECEnv` over a :class:`~mapf_env.envs.parallel.MAPFParallelEnv`:
agents act one at a time and the moves are resolved together when the last live agent of the
cycle has acted. It has the semantics of PettingZoo's ``parallel_to_aec`` with the standard
``AssertOutOfBoundsWrapper`` / ``OrderEnforcingWrapper`` (which it replaced, built in, at several
times the speed); :func:`pettingzoo_aec_env` still builds that wrapped form, for comparisons.

The registry maps versioned ids to entry points (``"module:attribute"`` strings, imported on
:func:`make`, as Gymnasium does) so that listing ids stays cheap.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from mapf_env.envs.aec_env import MAPFAECEnv
from mapf_env.envs.parallel import MAPFParallelEnv
from mapf_env.errors import EnvConfigError


def parallel_env(*args: Any, **kwargs: Any) -> MAPFParallelEnv:
    """The parallel MAPF env; arguments as :class:`~mapf_env.envs.parallel.MAPFParallelEnv`."""
    return MAPFParallelEnv(*args, **kwargs)


def raw_env(*args: Any, **kwargs: Any) -> MAPFAECEnv:
    """The native AEC env (its order and bounds checks are built in: the same as :func:`env`)."""
    return MAPFAECEnv(*args, **kwargs)


def env(*args: Any, **kwargs: Any) -> MAPFAECEnv:
    """The AEC MAPF env (same arguments as the parallel env)."""
    return MAPFAECEnv(*args, **kwargs)


def pettingzoo_aec_env(*args: Any, **kwargs: Any):
    """The AEC form this package had before :class:`MAPFAECEnv`: PettingZoo's
    ``parallel_to_aec`` of the parallel env inside ``AssertOutOfBoundsWrapper`` and
    ``OrderEnforcingWrapper`` (same semantics, slower; for tests and benchmarks)."""
    aec = parallel_to_aec(MAPFParallelEnv(*args, **kwargs))
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(aec))


#: env id -> entry point of a factory returning a parallel env.
_REGISTRY: dict[str, str] = {}


def register(env_id: str, entry_point: str | Callable[..., Any]) -> None:
    """Register ``env_id`` ("namespace/Name-vN") for :func:`make`.

    Args:
        env_id: the id; re-registering an id replaces its entry point.
        entry_point: ``"module:attribute"`` naming a callable that returns a parallel env, or the
            callable itself.
    """
    if not isinstance(env_id, str) or "-v" not in env_id:
        raise EnvConfigError(f"expected an env id like 'mapf_env/MAPF-v0', found {env_id!r}")
    if callable(entry_point):
        entry_point = f"{entry_point.__module__}:{entry_point.__qualname__}"
    if ":" not in entry_point:
        raise EnvConfigError(f"expected an entry point 'module:attribute', found {entry_point!r}")
    _REGISTRY[env_id] = entry_point


def registered_envs() -> list[str]:
    """The registered env ids, sorted."""
    return sorted(_REGISTRY)


def _load(entry_point: str) -> Callable[..., Any]:
    module, _, attr = entry_point.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def make(env_id: str, *, aec: bool = False, **kwargs: Any):
    """Build a registered env: the parallel env, or the wrapped AEC env with ``aec=True``.

    >>> env = make("mapf_env/MAPF-v0", map="warehouse-10-20-10-2-1", num_agents=20)  # doctest: +SKIP
    """
    entry = _REGISTRY.get(env_id)
    if entry is None:
        raise EnvConfigError(f"expected a registered env id (one of {registered_envs()}), "
                             f"found {env_id!r}")
    par = _load(entry)(**kwargs)
    if not aec:
        return par
    if isinstance(par, MAPFParallelEnv):
        return MAPFAECEnv(parallel=par)
    out = wrappers.AssertOutOfBoundsWrapper(parallel_to_aec(par))
    return wrappers.OrderEnforcingWrapper(out)


register("mapf_env/MAPF-v0", "mapf_env.envs.parallel:MAPFParallelEnv")
