"""The thesis's controller node: robot infos in, an instance to the planner node, actions out.

It is the evaluator's own step loop (:func:`mapf_env.evaluation.run_episode`) run over DDS:

* :class:`RemoteEnv` looks like the env to the evaluator and the expert, but its state is the
  latest ``MapInfo`` and ``RobotInfo`` of the simulation node. ``reset`` waits for a complete step
  (the map and every robot's info with the same cycle ``id`` and ``step``); ``step(actions)``
  publishes one ``RobotAction`` per robot (the move, the turn, and the robot's planned cells from
  its position on) and waits for the next complete step, re-sending the actions when it is late.
  The episode ends when every robot is on its goal (terminated) or after ``max_cycles`` steps
  (truncated), as in the env.
* :class:`~mapf_env.ros2.client.RemotePlanner` sends the ``MAPFInstance`` (the map and the
  robots' own infos, so goals are their first unvisited checkpoints) and waits for the
  ``MAPFSolution``, re-sending when the planner is late.
* an :class:`~mapf_env.policies.ExpertPolicy` around that planner turns each solution into actions
  with the same rules as ``mapf-env run`` (``--replan``, ``--switch``).

So ``mapf-env ros2 controller --out DIR`` writes the records and charts of ``mapf-env run`` for the
episode. What the messages do not carry is recorded as 0: collisions and invalid actions (the
simulation prevents them but has no field to report them).
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import MapfEnvError, MessageError
from mapf_env.ros2 import convert
from mapf_env.ros2 import messages as m
from mapf_env.ros2.client import PlannerClient, RemotePlanner
from mapf_env.ros2.dds import Node, stop_on_signals

log = logging.getLogger("mapf_env.ros2.controller")


class SimTimeout(MapfEnvError):
    """The simulation's infos did not arrive in time."""


class RemoteEnv:
    """The simulation node seen as a PettingZoo ``ParallelEnv`` (module docstring)."""

    def __init__(self, node: Node, *, max_cycles: int = 256, wait_s: float = 60.0,
                 resend_after_s: float = 1.0) -> None:
        self.node = node
        self.max_cycles = int(max_cycles)
        self.wait_s = float(wait_s)
        self.resend_after_s = float(resend_after_s)
        self.map_sub = node.subscription(m.MAP_INFO, m.MapInfo)
        self.robot_subs: list[Any] = []
        self.action_pubs: list[Any] = []
        self.possible_agents: list[str] = []
        self.agents: list[str] = []
        self.policy: Any = None   # for the planned paths in the actions
        self.grid: GridMap | None = None
        self.map_msg: m.MapInfo | None = None
        self.robots: list[m.RobotInfo] = []
        self.cycle = -1
        self.sim_step = 0   # the simulation's step of the current state
        self.num_steps = 0  # steps taken since reset
        self._latest_map: m.MapInfo | None = None
        self._pending: dict[int, m.RobotInfo] = {}

    @property
    def unwrapped(self) -> RemoteEnv:
        return self

    # -- receiving --------------------------------------------------------------------------------
    def _subscribe_robots(self, n: int) -> None:
        while len(self.robot_subs) < n:
            i = len(self.robot_subs)
            self.robot_subs.append(self.node.subscription(m.robot_info_topic(i), m.RobotInfo))
            self.action_pubs.append(self.node.publisher(m.robot_action_topic(i), m.RobotAction))

    def _poll(self) -> None:
        for msg in self.map_sub.take():
            self._latest_map = msg
            self._subscribe_robots(int(msg.number_robots))
        for sub in self.robot_subs:
            for info in sub.take():
                self._pending[int(info.robot_id)] = info

    def _complete(self, cycle: int | None, after_step: int | None) -> bool:
        """Whether the map and all robots' infos of one (cycle, step) are in (``cycle`` None:
        any; ``after_step``: a step later than this one)."""
        mp = self._latest_map
        if mp is None or (cycle is not None and mp.id != cycle):
            return False
        if after_step is not None and mp.step <= after_step:
            return False
        n = int(mp.number_robots)
        if len(self.robot_subs) < n:
            return False
        for i in range(n):
            info = self._pending.get(i)
            if info is None or info.id != mp.id or info.step != mp.step:
                return False
        return True

    def _await_state(self, cycle: int | None, after_step: int | None,
                     resend: Any = None) -> None:
        start = last = time.monotonic()
        while not self._complete(cycle, after_step):
            if self.node.stop.is_set():
                raise KeyboardInterrupt
            now = time.monotonic()
            if now - start > self.wait_s:
                raise SimTimeout(f"expected the simulation's map and robot infos on "
                                 f"{m.MAP_INFO} (domain {self.node.domain_id}), found none "
                                 f"complete after {self.wait_s:g} s")
            if resend is not None and now - last > self.resend_after_s:
                resend()
                last = now
            self.node.wait(0.05)
            self._poll()
        mp = self._latest_map
        assert mp is not None
        n = int(mp.number_robots)
        self.robots = [self._pending[i] for i in range(n)]
        if self.map_msg is None or self.grid is None or mp.size_x != self.map_msg.size_x \
                or mp.size_y != self.map_msg.size_y or not np.array_equal(
                    mp.blocked, self.map_msg.blocked):
            self.grid = convert.grid_of_map_info(mp)
        self.map_msg = mp
        self.cycle = int(mp.id)
        self.sim_step = int(mp.step)

    # -- the env interface ------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        self._await_state(None, None)
        self.possible_agents = [f"agent_{i}" for i in range(len(self.robots))]
        self.agents = list(self.possible_agents)
        self.num_steps = 0
        log.info("cycle %d step %d: %d robots on a %dx%d map", self.cycle, self.sim_step,
                 len(self.robots), self.map_msg.size_x if self.map_msg else 0,
                 self.map_msg.size_y if self.map_msg else 0)
        return dict.fromkeys(self.agents), self._infos()

    # state arrays of the env's interface (possible_agents order), e.g. for the bag recorder
    @property
    def positions(self) -> np.ndarray:
        return self.instance().starts.astype(np.int64)

    @property
    def goals(self) -> np.ndarray:
        return self.instance().goals.astype(np.int64)

    @property
    def headings(self) -> np.ndarray:
        """The env action whose heading each robot's ``theta`` is (0 for theta 0)."""
        theta = np.array([r.position.theta for r in self.robots], dtype=np.float64)
        diff = np.abs(np.angle(np.exp(1j * (theta[:, None] - convert.HEADINGS[None, :]))))
        return np.argmin(diff, axis=1).astype(np.int64)

    def instance(self) -> Instance:
        assert self.grid is not None
        w, h = self.grid.width, self.grid.height
        starts = np.array([convert.cell_of(w, h, r.position, "a robot's position")
                           for r in self.robots], dtype=np.int32)
        goals = np.array([convert.cell_of(w, h, convert.goal_checkpoint(r).position,
                                          "a robot's checkpoint") for r in self.robots],
                         dtype=np.int32)
        return Instance.trusted(self.grid, starts, goals, name=f"ros2 cycle {self.cycle}")

    def instance_message(self, instance: Instance, id: int, step: int) -> m.MAPFInstance:
        """The instance the planner gets: the map and the robots' infos as received."""
        assert self.map_msg is not None
        return convert.instance_message(self.map_msg, self.robots, id=id, step=self.sim_step)

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        msgs = self._action_messages(actions)

        def send() -> None:
            for pub, msg in zip(self.action_pubs, msgs, strict=True):
                pub.publish(msg)

        send()
        self._await_state(self.cycle, self.sim_step, resend=send)
        self.num_steps += 1
        at_goal = self._at_goal()
        done = bool(at_goal.all())
        truncated = not done and self.num_steps >= self.max_cycles
        terms = dict.fromkeys(self.possible_agents, done)
        truncs = dict.fromkeys(self.possible_agents, truncated)
        infos = self._infos(at_goal)
        if done or truncated:
            self.agents = []
        zeros = dict.fromkeys(self.possible_agents, 0.0)
        return dict.fromkeys(self.possible_agents), zeros, terms, truncs, infos

    def close(self) -> None:
        pass

    # -- helpers ----------------------------------------------------------------------------------
    def _at_goal(self) -> np.ndarray:
        inst = self.instance()
        return np.asarray(inst.starts == inst.goals)

    def _infos(self, at_goal: np.ndarray | None = None) -> dict[str, dict[str, Any]]:
        flags = self._at_goal() if at_goal is None else at_goal
        return {a: {"at_goal": bool(flags[i]), "collisions": 0, "invalid_action": 0}
                for i, a in enumerate(self.possible_agents)}

    def _action_messages(self, actions: dict[str, int]) -> list[m.RobotAction]:
        assert self.grid is not None
        plan = getattr(self.policy, "plan", None)
        inst = self.instance()
        msgs = []
        for i, agent in enumerate(self.possible_agents):
            robot = self.robots[i]
            row = plan[i] if plan is not None and plan.shape[0] == len(self.robots) else None
            cells = convert.planned_path(int(inst.starts[i]), row)
            msgs.append(convert.action_message(
                id=self.cycle, step=self.sim_step, robot_id=int(robot.robot_id),
                action=int(actions.get(agent, 0)), heading=float(robot.position.theta),
                path=cells, width=self.grid.width))
        return msgs


def run_controller(args: argparse.Namespace) -> int:
    """``mapf-env ros2 controller``: one episode over DDS; records and charts into ``--out``."""
    from mapf_env.evaluation import plots, run_episode, save_records
    from mapf_env.evaluation.report import episode_table
    from mapf_env.policies import ExpertPolicy

    node = Node("mapf_controller_node", domain_id=args.domain_id, interface=args.interface)
    try:
        with stop_on_signals(node.stop):
            env = RemoteEnv(node, max_cycles=args.max_cycles, wait_s=args.wait_for_sim)
            client = PlannerClient(node, resend_after_s=args.resend_after,
                                   give_up_after_s=args.give_up_after)
            remote = RemotePlanner(client, message_for=env.instance_message)
            policy = ExpertPolicy(remote, replan=args.replan, time_limit=args.time_limit,
                                  switch=args.switch, name="ros2")
            env.policy = policy
            log.info("waiting for a planner node and the simulation on domain %d",
                     args.domain_id)
            if not client.wait_for_planner(args.wait_for_planner):
                if node.stop.is_set():
                    raise KeyboardInterrupt
                raise MessageError(f"expected a planner node on {m.INSTANCE_INFO} (domain "
                                   f"{args.domain_id}), found none after "
                                   f"{args.wait_for_planner:g} s")
            hooks: dict[str, Any] = {}
            bag = None
            runner: Any = policy
            if args.rosbag is not None:
                from mapf_env.ros2.bag import recording

                runner, hooks, bag = recording(args.rosbag, policy, labels={
                    "scenario": args.scenario_label, "selection": "ros2"})
            try:
                record = run_episode(env, runner, scenario=args.scenario_label,
                                     selection="ros2", **hooks)
            finally:
                if bag is not None:
                    bag.close()
    except KeyboardInterrupt:
        log.info("stopped by a signal")
        return 130
    finally:
        node.close()
    record.policy = remote.name
    record.params["planner"] = remote.name
    record.params["transport"] = f"dds domain {args.domain_id}"
    print(episode_table([record]))
    out: Path = args.out
    save_records([record], out, stem="episode")
    charts = list(plots.write_thesis_charts([record], out).values())
    print(f"records and charts written to {out.resolve()}: " + ", ".join(p.name for p in charts))
    return 0
