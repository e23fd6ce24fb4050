"""The planner contract: ``solve(instance, *, time_limit, seed) -> PlanResult``.

Cost definition (used everywhere in the package): an agent's cost is the time step at which it
reaches its goal for the last time and stays there, i.e. ``len(path) - 1`` for a path without
trailing waits; an agent that starts on its goal and never leaves costs 0. Sum of costs (SOC) is
the sum over agents; makespan is the largest cost.
"""

from __future__ import annotations

import importlib
import inspect
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.core.paths import path_cost, strip_trailing_waits  # noqa: F401 (re-exported)
from mapf_env.errors import PlannerError

Status = Literal["solved", "timeout", "infeasible", "node_limit"]
STATUSES: tuple[str, ...] = ("solved", "timeout", "infeasible", "node_limit")


@dataclass
class PlannerStats:
    """Statistics of one planner call (the source thesis's ``StatisticInfo`` fields and more).

    Attributes:
        algorithm: planner name (``"cbs"``, ``"pbs"``, ``"pp"``...).
        runtime_s: wall time of the call (``time.perf_counter``).
        sum_of_costs: SOC of the returned paths (-1 when no solution).
        makespan: largest per-agent cost (-1 when no solution).
        hl_generated, hl_expanded: high-level nodes (constraint-tree / priority-tree nodes,
            or one per agent ordering attempt for prioritized planning).
        ll_generated, ll_expanded: low-level search nodes summed over all low-level calls.
        ll_calls: number of low-level searches.
        lower_bound: best proven lower bound on the optimal SOC, where the planner has one.
        phase_s: seconds per named phase (e.g. ``{"path_finding": ..., "conflicts": ...}``).
        extra: planner-specific counters.
    """

    algorithm: str
    runtime_s: float = 0.0
    sum_of_costs: int = -1
    makespan: int = -1
    hl_generated: int = 0
    hl_expanded: int = 0
    ll_generated: int = 0
    ll_expanded: int = 0
    ll_calls: int = 0
    lower_bound: int = -1
    phase_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlannerStats:
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        return cls(**known)


@dataclass
class PlanResult:
    """What a planner returns.

    Attributes:
        status: ``"solved"``, ``"timeout"``, ``"infeasible"`` or ``"node_limit"`` (the search
            hit its node budget). ``"infeasible"`` means the planner's search space is exhausted:
            a proof that no solution exists for complete planners (CBS), but only "no solution
            in the priority space" for the incomplete PBS and prioritized planning
            (``stats.extra["proof"]`` says which).
        paths: one int32 array of flat cell ids per agent, ``paths[i][0]`` the start and
            ``paths[i][-1]`` the goal, no trailing waits; empty list unless solved.
        stats: the call's statistics.
    """

    status: Status
    paths: list[np.ndarray]
    stats: PlannerStats

    @property
    def solved(self) -> bool:
        return self.status == "solved"


@runtime_checkable
class Planner(Protocol):
    """Anything with a ``name`` and a ``solve`` method of this signature is a planner."""

    name: str

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult: ...


def path_costs(paths: list[np.ndarray]) -> np.ndarray:
    """Per-agent cost of goal-terminated paths (trailing waits at the goal are not counted)."""
    return np.array([path_cost(p) for p in paths], dtype=np.int64)


_CANCEL = threading.local()


@contextmanager
def cancel_scope(event: threading.Event) -> Iterator[threading.Event]:
    """Within this block, on this thread, every new :class:`Deadline` also expires once ``event``
    is set, so a running planner call ends with status ``"timeout"`` the next time its search
    checks the deadline. (The GUI abandons a long call this way when the user resets.)"""
    previous = getattr(_CANCEL, "event", None)
    _CANCEL.event = event
    try:
        yield event
    finally:
        _CANCEL.event = previous


class Deadline:
    """A monotonic time budget (``time.perf_counter``), cut short by :func:`cancel_scope`."""

    __slots__ = ("start", "limit", "end", "cancel")

    def __init__(self, time_limit: float) -> None:
        self.start = time.perf_counter()
        self.limit = float(time_limit)
        self.end = self.start + self.limit
        self.cancel: threading.Event | None = getattr(_CANCEL, "event", None)

    @classmethod
    def until(cls, end: float) -> Deadline:
        """The deadline that expires at the absolute ``time.perf_counter()`` value ``end``."""
        return cls(end - time.perf_counter())

    def expired(self) -> bool:
        if self.cancel is not None and self.cancel.is_set():
            return True
        return time.perf_counter() >= self.end

    def remaining(self) -> float:
        return max(0.0, self.end - time.perf_counter())

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


# ---------------------------------------------------------------------------------------------
# registry (entry-point strings keep imports cheap, as Gymnasium's registry does)
# ---------------------------------------------------------------------------------------------
_REGISTRY: dict[str, str] = {}


def register_planner(name: str, entry_point: str) -> None:
    """Register ``"module:Class"`` under ``name`` (lower case)."""
    _REGISTRY[name.lower()] = entry_point


def available_planners() -> list[str]:
    """Names accepted by :func:`make_planner`."""
    return sorted(_REGISTRY)


def make_planner(name: str, **options: Any) -> Planner:
    """Build a registered planner by name with keyword options.

    Raises:
        PlannerError: unknown name, or an option the planner does not take.
    """
    key = str(name).lower()
    if key not in _REGISTRY:
        raise PlannerError(f"expected a planner name in {available_planners()}, found {name!r}")
    module_name, class_name = _REGISTRY[key].split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    accepted = planner_options(cls)
    unknown = sorted(set(options) - set(accepted)) if accepted is not None else []
    if unknown:  # a typo must not surface as a TypeError deep in the constructor
        raise PlannerError(f"expected options of planner {key!r} among {accepted}, "
                           f"found {unknown}")
    return cls(**options)


def planner_options(cls: type) -> list[str] | None:
    """The keyword options a planner class's constructor takes; None when it takes
    ``**kwargs`` (anything goes)."""
    params = inspect.signature(cls).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return None
    return sorted(p.name for p in params
                  if p.kind in (inspect.Parameter.KEYWORD_ONLY,
                                inspect.Parameter.POSITIONAL_OR_KEYWORD))
