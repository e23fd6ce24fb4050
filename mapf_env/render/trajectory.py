"""What an animation replays: the robots' cells at every step of an episode.

:class:`~mapf_env.evaluation.EpisodeRecord` keeps per-step statistics, not positions.
:class:`TrajectoryLog` collects them on the way through the evaluator's own hooks: it reads
``env.unwrapped.instance()`` in ``on_reset`` and in every ``on_step`` of
:func:`~mapf_env.evaluation.run_episode`::

    log = TrajectoryLog(policy)
    record = run_episode(env, policy, on_reset=log.on_reset, on_step=log.on_step)
    save_animation(log, "episode.gif")

:func:`mapf_env.evaluation.record_episode` does exactly that and returns
``(record, trajectory)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import RenderError
from mapf_env.render.checkpoints import Checkpoints
from mapf_env.types import EnvLike


@dataclass
class StepCapture:
    """One env step as the log saw it.

    Attributes:
        step: index of the step (0 = the transition from the start state).
        positions: ``(n,)`` int32 cells after the step (``possible_agents`` order).
        plan: ``(n, L)`` int32 cells of the policy's plan from the state *before* the step
            (column 0 = that state), None for policies without plans.
        record: the evaluator's :class:`~mapf_env.evaluation.StepRecord` of the step (timings,
            planner status and statistics).
        done: no agent is live after the step.
        tasks: the checkpoints after the step (:class:`~mapf_env.render.checkpoints.Checkpoints`
            of ``env.unwrapped.task_state()``), None for an env without them.
    """

    step: int
    positions: np.ndarray
    plan: np.ndarray | None = None
    record: Any = None
    done: bool = False
    tasks: Checkpoints | None = None


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The robots' cells over an episode.

    Attributes:
        grid: the map.
        positions: ``(T+1, n)`` int32 flat cells; row 0 is the start state, row ``t`` the state
            after ``t`` steps.
        goals: ``(n,)`` int32 goal cells.
        plans: optional, one entry per step ``t < T``: the ``(n, L)`` plan cells from state ``t``
            on (column 0 = state ``t``), or None.
        name: a label.
        tasks: optional, one entry per state (``T + 1``): the checkpoints then
            (:class:`~mapf_env.render.checkpoints.Checkpoints`), drawn in every frame.
    """

    grid: GridMap
    positions: np.ndarray
    goals: np.ndarray
    plans: tuple[np.ndarray | None, ...] | None = None
    name: str = ""
    tasks: tuple[Checkpoints | None, ...] | None = None

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions, dtype=np.int32)
        if positions.ndim == 1:
            positions = positions[None, :]
        goals = np.asarray(self.goals, dtype=np.int32).reshape(-1)
        if positions.ndim != 2 or positions.shape[0] < 1:
            raise RenderError(f"expected positions of shape (T+1, n), found {positions.shape}")
        if positions.shape[1] != goals.shape[0]:
            raise RenderError(f"expected one goal per robot ({positions.shape[1]}), found "
                             f"{goals.shape[0]}")
        cells = self.grid.num_cells
        if positions.size and (positions.min() < 0 or positions.max() >= cells):
            raise RenderError(f"expected cells in 0..{cells - 1}, found positions outside")
        if self.plans is not None and len(self.plans) != positions.shape[0] - 1:
            raise RenderError(f"expected one plan entry per step ({positions.shape[0] - 1}), "
                             f"found {len(self.plans)}")
        if self.tasks is not None and len(self.tasks) != positions.shape[0]:
            raise RenderError(f"expected one task entry per state ({positions.shape[0]}), "
                              f"found {len(self.tasks)}")
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "goals", goals)

    @property
    def num_steps(self) -> int:
        return int(self.positions.shape[0] - 1)

    @property
    def num_agents(self) -> int:
        return int(self.positions.shape[1])

    def frame_count(self, substeps: int) -> int:
        """Frames of an animation with ``substeps`` frames per step: ``num_steps*substeps + 1``."""
        return self.num_steps * int(substeps) + 1


class TrajectoryLog:
    """Positions (and, given the policy, its plans) per step, from ``run_episode``'s hooks.

    Args:
        policy: optional; its ``plan`` (``(n, L)`` cells from the next state on, as
            :class:`~mapf_env.policies.ExpertPolicy` exposes it) is captured at every step.
        on_capture: optional callback, called with each :class:`StepCapture`.
        gate: optional callable run after ``on_reset`` and after every step that leaves live
            agents, i.e. before the policy chooses the next actions; the GUI blocks there until
            the user lets the next step happen.

    Pass ``on_reset=log.on_reset, on_step=log.on_step`` to
    :func:`~mapf_env.evaluation.run_episode`.
    """

    def __init__(self, policy: Any = None, *,
                 on_capture: Callable[[StepCapture], None] | None = None,
                 gate: Callable[[], None] | None = None) -> None:
        self.policy = policy
        self.on_capture = on_capture
        self.gate = gate
        self.captures: list[StepCapture] = []
        self.grid: GridMap | None = None
        self.start_positions: np.ndarray | None = None
        self.goals: np.ndarray | None = None
        self.start_tasks: Checkpoints | None = None

    @staticmethod
    def _tasks(env: EnvLike) -> Checkpoints | None:
        """The env's checkpoints (``task_state()``), copied; None for an env without them."""
        task_state = getattr(env.unwrapped, "task_state", None)
        return None if task_state is None else Checkpoints.of(task_state())

    @staticmethod
    def _cells(env: EnvLike) -> tuple[GridMap, np.ndarray, np.ndarray]:
        instance = env.unwrapped.instance()
        return (instance.grid, np.asarray(instance.starts, np.int32).copy(),
                np.asarray(instance.goals, np.int32).copy())

    def on_reset(self, env: EnvLike) -> None:
        self.grid, self.start_positions, self.goals = self._cells(env)
        self.start_tasks = self._tasks(env)
        self.captures = []
        if self.gate is not None:
            self.gate()

    def on_step(self, env: EnvLike, record: Any = None) -> None:
        if self.start_positions is None:
            raise RuntimeError("expected on_reset before on_step, found none")
        before = self.captures[-1].positions if self.captures else self.start_positions
        _, positions, _ = self._cells(env)
        done = not env.agents
        capture = StepCapture(step=len(self.captures), positions=positions,
                              plan=self._plan_from(before), record=record, done=done,
                              tasks=self._tasks(env))
        self.captures.append(capture)
        if self.on_capture is not None:
            self.on_capture(capture)
        if self.gate is not None and not done:
            self.gate()

    def _plan_from(self, before: np.ndarray) -> np.ndarray | None:
        """The policy's plan with the pre-step state as column 0 (None without a plan)."""
        plan = getattr(self.policy, "plan", None) if self.policy is not None else None
        if plan is None:
            return None
        plan = np.asarray(plan, dtype=np.int32)
        if plan.ndim != 2 or plan.shape[0] != before.shape[0]:
            return None
        return np.concatenate([before[:, None], plan], axis=1)

    def trajectory(self, name: str = "") -> Trajectory:
        """The episode logged so far (raises before ``on_reset``)."""
        if self.grid is None or self.start_positions is None or self.goals is None:
            raise RuntimeError("expected on_reset before trajectory(), found none")
        positions = np.stack([self.start_positions] + [c.positions for c in self.captures])
        plans = tuple(c.plan for c in self.captures)
        tasks = (self.start_tasks, *(c.tasks for c in self.captures))
        return Trajectory(self.grid, positions, self.goals,
                          plans if any(p is not None for p in plans) else None, name,
                          tasks if self.start_tasks is not None else None)


def as_trajectory(source: Any, *, grid: GridMap | None = None,
                  goals: np.ndarray | None = None) -> Trajectory | None:
    """A :class:`Trajectory` from ``source`` when it carries positions, else None.

    Accepted: a Trajectory; a :class:`TrajectoryLog`; any object with a ``trajectory``
    attribute or method returning one; any object with ``positions`` ``(T+1, n)`` (plus ``grid``
    and ``goals`` attributes, or the ``grid=`` / ``goals=`` arguments).
    """
    if isinstance(source, Trajectory):
        return source
    attr = getattr(source, "trajectory", None)
    if attr is not None:
        value = attr() if callable(attr) else attr
        if isinstance(value, Trajectory):
            return value
    positions = getattr(source, "positions", None)
    if positions is not None:
        grid = grid if grid is not None else getattr(source, "grid", None)
        goals = goals if goals is not None else getattr(source, "goals", None)
        if grid is None or goals is None:
            raise RenderError("expected grid= and goals= for a record that carries positions "
                             "but no map, found none")
        return Trajectory(grid, np.asarray(positions), np.asarray(goals))
    return None


__all__ = ["StepCapture", "Trajectory", "TrajectoryLog", "as_trajectory"]
