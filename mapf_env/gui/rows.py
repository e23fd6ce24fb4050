"""What the GUI's table and charts show, as plain data: :class:`RobotRow` and :class:`RunSeries`.

:class:`~mapf_env.gui.session.Session` builds them from its history; the Qt panels
(:mod:`mapf_env.gui.panels`) only display them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mapf_env.render.trajectory import StepCapture

#: Statistics a chart can show per step: key -> axis label.
CHART_METRICS: dict[str, str] = {
    "runtime_s": "planner runtime (s)",
    "sum_of_costs": "sum of costs",
    "hl_generated": "high-level nodes generated",
    "hl_expanded": "high-level nodes expanded",
    "ll_generated": "low-level nodes generated",
    "ll_expanded": "low-level nodes expanded",
}
TABLE_COLUMNS: tuple[str, ...] = (
    "id", "position", "start", "goal", "checkpoints", "step", "last action", "heuristic",
    "bucket")



@dataclass
class RunSeries:
    """Per-step statistics of one run, for the charts (one line per run).

    ``values[metric][k]`` belongs to step ``steps[k]``; NaN where the step had no planner call
    (``runtime_s`` then holds the policy's decision time, so learned and random policies get a
    line too).
    """

    label: str
    steps: list[int] = field(default_factory=list)
    values: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in CHART_METRICS})
    statuses: list[str] = field(default_factory=list)

    def add(self, capture: StepCapture) -> None:
        record = capture.record
        stats = getattr(record, "planner_stats", None)
        self.steps.append(capture.step)
        self.statuses.append(str(getattr(record, "planner_status", "")))
        for key in CHART_METRICS:
            if stats is not None:
                value = float(getattr(stats, key))
                if key == "sum_of_costs" and value < 0:  # no solution this step
                    value = math.nan
            elif key == "runtime_s" and record is not None:
                value = float(record.action_time_s)
            else:
                value = math.nan
            self.values[key].append(value)

    def column(self, metric: str) -> tuple[np.ndarray, np.ndarray]:
        if metric not in CHART_METRICS:
            raise ValueError(f"expected a metric in {list(CHART_METRICS)}, found {metric!r}")
        return np.asarray(self.steps, float), np.asarray(self.values[metric], float)


@dataclass
class RobotRow:
    """One row of the robot table (coordinates as ``(row, col)``)."""

    id: int
    position: tuple[int, int]
    start: tuple[int, int]
    goal: tuple[int, int]
    step: int
    last_action: str
    heuristic: int
    bucket: int
    #: ``(visited, total)`` checkpoints, None when the env has no checkpoint state (yet)
    checkpoints: tuple[int, int] | None = None

    def cells(self) -> tuple[str, ...]:
        """The row as the table shows it (:data:`TABLE_COLUMNS` order)."""
        checkpoints = "" if self.checkpoints is None else "{}/{}".format(*self.checkpoints)
        return (str(self.id), _fmt(self.position), _fmt(self.start), _fmt(self.goal),
                checkpoints, str(self.step), self.last_action, str(self.heuristic),
                str(self.bucket))


def _fmt(cell: tuple[int, int]) -> str:
    return f"({cell[0]},{cell[1]})"


__all__ = ["CHART_METRICS", "TABLE_COLUMNS", "RobotRow", "RunSeries"]
