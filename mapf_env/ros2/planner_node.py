"""The thesis's planner node: ``MAPFInstance`` on ``/mapf_instance_info`` in, ``MAPFSolution`` on
``/mapf_instance_solution`` out.

For each instance the node answers once, with the instance's ``id`` and ``step``:

* solved: one ``PathInfo`` per robot (``robot_id`` from the instance, ``step`` the instance's
  step, the cells from the robot's position to its goal), and ``StatisticInfo`` from the
  planner's :class:`~mapf_env.planners.base.PlannerStats` (``sum_of_cost``, ``runtime`` in
  seconds, high- and low-level generated / expanded nodes, the algorithm's name);
* not solved (timeout, infeasible, node limit): an empty ``paths`` list with
  ``name_algorithm`` and the statistics, since the messages have no status field; the reason is
  logged.

Goals are each robot's first unvisited checkpoint (:mod:`mapf_env.ros2.convert`). A message that
does not decode or does not describe a valid instance (a robot off the map or on a blocked cell,
duplicate robot ids, no checkpoints, blocked cells outside ``size_x`` x ``size_y``, a truncated or
garbage payload) is logged as an error and gets no answer; the node serves the next one.

A re-sent instance (the same payload as one answered recently; the controller re-sends when an
answer is late) is answered again from memory, without planning it a second time.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections import OrderedDict

from mapf_env.errors import MessageError
from mapf_env.planners.base import PlanResult, make_planner
from mapf_env.policies.factory import parse_planner_spec
from mapf_env.ros2 import cdr, convert
from mapf_env.ros2 import messages as m
from mapf_env.ros2.dds import Node, stop_on_signals

log = logging.getLogger("mapf_env.ros2.planner")
_REMEMBERED = 8   # answers kept for re-sent instances


class PlannerNode:
    """Serve ``MAPFInstance`` messages with one planner (module docstring).

    Args:
        planner: a planner spec (``"pbs"``, ``"cbs:heuristic=wdg"``; see ``mapf-env run``).
        time_limit: seconds per planner call.
        seed: passed to every planner call.
        domain_id, interface: see :class:`~mapf_env.ros2.dds.Node`.
        warmup: compile the planner before joining the domain, so that a controller that
            discovers the node is answered at once
            (:func:`mapf_env.evaluation.warmup.warm_up`).
    """

    def __init__(self, planner: str = "pbs", *, time_limit: float = 60.0, seed: int | None = None,
                 domain_id: int = 0, interface: str | None = None, warmup: bool = False) -> None:
        name, options = parse_planner_spec(planner)
        self.planner = make_planner(name, **options)
        if warmup:   # the package's one warm-up, on its tiny map
            from mapf_env.evaluation.warmup import warm_up
            from mapf_env.policies import ExpertPolicy

            warm_up([ExpertPolicy(self.planner, time_limit=10.0)], num_agents=2,
                    step_agents=None, max_cycles=16)
        self.algorithm = str(getattr(self.planner, "name", name))
        self.time_limit = float(time_limit)
        self.seed = seed
        self.node = Node(f"mapf_planner_{name}_node", domain_id=domain_id, interface=interface)
        self.instances = self.node.subscription(m.INSTANCE_INFO, m.MAPFInstance)
        self.solutions = self.node.publisher(m.INSTANCE_SOLUTION, m.MAPFSolution)
        self._answers: OrderedDict[bytes, bytes] = OrderedDict()
        self.served = 0
        self.rejected = 0

    # -- one message ------------------------------------------------------------------------------
    def answer(self, payload: bytes) -> bytes | None:
        """The CDR payload of the solution to one instance payload, None for a bad message."""
        key = hashlib.blake2b(payload, digest_size=16).digest()
        cached = self._answers.get(key)
        if cached is not None:
            log.info("re-sent instance: answering again from memory")
            return cached
        t0 = time.perf_counter()
        try:
            msg = cdr.decode(m.MAPFInstance, payload)
            t1 = time.perf_counter()
            decoded = convert.instance_of_message(msg)
        except MessageError as exc:
            self.rejected += 1
            log.error("rejected an instance (%d bytes): %s", len(payload), exc)
            return None
        t2 = time.perf_counter()
        result = self.solve(decoded)
        t3 = time.perf_counter()
        solution = cdr.encode(convert.solution_message(result, decoded, self.algorithm))
        if log.isEnabledFor(logging.DEBUG):
            log.debug("id %d step %d: decode %.2f ms, check %.2f ms, solve %.2f ms (runtime "
                      "%.2f ms), answer %.2f ms", decoded.id, decoded.step, (t1 - t0) * 1e3,
                      (t2 - t1) * 1e3, (t3 - t2) * 1e3, result.stats.runtime_s * 1e3,
                      (time.perf_counter() - t3) * 1e3)
        self._answers[key] = solution
        while len(self._answers) > _REMEMBERED:
            self._answers.popitem(last=False)
        return solution

    def solve(self, decoded: convert.DecodedInstance) -> PlanResult:
        inst = decoded.instance
        result: PlanResult = self.planner.solve(inst, time_limit=self.time_limit, seed=self.seed)
        if result.solved:
            log.info("id %d step %d: %d robots solved by %s in %.4f s, SOC %d", decoded.id,
                     decoded.step, inst.num_agents, self.algorithm, result.stats.runtime_s,
                     result.stats.sum_of_costs)
        else:
            log.warning("id %d step %d: %s on %d robots after %.3f s (time limit %g s); "
                        "answering with no paths", decoded.id, decoded.step, result.status,
                        inst.num_agents, result.stats.runtime_s, self.time_limit)
        return result

    # -- the loop ---------------------------------------------------------------------------------
    def spin_once(self, timeout_s: float = 0.1) -> int:
        """Answer what has arrived (waiting up to ``timeout_s`` for it); returns how many."""
        self.node.wait(timeout_s)
        answered = 0
        for payload in self.instances.take_raw():
            solution = self.answer(payload)
            if solution is not None:
                self.solutions.publish_raw(solution)
                self.served += 1
                answered += 1
        return answered

    def serve(self, max_instances: int | None = None) -> int:
        """Serve until SIGINT / SIGTERM (or ``max_instances`` answers); returns the answers."""
        log.info("%s planner node on domain %d, time limit %g s: waiting for instances on %s",
                 self.algorithm, self.node.domain_id, self.time_limit, m.INSTANCE_INFO)
        with stop_on_signals(self.node.stop):
            while not self.node.stop.is_set():
                self.spin_once()
                if max_instances is not None and self.served >= max_instances:
                    break
        log.info("stopped after %d answer(s), %d rejected message(s)", self.served, self.rejected)
        return self.served

    def close(self) -> None:
        self.node.close()
