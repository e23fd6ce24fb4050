"""Built-in MAPF planners. They take an :class:`~mapf_env.core.instance.Instance` and never import
the env.

>>> from mapf_env.planners import make_planner
>>> result = make_planner("pbs").solve(instance, time_limit=60.0)   # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

from mapf_env.core.paths import strip_trailing_waits
from mapf_env.planners.base import (
    STATUSES,
    Deadline,
    Planner,
    PlannerStats,
    PlanResult,
    available_planners,
    make_planner,
    path_costs,
    register_planner,
)

register_planner("cbs", "mapf_env.planners.cbs:CBS")
register_planner("eecbs", "mapf_env.planners.cbs.eecbs:EECBS")
register_planner("pbs", "mapf_env.planners.pbs:PBS")
register_planner("pp", "mapf_env.planners.pp:PrioritizedPlanner")
register_planner("pibt", "mapf_env.planners.pibt_planner:PIBTPlanner")
register_planner("lacam", "mapf_env.planners.lacam:LaCAM")
register_planner("rhcr", "mapf_env.planners.rhcr:RHCR")

# Heavy modules (numba kernels) load on first use.
_LAZY = {
    "CBS": "mapf_env.planners.cbs",
    "EECBS": "mapf_env.planners.cbs.eecbs",
    "PBS": "mapf_env.planners.pbs",
    "PrioritizedPlanner": "mapf_env.planners.pp",
    "PIBTPlanner": "mapf_env.planners.pibt_planner",
    "LaCAM": "mapf_env.planners.lacam",
    "validate_solution": "mapf_env.planners.validate",
    "sum_of_costs": "mapf_env.planners.validate",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mapf_env.planners' has no attribute {name!r}")


__all__ = [
    "CBS",
    "EECBS",
    "LaCAM",
    "PBS",
    "PIBTPlanner",
    "STATUSES",
    "Deadline",
    "PlanResult",
    "Planner",
    "PlannerStats",
    "PrioritizedPlanner",
    "available_planners",
    "make_planner",
    "path_costs",
    "register_planner",
    "strip_trailing_waits",
    "sum_of_costs",
    "validate_solution",
]
