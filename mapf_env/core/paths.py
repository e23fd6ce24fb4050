"""Paths as cell sequences, and the package's cost definition on them.

An agent's path is a sequence of flat cell ids, one per time step from 0, ending at its goal. Its
cost is the time step at which it reaches its goal for the last time: waits at the goal after that
("trailing waits") are not counted, and an agent that starts on its goal and never leaves costs 0.
Planners, the expert policy's plans, the renderer and the GUI use these two functions; the
independent validator (:mod:`mapf_env.planners.validate`) keeps its own on purpose.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["path_cost", "strip_trailing_waits"]


def path_cost(path: Sequence[int] | np.ndarray) -> int:
    """The time step at which ``path`` reaches its last cell for the last time."""
    last = len(path) - 1
    while last > 0 and path[last - 1] == path[last]:
        last -= 1
    return max(last, 0)


def strip_trailing_waits(path: Sequence[int] | np.ndarray) -> np.ndarray:
    """The path without repeated goal cells at its end (a new int32 array)."""
    path = np.asarray(path, dtype=np.int32)
    return path[: path_cost(path) + 1].copy()
