"""Episodes as rosbag2 files (MCAP storage) with the thesis's topics, and back to records.

:class:`EpisodeBagRecorder` hooks into :func:`mapf_env.evaluation.run_episode` (``on_reset``,
``on_step``) and wraps the policy's planner to see each call. For each step ``t`` it writes what
the thesis's nodes would have said on the wire:

* ``/mapf_map_info`` (``MapInfo``, ``id`` 1, step ``t``) and ``/mapf_robot_info_<id>`` for every
  robot: the state before the step (and once more after the last step);
* ``/mapf_instance_info`` and ``/mapf_instance_solution`` when the planner was called in that
  step (same ``id`` = ``t + 1`` and step ``t``; an unsolved call has no paths);
* ``/mapf_robot_action_<id>``: each robot's action and its planned cells.

Timestamps are wall-clock nanoseconds, strictly increasing in write order. The bag's metadata
(``custom_data``) holds the episode's labels (policy, map, scenario, selection). The message
definitions are the shipped ``.msg`` texts, so rosbags, ``ros2 bag`` and Foxglove decode the file.

:func:`read_episode` reads such a bag back into an :class:`~mapf_env.evaluation.EpisodeRecord`:
the per-robot costs and SOC from the recorded robot positions (DESIGN.md's definition), the
per-step planner statistics from the solutions. Wall times other than the planners' runtimes are
not in the bag and read back as 0.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from mapf_env.errors import MessageError
from mapf_env.evaluation.records import EpisodeRecord, StepRecord
from mapf_env.planners.base import PlanResult
from mapf_env.ros2 import cdr, convert, interfaces
from mapf_env.ros2 import messages as m

CYCLE = 1


def typestore() -> Any:
    """A rosbags type store that knows the ``mapf_interfaces`` messages (from the .msg texts)."""
    store = get_typestore(Stores.EMPTY)
    for name in interfaces.MESSAGE_NAMES:
        store.register(get_types_from_msg(interfaces.msg_text(name),
                                          interfaces.ros_type_name(name)))
    return store


class _RecordingPlanner:
    """Delegates to a planner and remembers the instance and result of its latest call."""

    def __init__(self, planner: Any) -> None:
        self._planner = planner
        self.calls: list[tuple[Any, PlanResult]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._planner, name)

    def solve(self, instance: Any, **kwargs: Any) -> PlanResult:
        result = self._planner.solve(instance, **kwargs)
        self.calls.append((instance, result))
        return result


class _RecordingPolicy:
    """Delegates to a policy and remembers the actions of its latest ``act``."""

    def __init__(self, policy: Any) -> None:
        self._policy = policy
        self.last_actions: dict[str, int] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)

    def reset(self, env: Any, seed: int | None = None) -> None:
        from mapf_env.policies.base import reset_policy

        reset_policy(self._policy, env, seed)

    def act(self, env: Any, observations: Any) -> dict[str, int]:
        self.last_actions = self._policy.act(env, observations)
        return self.last_actions


class EpisodeBagRecorder:
    """Write one episode to a rosbag2 folder ``path`` (module docstring).

    Use :attr:`policy` (the wrapped policy) in ``run_episode`` with ``on_reset=recorder.on_reset``
    and ``on_step=recorder.on_step``; :meth:`close` finishes the file.
    """

    def __init__(self, path: str | Path, policy: Any, *, labels: dict[str, str] | None = None,
                 ) -> None:
        self.path = Path(path)
        self.store = typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        for key, value in (labels or {}).items():
            self.writer.set_custom_data(f"mapf_env.{key}", str(value))
        self._connections: dict[str, Any] = {}
        self._last_ts = 0
        self.planner = None
        if hasattr(policy, "planner"):
            self.planner = _RecordingPlanner(policy.planner)
            policy.planner = self.planner
        self.policy = _RecordingPolicy(policy)
        self._map_msg: m.MapInfo | None = None
        self._state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._step = 0

    # -- writing ----------------------------------------------------------------------------------
    def _write(self, topic: str, msg: Any) -> None:
        conn = self._connections.get(topic)
        if conn is None:
            name = type(msg).__name__
            conn = self.writer.add_connection(topic, interfaces.ros_type_name(name),
                                              typestore=self.store)
            self._connections[topic] = conn
        ts = max(time.time_ns(), self._last_ts + 1)
        self._last_ts = ts
        self.writer.write(conn, ts, cdr.encode(msg))

    def _snapshot(self, env: Any) -> None:
        base = env.unwrapped
        self._state = (base.positions, base.goals, base.headings)

    def _robot_infos(self, grid: Any, step: int) -> list[m.RobotInfo]:
        assert self._state is not None
        positions, goals, headings = self._state
        return [convert.robot_info(grid.width, id=CYCLE, step=step, robot_id=i,
                                   cell=int(positions[i]), goal=int(goals[i]),
                                   heading=float(convert.HEADINGS[int(headings[i])]))
                for i in range(positions.shape[0])]

    def _write_state(self, grid: Any, step: int) -> list[m.RobotInfo]:
        if self._map_msg is None:
            self._map_msg = convert.map_info(grid, id=CYCLE)
        self._map_msg.step = step
        self._map_msg.number_robots = int(self._state[0].shape[0]) if self._state else 0
        self._write(m.MAP_INFO, self._map_msg)
        robots = self._robot_infos(grid, step)
        for robot in robots:
            self._write(m.robot_info_topic(robot.robot_id), robot)
        return robots

    # -- run_episode hooks ------------------------------------------------------------------------
    def on_reset(self, env: Any) -> None:
        self._snapshot(env)
        self._step = 0
        if self.planner is not None:
            self.planner.calls.clear()

    def on_step(self, env: Any, record: StepRecord) -> None:
        base = env.unwrapped
        grid = base.grid
        t = self._step
        robots = self._write_state(grid, t)
        if self.planner is not None and self.planner.calls:
            instance, result = self.planner.calls[-1]
            self.planner.calls.clear()
            assert self._map_msg is not None
            msg = convert.instance_message(self._map_msg, robots, id=t + 1, step=t)
            self._write(m.INSTANCE_INFO, msg)
            decoded = convert.DecodedInstance(instance, np.arange(instance.num_agents), t + 1, t)
            name = str(result.stats.algorithm)
            self._write(m.INSTANCE_SOLUTION, convert.solution_message(result, decoded, name))
        plan = getattr(self.policy, "plan", None)
        agents = list(base.possible_agents)
        positions = self._state[0] if self._state is not None else base.positions
        for i, agent in enumerate(agents):
            row = plan[i] if plan is not None and plan.shape[0] == len(agents) else None
            cells = convert.planned_path(int(positions[i]), row)
            robot = robots[i]
            self._write(m.robot_action_topic(i), convert.action_message(
                id=CYCLE, step=t, robot_id=i, action=int(self.policy.last_actions.get(agent, 0)),
                heading=float(robot.position.theta), path=cells, width=grid.width))
        self._snapshot(env)
        self._step = t + 1

    def close(self) -> None:
        """Write the final state and finish the file."""
        if self._state is not None and self._map_msg is not None:
            self._write_state(self._map_msg_grid(), self._step)
        self.writer.close()

    def _map_msg_grid(self) -> Any:
        assert self._map_msg is not None
        return convert.grid_of_map_info(self._map_msg)


def recording(path: str | Path, policy: Any, hooks: dict[str, Any] | None = None,
              labels: dict[str, Any] | None = None,
              ) -> tuple[Any, dict[str, Any], EpisodeBagRecorder]:
    """A recorder for ``run_episode``: ``(policy to run, hooks, recorder)``; existing hooks
    (``on_reset`` / ``on_step``) still run, before the recorder's. Call ``recorder.close()``."""
    from mapf_env.errors import MapfEnvError

    if Path(path).exists():
        raise MapfEnvError(f"expected --rosbag to name a new folder, found existing {path}")
    recorder = EpisodeBagRecorder(path, policy, labels={k: str(v) for k, v in (labels or {}).items()})
    hooks = dict(hooks or {})
    combined: dict[str, Any] = {}
    for name in ("on_reset", "on_step"):
        first, ours = hooks.get(name), getattr(recorder, name)

        def both(*args: Any, _first: Any = first, _ours: Any = ours) -> None:
            if _first is not None:
                _first(*args)
            _ours(*args)

        combined[name] = both
    return recorder.policy, combined, recorder


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------
def read_messages(path: str | Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of a bag by topic: ``(timestamp_ns, message)`` in file order (decoded with
    :mod:`mapf_env.ros2.cdr`)."""
    by_name = {interfaces.ros_type_name(n): m.MESSAGES[n] for n in interfaces.MESSAGE_NAMES}
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with Reader(Path(path)) as reader:
        for conn, ts, raw in reader.messages():
            cls = by_name.get(conn.msgtype)
            if cls is None:
                continue
            out[conn.topic].append((ts, cdr.decode(cls, raw)))
    return dict(out)


def read_episode(path: str | Path) -> EpisodeRecord:
    """The :class:`EpisodeRecord` of a bag written by :class:`EpisodeBagRecorder` (module
    docstring)."""
    topics = read_messages(path)
    maps = [msg for _, msg in topics.get(m.MAP_INFO, [])]
    if not maps:
        raise MessageError(f"{path}: expected {m.MAP_INFO} messages, found none")
    n = int(maps[0].number_robots)
    num_steps = max(int(mp.step) for mp in maps)
    positions = np.zeros((num_steps + 1, n), dtype=np.int64)
    goals = np.zeros(n, dtype=np.int64)
    width = int(maps[0].size_x)
    for i in range(n):
        infos = topics.get(m.robot_info_topic(i), [])
        for _, info in infos:
            positions[int(info.step), i] = int(info.position.pos_y) * width + int(info.position.pos_x)
        if not infos:
            raise MessageError(f"{path}: expected {m.robot_info_topic(i)}, found no messages")
        goal = convert.goal_checkpoint(infos[-1][1]).position
        goals[i] = int(goal.pos_y) * width + int(goal.pos_x)
    at_goal = positions == goals[None, :]
    costs = np.where(at_goal[-1], _arrivals(at_goal), num_steps)
    solutions = {int(s.step): s for _, s in topics.get(m.INSTANCE_SOLUTION, [])}
    steps = []
    for t in range(num_steps):
        step = StepRecord(step=t, action_time_s=0.0, agents_at_goal=int(at_goal[t + 1].sum()))
        solution = solutions.get(t)
        if solution is not None:
            stats = convert.stats_of_statistic_info(solution.statistics)
            step.planner_called = True
            step.planner_status = "solved" if solution.paths else "timeout"
            step.failure = "" if solution.paths else "timeout"
            step.planner_stats = stats
            step.planner_wall_s = stats.runtime_s
        steps.append(step)
    labels = _custom_data(path)
    names = {s.name_algorithm for s in solutions.values() if s.name_algorithm}
    return EpisodeRecord(
        policy=labels.get("policy") or (names.pop() if len(names) == 1 else "unknown"),
        map_name=labels.get("map", ""), scenario=labels.get("scenario", ""), num_agents=n,
        selection=labels.get("selection", ""), success=bool(at_goal[-1].all()),
        sum_of_costs=int(costs.sum()), makespan=int(costs.max()) if n else 0,
        num_steps=num_steps, terminated=bool(at_goal[-1].all()),
        planner_time_s=float(sum(s.planner_wall_s for s in steps)),
        planner_calls=sum(s.planner_called for s in steps),
        planner_failures=sum(bool(s.failure) for s in steps),
        agent_costs=[int(c) for c in costs], steps=steps,
        params={"source": str(path)})


def _arrivals(at_goal: np.ndarray) -> np.ndarray:
    """Per robot, the first step from which it stays on its goal to the end (``at_goal``:
    ``(steps + 1, robots)``)."""
    t_last = at_goal.shape[0] - 1
    arrival = np.zeros(at_goal.shape[1], dtype=np.int64)
    for i in range(at_goal.shape[1]):
        off = np.flatnonzero(~at_goal[:, i])
        arrival[i] = 0 if off.size == 0 else min(int(off[-1]) + 1, t_last)
    return arrival


def _custom_data(path: str | Path) -> dict[str, str]:
    from ruamel.yaml import YAML  # type: ignore[import-not-found]  # rosbags's YAML library

    meta = YAML(typ="safe").load((Path(path) / "metadata.yaml").read_text(encoding="utf-8"))
    data = dict((meta or {}).get("rosbag2_bagfile_information", {}).get("custom_data") or {})
    return {k.removeprefix("mapf_env."): v for k, v in data.items()}
