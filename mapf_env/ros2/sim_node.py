"""The thesis's simulation (model) node and its robot nodes, in one process around the env.

Per step ``t`` of an episode (``cycle`` = the episode's id, ``MapInfo.id``):

1. it publishes ``MapInfo`` (id, step ``t``, the number of robots, the map) on ``/mapf_map_info``
   and one ``RobotInfo`` per robot on ``/mapf_robot_info_<id>`` (position and heading, bucket and
   optimal length from the scenario row, the goal as one checkpoint, ``visited`` while the robot
   stands on it);
2. it collects ``RobotAction`` messages from ``/mapf_robot_action_<id>``; an action counts for
   the step when its ``id`` is the cycle and its ``step`` is ``t`` (others are stale and ignored);
   the latest one per robot wins;
3. once every robot has its action, it executes them all at once through the env's step rule
   (:mod:`mapf_env.envs`: blocked moves become waits, conflicts are resolved), and goes to 1
   with ``t + 1``.

While actions are missing it re-publishes the current state every ``period_s`` seconds (a
controller that started late, or a lost sample, still gets it). The episode ends as the env's does
(every robot on its goal, or ``max_cycles``); the final state is published, and kept re-published
for ``linger_s`` seconds so that the controller sees it, then the next episode starts or the node
exits. A move that is not one of the five actions is logged and executed as a wait.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

import mapf_env
from mapf_env.errors import MessageError
from mapf_env.ros2 import convert
from mapf_env.ros2 import messages as m
from mapf_env.ros2.dds import Node, stop_on_signals

log = logging.getLogger("mapf_env.ros2.sim")


class SimNode:
    """The simulation node (module docstring); map, scenario and selection as ``mapf-env run``."""

    def __init__(self, map: Any, scen: Any, *, agents: int | None = None,
                 buckets: Any = None, max_cycles: int = 256, domain_id: int = 0,
                 interface: str | None = None, period_s: float = 0.5, linger_s: float = 3.0,
                 ) -> None:
        self.env = mapf_env.parallel_env(map, scen, num_agents=agents, buckets=buckets,
                                         max_cycles=max_cycles, observations=False)
        base = self.env.unwrapped
        cfg = base.config
        self.grid = base.grid
        self.n = len(base.possible_agents)
        self.bucket = np.zeros(self.n, dtype=np.int64)
        self.optimal = np.zeros(self.n, dtype=np.float64)
        if cfg.scenario is not None and not cfg.sample_agents:
            rows = cfg.scenario.select(num_agents=agents, buckets=cfg.buckets)
            self.bucket[:] = cfg.scenario.buckets[rows]
            self.optimal[:] = cfg.scenario.optimal_lengths[rows]
        self.period_s = float(period_s)
        self.linger_s = float(linger_s)
        self.node = Node("mapf_model_node", domain_id=domain_id, interface=interface)
        self.map_pub = self.node.publisher(m.MAP_INFO, m.MapInfo)
        self.robot_pubs = [self.node.publisher(m.robot_info_topic(i), m.RobotInfo)
                           for i in range(self.n)]
        self.action_subs = [self.node.subscription(m.robot_action_topic(i), m.RobotAction)
                            for i in range(self.n)]
        self._map_msg = convert.map_info(self.grid, number_robots=self.n)
        self.cycle = 0
        self.episodes_done = 0

    # -- state out --------------------------------------------------------------------------------
    def publish_state(self) -> None:
        base = self.env.unwrapped
        step = base.num_steps
        map_msg = self._map_msg
        map_msg.id, map_msg.step = self.cycle, step
        self.map_pub.publish(map_msg)
        positions, goals, headings = base.positions, base.goals, base.headings
        width = self.grid.width
        for i, pub in enumerate(self.robot_pubs):
            pub.publish(convert.robot_info(
                width, id=self.cycle, step=step, robot_id=i, cell=int(positions[i]),
                goal=int(goals[i]), bucket=int(self.bucket[i]),
                optimal_length=float(self.optimal[i]),
                heading=float(convert.HEADINGS[int(headings[i])])))

    # -- actions in -------------------------------------------------------------------------------
    def collect(self, actions: dict[int, int]) -> None:
        step = self.env.unwrapped.num_steps
        for i, sub in enumerate(self.action_subs):
            for msg in sub.take():
                if msg.id != self.cycle or msg.step != step or msg.robot_id != i:
                    log.debug("ignored action id %d step %d robot %d on %s (now cycle %d "
                              "step %d)", msg.id, msg.step, msg.robot_id, sub.topic, self.cycle,
                              step)
                    continue
                try:
                    actions[i] = convert.action_of_move(msg.move_x, msg.move_y)
                except MessageError as exc:
                    log.error("robot %d step %d: %s; it waits", i, step, exc)
                    actions[i] = 0

    # -- episodes ---------------------------------------------------------------------------------
    def run_episode(self) -> dict[str, Any]:
        """Run one episode over DDS; returns its summary (steps, all on goal)."""
        self.cycle += 1
        self.env.reset()
        agents = self.env.unwrapped.possible_agents
        log.info("cycle %d: %d robots on %s (%dx%d), waiting for actions", self.cycle, self.n,
                 self.grid.name, self.grid.width, self.grid.height)
        self.publish_state()
        last_publish = time.monotonic()
        actions: dict[int, int] = {}
        terminated = False
        while self.env.agents and not self.node.stop.is_set():
            self.node.wait(min(0.1, self.period_s))
            self.collect(actions)
            if len(actions) == self.n:
                _, _, terms, _, _ = self.env.step({agents[i]: a for i, a in actions.items()})
                terminated = bool(terms) and all(terms.values())
                actions = {}
                self.publish_state()
                last_publish = time.monotonic()
            elif time.monotonic() - last_publish >= self.period_s:
                self.publish_state()
                last_publish = time.monotonic()
        steps = self.env.unwrapped.num_steps
        log.info("cycle %d ended after %d steps (%s)", self.cycle, steps,
                 "all robots on their goals" if terminated else "not all on their goals")
        end = time.monotonic() + self.linger_s
        while time.monotonic() < end and not self.node.stop.is_set():
            self.node.wait(min(self.period_s, 0.1))
            for sub in self.action_subs:
                sub.take_raw()
            if time.monotonic() - last_publish >= self.period_s:
                self.publish_state()
                last_publish = time.monotonic()
        self.episodes_done += 1
        return {"cycle": self.cycle, "steps": steps, "terminated": terminated}

    def serve(self, episodes: int = 1) -> int:
        """Run ``episodes`` episodes (0: until SIGINT / SIGTERM); returns the episodes run."""
        with stop_on_signals(self.node.stop):
            while not self.node.stop.is_set() and (episodes == 0 or self.episodes_done < episodes):
                self.run_episode()
        log.info("stopped after %d episode(s)", self.episodes_done)
        return self.episodes_done

    def close(self) -> None:
        self.env.close()
        self.node.close()
