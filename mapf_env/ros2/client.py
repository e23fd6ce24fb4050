"""The controller's side of the planner topics: send a ``MAPFInstance``, wait for its
``MAPFSolution``, re-send when it is late.

:class:`RemotePlanner` is a planner (``solve(instance, *, time_limit, seed) -> PlanResult``) whose
search runs in a planner node, so :class:`~mapf_env.policies.ExpertPolicy` and the evaluator use
it unchanged. Request ids: a random 32-bit prefix per client and a counter, so two controllers on
one domain do not take each other's answers; a solution is matched by ``id`` and ``step``.
A request is re-sent (same payload, so the planner node answers it from memory) every
``resend_after_s`` seconds without an answer, and given up after ``give_up_after_s``: the call then
returns status ``"timeout"`` with ``stats.extra["wire"] = "no answer"``.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Callable
from dataclasses import dataclass

from mapf_env.core.instance import Instance
from mapf_env.errors import MessageError
from mapf_env.planners.base import PlannerStats, PlanResult
from mapf_env.ros2 import cdr, convert
from mapf_env.ros2 import messages as m
from mapf_env.ros2.dds import Node

log = logging.getLogger("mapf_env.ros2.client")


@dataclass
class Exchange:
    """One request: the solution (None if none came), when it was first sent and answered
    (``time.perf_counter``), and how often it was sent."""

    solution: m.MAPFSolution | None
    sent_at: float
    answered_at: float
    sends: int

    @property
    def round_trip_s(self) -> float:
        return self.answered_at - self.sent_at


class PlannerClient:
    """Publish instances and collect their solutions over one node."""

    def __init__(self, node: Node, *, resend_after_s: float = 5.0,
                 give_up_after_s: float = 120.0) -> None:
        self.node = node
        self.instances = node.publisher(m.INSTANCE_INFO, m.MAPFInstance)
        self.solutions = node.subscription(m.INSTANCE_SOLUTION, m.MAPFSolution)
        self.resend_after_s = float(resend_after_s)
        self.give_up_after_s = float(give_up_after_s)
        self._prefix = random.getrandbits(31) << 32
        self._counter = 0

    def next_id(self) -> int:
        self._counter += 1
        return self._prefix + self._counter

    def wait_for_planner(self, timeout_s: float = 30.0) -> bool:
        """Wait until a planner node's reader and writer are discovered."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not self.node.stop.is_set():
            if self.instances.matched and self.solutions.matched:
                return True
            self.node.wait(0.02)
        return False

    def request(self, msg: m.MAPFInstance) -> Exchange:
        """Send ``msg`` (its ``id`` should come from :meth:`next_id`) and wait for its answer."""
        payload = cdr.encode(msg)
        sent_at = time.perf_counter()
        self.instances.publish_raw(payload)
        sends, last_send = 1, sent_at
        while not self.node.stop.is_set():
            now = time.perf_counter()
            if now - sent_at >= self.give_up_after_s:
                break
            if now - last_send >= self.resend_after_s:
                log.warning("no answer to instance id %d step %d after %.1f s: re-sending",
                            msg.id, msg.step, now - sent_at)
                self.instances.publish_raw(payload)
                sends, last_send = sends + 1, now
            self.node.wait(min(0.1, self.resend_after_s))
            for solution in self.solutions.take():
                if solution.id == msg.id and solution.step == msg.step:
                    return Exchange(solution, sent_at, time.perf_counter(), sends)
        return Exchange(None, sent_at, time.perf_counter(), sends)


class RemotePlanner:
    """A planner whose search runs in a planner node (module docstring).

    Args:
        client: the :class:`PlannerClient`.
        message_for: builds the ``MAPFInstance`` of an instance with a given id and step; the
            controller forwards the robots' own infos. Default: rows as robot ids 0..n-1, each
            goal as one unvisited checkpoint.
    """

    def __init__(self, client: PlannerClient,
                 message_for: Callable[[Instance, int, int], m.MAPFInstance] | None = None,
                 ) -> None:
        self.client = client
        self.message_for = message_for or default_instance_message
        self.name = "remote"
        self.step = 0
        self.last_exchange: Exchange | None = None

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        msg = self.message_for(instance, self.client.next_id(), self.step)
        exchange = self.client.request(msg)
        self.last_exchange = exchange
        if exchange.solution is None:
            stats = PlannerStats(algorithm=self.name, runtime_s=exchange.round_trip_s)
            stats.extra["wire"] = "no answer"
            log.error("planner gave no answer to step %d after %d send(s)", self.step,
                      exchange.sends)
            return PlanResult("timeout", [], stats)
        solution = exchange.solution
        if solution.name_algorithm:
            self.name = solution.name_algorithm
        ids = [int(r.robot_id) for r in msg.robots]
        try:
            return convert.result_of_solution(solution, instance, ids)
        except MessageError as exc:
            log.error("unusable solution for step %d: %s", self.step, exc)
            stats = convert.stats_of_statistic_info(solution.statistics)
            stats.extra["wire"] = f"bad solution: {exc}"
            return PlanResult("timeout", [], stats)


_MAP_CACHE: dict[int, tuple[object, m.MapInfo]] = {}


def default_instance_message(instance: Instance, id: int, step: int) -> m.MAPFInstance:
    grid = instance.grid
    cached = _MAP_CACHE.get(id_of(grid))
    if cached is None or cached[0] is not grid:
        cached = (grid, convert.map_info(grid))
        _MAP_CACHE[id_of(grid)] = cached
    map_msg = cached[1]
    map_msg = m.MapInfo(id=id, step=step, number_robots=instance.num_agents,
                        size_x=map_msg.size_x, size_y=map_msg.size_y, blocked=map_msg.blocked)
    robots = [convert.robot_info(grid.width, id=id, step=step, robot_id=i, cell=int(s),
                                 goal=int(g))
              for i, (s, g) in enumerate(zip(instance.starts, instance.goals, strict=True))]
    return convert.instance_message(map_msg, robots, id=id, step=step)


def id_of(obj: object) -> int:
    return id(obj)
