"""The GUI's state without Qt: the loaded files, the agent selection, the run and its history.

:class:`Session` is what the buttons change and what the views read. It holds no MAPF logic: files
are read by :mod:`mapf_env.maps`, agents selected by :meth:`Scenario.select`, the episode is the
env's (``mapf_env.parallel_env``) driven by a policy (:mod:`mapf_env.policies`) through the
evaluator's :func:`~mapf_env.evaluation.run_episode`, and the history comes from
:class:`~mapf_env.render.trajectory.TrajectoryLog` captures.

Every setter validates first and changes nothing when its input is bad (it raises a
:class:`~mapf_env.errors.MapfEnvError` naming the problem; the window shows it).

Time model: ``history[t]`` is the state after ``t`` steps (``history[0]`` the start); the
*cursor* is the step on display. Stepping back and jumping move the cursor only; new steps are
computed by the episode (one at a time, when the window lets the worker go on), so a replay and a
live run show the same states.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.core.paths import strip_trailing_waits
from mapf_env.core.scenario import Scenario, format_buckets, parse_buckets
from mapf_env.errors import MapfEnvError, PlannerError, ScenarioError
from mapf_env.gui.rows import CHART_METRICS, TABLE_COLUMNS, RobotRow, RunSeries
from mapf_env.render.checkpoints import Checkpoints
from mapf_env.render.scene import headings_between
from mapf_env.render.trajectory import StepCapture, Trajectory
from mapf_env.types import Action

#: Policy choices of the window: label -> spec for :func:`make_policy`.
POLICY_CHOICES: dict[str, str] = {
    "PBS": "pbs",
    "CBS": "cbs",
    "Prioritized (PP)": "pp",
    "PIBT": "pibt",
    "PIBT + guide paths": "pibt:guide=true",
    "LaCAM": "lacam",
    "Learned (shielded)": "learned",
    "Learned in LaCAM": "learned:shield=lacam",
    "Random": "random",
}
REPLAN_CHOICES: tuple[str, ...] = ("every_step", "on_deviation", "once")
def make_policy(spec: str, *, replan: str = "every_step", time_limit: float = 60.0) -> Any:
    """A policy from a GUI spec (:func:`mapf_env.policies.make_policy`: a planner name, ``random``
    or a trained model file), with a fixed seed so that a run can be repeated."""
    from mapf_env.policies import make_policy as _make

    return _make(str(spec).strip(), replan=replan, time_limit=time_limit, seed=0)


class Session:
    """Files, selection, policy settings and the current run (see the module docstring)."""

    def __init__(self) -> None:
        self.grid: GridMap | None = None
        self.map_path: str | None = None
        self.scenario: Scenario | None = None
        self.scenario_path: str | None = None
        self.buckets: list[int] = [0]
        self.bucket_text = "0"
        self.max_agents: int | None = None
        self.policy_spec = "pbs"
        self.policy_label = "PBS"
        self.replan = "every_step"
        self.time_limit = 60.0
        self.max_steps = 256
        #: extra keyword arguments of ``mapf_env.parallel_env`` for every run (e.g. the task
        #: options ``task_mode=``, ``goals=``, ``num_checkpoints=``)
        self.env_options: dict[str, Any] = {}
        self.rows: np.ndarray = np.zeros(0, np.int64)
        self.instance: Instance | None = None
        self.runs: list[RunSeries] = []
        self._run_counter = 0
        self._model_policy: Any = None
        self.clear_history()

    # -- files ------------------------------------------------------------------------------------
    def load_map(self, path: str | os.PathLike) -> GridMap:
        """Read and validate a ``.map`` file; keeps the scenario when its agents still fit."""
        from mapf_env.maps import load_map

        path = Path(path)
        if path.suffix.lower() != ".map":
            raise ScenarioError(f"expected a MovingAI .map file, found {path.name!r}", path=path)
        grid = load_map(path)
        keep_scenario = False
        if self.scenario is not None:
            try:
                rows = self._select(self.scenario, self.buckets, self.max_agents)
                instance = _instance(self.scenario, grid, rows)
                keep_scenario = True
            except MapfEnvError:
                keep_scenario = False
        self.grid, self.map_path = grid, str(path)
        if keep_scenario:
            self.rows, self.instance = rows, instance
        else:
            self.scenario, self.scenario_path = None, None
            self.rows, self.instance = np.zeros(0, np.int64), None
        self.clear_history()
        return grid

    def load_scenario(self, path: str | os.PathLike) -> Scenario:
        """Read a ``.scen`` file and check it against the loaded map (size, cells, selection).

        A bucket selection the new file lacks falls back to the file's first bucket.
        """
        from mapf_env.maps import load_scenario

        path = Path(path)
        if self.grid is None:
            raise ScenarioError("expected a map before the agents file: open a .map file first",
                                path=path)
        if path.suffix.lower() != ".scen":
            raise ScenarioError(f"expected a MovingAI .scen file, found {path.name!r}", path=path)
        scenario = load_scenario(path)
        if scenario.num_agents == 0:
            raise ScenarioError("expected at least one agent row, found none", path=path)
        scenario.check_fits(self.grid, np.zeros(0, np.int64))  # the map size
        buckets = self.buckets
        present = set(scenario.bucket_ids().tolist())
        if not set(buckets) <= present:
            buckets = [int(min(present))]
        rows = self._select(scenario, buckets, self.max_agents)
        instance = _instance(scenario, self.grid, rows)
        self.scenario, self.scenario_path = scenario, str(path)
        self.buckets, self.bucket_text = buckets, format_buckets(buckets)
        self.rows, self.instance = rows, instance
        self.clear_history()
        return scenario

    # -- selection --------------------------------------------------------------------------------
    @staticmethod
    def _select(scenario: Scenario, buckets: Sequence[int], limit: int | None) -> np.ndarray:
        """Rows of the buckets (file order), at most ``limit`` of them (a limit, not a demand)."""
        rows = scenario.select(buckets=buckets)
        return rows if limit is None else rows[: int(limit)]

    def set_buckets(self, text: str) -> list[int]:
        """Select agents by bucket: ``"0"``, ``"0-2,5"``..."""
        buckets = parse_buckets(text)
        if self.scenario is not None:
            rows = self._select(self.scenario, buckets, self.max_agents)
            instance = _instance(self.scenario, self._need_grid(), rows)
            self.rows, self.instance = rows, instance
        self.buckets, self.bucket_text = buckets, format_buckets(buckets)
        self.clear_history()
        return buckets

    def set_max_agents(self, limit: int | None) -> None:
        """At most ``limit`` agents of the selected buckets (None or 0: all of them)."""
        if limit is not None:
            limit = int(limit)
            if limit < 0:
                raise ScenarioError(f"expected a maximum number of agents >= 0, found {limit}")
            limit = limit or None
        if self.scenario is not None:
            rows = self._select(self.scenario, self.buckets, limit)
            instance = _instance(self.scenario, self._need_grid(), rows)
            self.rows, self.instance = rows, instance
        self.max_agents = limit
        self.clear_history()

    def _need_grid(self) -> GridMap:
        if self.grid is None:
            raise ScenarioError("expected a loaded map, found none")
        return self.grid

    # -- policy settings --------------------------------------------------------------------------
    def set_policy(self, spec: str) -> str:
        """A label of :data:`POLICY_CHOICES`, a planner name, ``random`` or a model file path."""
        from mapf_env.policies.factory import policy_choices

        key = POLICY_CHOICES.get(str(spec), str(spec)).strip()
        policy = make_policy(key, replan=self.replan, time_limit=self.time_limit)
        # A named spec may carry options ("learned:shield=lacam", "pibt:lanes=2"); an existing
        # file is a model whatever its name.
        name = key.split(":", 1)[0].lower()
        named = name in policy_choices() and not Path(key).exists()
        # A model is loaded once and reused; named policies are rebuilt per run (fresh state,
        # the current replan mode and time limit).
        self._model_policy = None if named else policy
        self.policy_spec = (name + key[len(name):]) if named else key
        label = next((k for k, v in POLICY_CHOICES.items() if v == self.policy_spec), None)
        self.policy_label = label or (key.upper() if named else Path(key).name)
        self.clear_history()
        return self.policy_label

    def set_replan(self, mode: str) -> None:
        if mode not in REPLAN_CHOICES:
            raise PlannerError(f"expected a replan mode in {list(REPLAN_CHOICES)}, found {mode!r}")
        self.replan = mode
        self.clear_history()

    def set_time_limit(self, seconds: float) -> None:
        seconds = float(seconds)
        if not seconds > 0 or not math.isfinite(seconds):
            raise PlannerError(f"expected a positive time limit in seconds, found {seconds}")
        self.time_limit = seconds
        self.clear_history()

    def set_max_steps(self, steps: int) -> None:
        steps = int(steps)
        if steps < 1:
            raise PlannerError(f"expected at least 1 step per episode, found {steps}")
        self.max_steps = steps
        self.clear_history()

    def set_task_options(self, task_mode: str = "one_shot", goals: str | None = None,
                         num_checkpoints: int = 1) -> dict[str, Any]:
        """Checkpoints for every run (issue 14's env options): ``goals`` ``"random"`` or
        ``"warehouse"`` generates ``num_checkpoints`` goals per robot (the scenario's starts
        stay); ``task_mode="lifelong"`` keeps assigning new ones until *Max. steps*. Generated
        goals come from the env's reset RNG, which the GUI does not seed: each run draws anew."""
        if task_mode not in ("one_shot", "lifelong"):
            raise PlannerError(f"expected a task mode one_shot or lifelong, found {task_mode!r}")
        if goals not in (None, "random", "warehouse"):
            raise PlannerError(f"expected goals None, 'random' or 'warehouse', found {goals!r}")
        k = int(num_checkpoints)
        if k < 1 or (k > 1 and goals is None):
            raise PlannerError(f"expected 1 checkpoint, or >= 1 with generated goals, found {k}")
        if task_mode == "lifelong" and goals is None:
            raise PlannerError("expected generated goals (random or warehouse) for lifelong "
                               "runs: a scenario's one goal per robot would never be followed")
        options: dict[str, Any] = {}
        if task_mode != "one_shot":
            options["task_mode"] = task_mode
        if goals is not None:
            options.update(goals=goals, num_checkpoints=k)
        self.env_options = options
        self.clear_history()
        return options

    # -- a run ------------------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self.instance is not None

    @property
    def num_agents(self) -> int:
        return 0 if self.instance is None else self.instance.num_agents

    def new_policy(self) -> Any:
        """A fresh policy object for one run (runs never share planner state)."""
        if self._model_policy is not None:
            return self._model_policy
        return make_policy(self.policy_spec, replan=self.replan, time_limit=self.time_limit)

    def new_env(self) -> Any:
        """A fresh env of the selection; its reset state is the selection's instance."""
        import mapf_env

        if self.scenario is None or self.grid is None:
            raise ScenarioError("expected a map and an agents file, found "
                                + ("no map" if self.grid is None else "no agents file"))
        return mapf_env.parallel_env(self.grid, self.scenario.subset(self.rows),
                                     max_cycles=self.max_steps, **self.env_options)

    def clear_history(self) -> None:
        """Back to step 0 of the selection (the current run, if any, is over)."""
        inst = getattr(self, "instance", None)
        n = 0 if inst is None else inst.num_agents
        start = np.zeros(n, np.int32) if inst is None else inst.starts.astype(np.int32)
        self.history: list[np.ndarray] = [start]
        self.headings: list[np.ndarray] = [np.zeros(n, np.int8)]
        self.actions: list[np.ndarray] = [np.zeros(n, np.int8)]
        self.arrivals: list[np.ndarray] = [np.zeros(n, np.int32)]
        #: checkpoints per state (``env.unwrapped.task_state()``), None where unknown: before the
        #: run's worker reports its start, or for an env without checkpoints
        self.tasks: list[Checkpoints | None] = [None]
        self.plans: list[np.ndarray | None] = []
        self.captures: list[StepCapture] = []
        self.cursor = 0
        self.done = False
        self.record: Any = None
        self.current_run: RunSeries | None = None

    def begin_run(self) -> RunSeries:
        """Name the run that the next captures belong to (a new chart line)."""
        self._run_counter += 1
        label = f"{self.policy_label} #{self._run_counter}"
        if self._model_policy is None and self.policy_spec != "random" and self.replan != "every_step":
            label += f" ({self.replan})"
        self.current_run = RunSeries(label)
        self.runs.append(self.current_run)
        return self.current_run

    def set_start_tasks(self, tasks: Any) -> None:
        """The checkpoints of the start state (the run's worker reports them after reset)."""
        self.tasks[0] = None if tasks is None else Checkpoints.of(tasks, self.num_agents)

    @property
    def has_sequences(self) -> bool:
        """Whether the robots have more than one goal to show: lifelong, or some robot with
        several checkpoints (else the checkpoints column and squares add nothing)."""
        tasks = next((t for t in self.tasks if t is not None), None)
        return tasks is not None and (tasks.mode == "lifelong"
                                      or tasks.cells.shape[0] > tasks.num_agents)

    def goals(self, step: int | None = None) -> np.ndarray:
        """Each robot's current goal at ``step``: its current checkpoint when known, else the
        scenario's goal."""
        assert self.instance is not None
        tasks = self.tasks[self.cursor if step is None else step]
        return self.instance.goals if tasks is None else tasks.current()

    def add_capture(self, capture: StepCapture) -> None:
        """Append one step of the current run to the history."""
        if capture.step != len(self.captures):
            raise RuntimeError(f"expected step {len(self.captures)}, found step {capture.step}")
        assert self.instance is not None
        before = self.history[-1]
        after = np.asarray(capture.positions, np.int32)
        t = len(self.history)
        tasks = getattr(capture, "tasks", None)
        self.tasks.append(None if tasks is None else Checkpoints.of(tasks, self.num_agents))
        # "at its goal": on its current goal after the step (with checkpoints, a robot that
        # just visited one is not: its current goal moved on)
        at_goal = after == self.goals(t)
        arrived = np.where(at_goal & (before != after), t, self.arrivals[-1])
        arrived = np.where(at_goal, arrived, t)
        self.history.append(after)
        grid = self.instance.grid
        self.headings.append(headings_between(grid, before, after, self.headings[-1]))
        self.actions.append(headings_between(grid, before, after))
        self.arrivals.append(arrived.astype(np.int32))
        self.plans.append(capture.plan)
        self.captures.append(capture)
        if self.current_run is not None:
            self.current_run.add(capture)
        self.done = bool(capture.done)

    def clear_runs(self) -> None:
        """Forget every run's chart data."""
        self.runs = []
        self.current_run = None
        self._run_counter = 0

    # -- views ------------------------------------------------------------------------------------
    @property
    def last_step(self) -> int:
        return len(self.history) - 1

    def set_cursor(self, step: int) -> int:
        step = int(step)
        if not 0 <= step <= self.last_step:
            raise ValueError(f"expected a step in 0..{self.last_step}, found {step}")
        self.cursor = step
        return step

    def positions(self, step: int | None = None) -> np.ndarray:
        return self.history[self.cursor if step is None else step]

    def plan_paths(self, step: int | None = None) -> list[np.ndarray] | None:
        """The plan the policy followed from ``step`` (per robot, without trailing waits).

        At the newest step, whose plan is only made when the next step is computed, this is the
        rest of the previous step's plan (what the robots are following).
        """
        step = self.cursor if step is None else step
        made = self.plans[step] if step < len(self.plans) else None
        before = self.plans[step - 1] if 0 < step == len(self.plans) else None
        if made is not None:
            plan = made
        elif before is not None:
            plan = before[:, 1:]
            if plan.shape[1] == 0 or not np.array_equal(plan[:, 0], self.history[step]):
                return None  # the env did not execute the plan as made: no honest overlay
        else:
            return None
        return [strip_trailing_waits(row) for row in plan]

    def table_rows(self, step: int | None = None) -> list[RobotRow]:
        """The robot table at ``step`` (default: the cursor).

        ``goal``: the robot's current goal (with checkpoints: the current checkpoint);
        ``checkpoints``: ``visited/total`` of its checkpoint sequence (empty while unknown).
        ``step`` column: the robot's cost so far (DESIGN.md) — the step at which it last arrived
        at its current goal if it is there, else the current step; at the end it sums to the SOC.
        ``heuristic``: the single-agent shortest path length (BFS, 4-connected) start -> goal.
        ``last action``: the move the robot made in the step that led here (``wait`` when it did
        not move, whether it chose to wait or the env stopped it).
        """
        if self.instance is None or self.scenario is None:
            return []
        step = self.cursor if step is None else step
        grid = self.instance.grid
        pos = grid.coords(self.history[step])
        starts = grid.coords(self.instance.starts)
        goals = grid.coords(self.goals(step))
        lengths = self.instance.shortest_path_lengths()
        buckets = self.scenario.buckets[self.rows]
        actions = self.actions[step]
        arrivals = self.arrivals[step]
        tasks = self.tasks[step]
        done = None if tasks is None else np.minimum(tasks.cursor, tasks.lengths)
        return [RobotRow(i, tuple(pos[i]), tuple(starts[i]), tuple(goals[i]), int(arrivals[i]),
                         Action(int(actions[i])).name.lower() if step else "",
                         int(lengths[i]), int(buckets[i]),
                         None if tasks is None or done is None
                         else (int(done[i]), int(tasks.lengths[i])))
                for i in range(self.instance.num_agents)]

    def robot_at(self, row: int, col: int, step: int | None = None) -> int | None:
        """The robot on cell ``(row, col)`` at ``step``, else the robot whose current goal it
        is, else a robot with a checkpoint there."""
        if self.instance is None:
            return None
        cell = self.instance.grid.cell_id(row, col)
        hit = np.flatnonzero(self.positions(step) == cell)
        if hit.size:
            return int(hit[0])
        hit = np.flatnonzero(self.goals(step) == cell)
        if hit.size:
            return int(hit[0])
        tasks = self.tasks[self.cursor if step is None else step]
        if tasks is None:
            return None
        hit = np.flatnonzero(tasks.cells == cell)
        return int(tasks.owners()[hit[0]]) if hit.size else None

    def trajectory(self) -> Trajectory:
        """The run so far (for GIF export)."""
        if self.instance is None:
            raise ScenarioError("expected loaded agents, found none")
        plans = tuple(self.plans) if any(p is not None for p in self.plans) else None
        tasks = tuple(self.tasks) if all(t is not None for t in self.tasks) else None
        return Trajectory(self.instance.grid, np.stack(self.history), self.instance.goals, plans,
                          self.current_run.label if self.current_run else "", tasks)

    def summary(self) -> str:
        """One line for the status bar."""
        if self.grid is None:
            return "no map: open a .map file"
        if self.instance is None:
            return f"map {self.grid.name} ({self.grid.width}x{self.grid.height}); open a .scen file"
        at_goal = int((self.history[self.cursor] == self.goals()).sum())
        text = (f"step {self.cursor}/{self.last_step}   {at_goal}/{self.num_agents} robots at "
                f"goal   buckets {self.bucket_text}")
        if self.record is not None:
            r = self.record
            text += (f"   episode {'solved' if r.success else 'not solved'}: SOC {r.sum_of_costs}, "
                     f"makespan {r.makespan}")
        return text


def _instance(scenario: Scenario, grid: GridMap, rows: np.ndarray) -> Instance:
    """The instance of ``rows`` on ``grid`` (validates fit, distinctness, reachability)."""
    if rows.size == 0:
        raise ScenarioError("expected at least one agent in the selection, found none",
                            path=scenario.source)
    sub = scenario.subset(rows)
    return sub.instance(grid)


__all__ = [
    "CHART_METRICS",
    "POLICY_CHOICES",
    "REPLAN_CHOICES",
    "TABLE_COLUMNS",
    "RobotRow",
    "RunSeries",
    "Session",
    "make_policy",
]
