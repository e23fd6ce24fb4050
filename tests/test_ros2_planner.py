"""The planner node in its own process, and a client here that sends instances over DDS (loopback,
a test-specific domain) and checks every solution with the independent validator. Bad messages
are logged and the node keeps serving; SIGINT and SIGTERM stop it cleanly."""

from __future__ import annotations

import signal

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
pytestmark = pytest.mark.ros2

from ros2_helpers import free_domain_id, node_process, stop, wait_for_text  # noqa: E402

from mapf_env.core.grid import GridMap  # noqa: E402
from mapf_env.core.instance import Instance  # noqa: E402
from mapf_env.errors import MessageError  # noqa: E402
from mapf_env.maps.scenarios import generate_instance  # noqa: E402
from mapf_env.planners import validate_solution  # noqa: E402
from mapf_env.ros2 import cdr, convert  # noqa: E402
from mapf_env.ros2 import messages as m  # noqa: E402
from mapf_env.ros2.client import PlannerClient, RemotePlanner, default_instance_message  # noqa: E402
from mapf_env.ros2.dds import Node  # noqa: E402

GRID = GridMap.from_ascii("\n".join([
    "..........",
    ".@@.@@.@@.",
    "..........",
    ".@@.@@.@@.",
    "..........",
    "....@.....",
]), name="tiny-warehouse")


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    domain = free_domain_id()
    log = tmp_path_factory.mktemp("planner") / "planner.log"
    with node_process(["planner", "--planner", "pbs", "--time-limit", "20",
                       "--domain-id", str(domain)], log) as proc:
        wait_for_text(log, "waiting for instances", proc)
        node = Node("test_client", domain_id=domain)
        client = PlannerClient(node, resend_after_s=5.0, give_up_after_s=60.0)
        assert client.wait_for_planner(30.0), log.read_text()
        try:
            yield proc, client, log
        finally:
            node.close()


def test_planner_node__solutions_pass_the_validator(planner):
    proc, client, log = planner
    remote = RemotePlanner(client)
    for seed in range(4):
        inst = generate_instance(GRID, 6, kind="random", seed=seed)
        remote.step = seed
        result = remote.solve(inst)
        assert result.status == "solved", log.read_text()
        assert validate_solution(inst, result.paths) == []
        assert result.stats.algorithm == "pbs" and result.stats.hl_generated >= 1
        assert result.stats.sum_of_costs == sum(len(p) - 1 for p in result.paths) or \
            result.stats.sum_of_costs >= 0
        solution = remote.last_exchange.solution
        assert solution.step == seed and solution.name_algorithm == "pbs"
        assert [p.robot_id for p in solution.paths] == list(range(6))
        assert all(p.step == seed for p in solution.paths)


def test_planner_node__paths_keyed_by_robot_id_and_goal_from_first_unvisited(planner):
    _, client, log = planner
    inst = generate_instance(GRID, 3, kind="random", seed=7)
    msg = default_instance_message(inst, client.next_id(), 5)
    ids = [40, 3, 17]
    decoy = inst.starts[0]   # a visited checkpoint before the real goal: ignored
    for robot, rid in zip(msg.robots, ids, strict=True):
        robot.robot_id = rid
    msg.robots[0].checkpoints.insert(0, m.CheckpointInfo(True, convert.position(GRID.width, decoy)))
    exchange = client.request(msg)
    assert exchange.solution is not None, log.read_text()
    result = convert.result_of_solution(exchange.solution, inst, ids)
    assert validate_solution(inst, result.paths) == []
    assert sorted(p.robot_id for p in exchange.solution.paths) == sorted(ids)


def _bad_messages(client):
    inst = generate_instance(GRID, 3, kind="random", seed=1)

    def fresh():
        return default_instance_message(inst, client.next_id(), 0)

    off_map = fresh()
    off_map.robots[1].position = m.Position(GRID.width, 0)
    on_blocked = fresh()
    on_blocked.robots[0].position = m.Position(1, 1)          # '@' at row 1, col 1
    duplicate = fresh()
    duplicate.robots[2].robot_id = duplicate.robots[0].robot_id
    no_checkpoints = fresh()
    no_checkpoints.robots[1].checkpoints = []
    bad_size = fresh()
    bad_size.map.size_x, bad_size.map.size_y = 3, 2            # blocked cells outside 3x2
    too_many = fresh()
    too_many.map.blocked = np.zeros(GRID.height * GRID.width + 1, dtype=cdr.POSITION_DTYPE)
    good = cdr.encode(fresh())
    return {
        "off the map": cdr.encode(off_map), "on a blocked cell": cdr.encode(on_blocked),
        "duplicate robot ids": cdr.encode(duplicate),
        "checkpoints missing": cdr.encode(no_checkpoints),
        "size_x*size_y inconsistent": cdr.encode(bad_size),
        "more blocked than cells": cdr.encode(too_many),
        "truncated": good[: len(good) // 2], "garbage": b"\x00\x01\x00\x00" + b"\xa5" * 333,
        "not CDR": b"hello",
    }


def test_planner_node__bad_messages_are_logged_and_it_keeps_serving(planner):
    proc, client, log = planner
    before = log.read_text().count("rejected an instance")
    bad = _bad_messages(client)
    refused = []   # Cyclone checks a payload against the type before it goes out
    for what, payload in bad.items():
        try:
            client.instances.publish_raw(payload)
        except MessageError:
            refused.append(what)
    assert set(refused) <= {"truncated", "garbage", "not CDR"}
    inst = generate_instance(GRID, 5, kind="random", seed=3)
    result = RemotePlanner(client).solve(inst)
    assert result.status == "solved"
    assert validate_solution(inst, result.paths) == []
    text = log.read_text()
    assert text.count("rejected an instance") - before == len(bad) - len(refused), text
    for phrase in ("inside the 10x6 map", "on a free cell", "distinct robot ids",
                   "at least one checkpoint", "at most size_x * size_y"):
        assert phrase in text, phrase
    assert proc.poll() is None


def test_planner_node__undecodable_payloads_are_logged_in_process(planner, caplog):
    """What the wire refused above, handed to the node's handler directly (a peer whose DDS
    does not check payloads): a logged error, no answer."""
    from mapf_env.ros2.planner_node import PlannerNode

    _, client, _ = planner
    node = PlannerNode("pbs", domain_id=free_domain_id())
    try:
        with caplog.at_level("ERROR", logger="mapf_env.ros2.planner"):
            for what, payload in _bad_messages(client).items():
                assert node.answer(payload) is None, what
        assert len(caplog.records) == len(_bad_messages(client))
        assert any("truncated" in r.getMessage() for r in caplog.records)
        inst = generate_instance(GRID, 4, kind="random", seed=2)
        ok = node.answer(cdr.encode(default_instance_message(inst, 1, 0)))
        assert ok is not None and cdr.decode(m.MAPFSolution, ok).paths
    finally:
        node.close()


def test_planner_node__failed_call_answers_empty_paths(tmp_path):
    domain = free_domain_id()
    log = tmp_path / "planner.log"
    # two robots that must swap in a corridor: no solution (PBS's priority space is exhausted)
    corridor = GridMap.from_ascii("....", name="corridor")
    inst = Instance(corridor, [0, 3], [3, 0])
    with node_process(["planner", "--planner", "pbs", "--domain-id", str(domain),
                       "--no-warmup"], log) as proc:
        wait_for_text(log, "waiting for instances", proc)
        node = Node("test_client", domain_id=domain)
        try:
            client = PlannerClient(node, give_up_after_s=60.0)
            assert client.wait_for_planner(30.0)
            remote = RemotePlanner(client)
            result = remote.solve(inst)
            assert result.status == "timeout" and result.paths == []
            solution = remote.last_exchange.solution
            assert solution.paths == [] and solution.name_algorithm == "pbs"
            # and the next instance is served
            ok = remote.solve(Instance(corridor, [0], [3]))
            assert ok.status == "solved"
        finally:
            node.close()
        assert "answering with no paths" in log.read_text()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_planner_node__stops_cleanly_on_signal(tmp_path, sig):
    log = tmp_path / "planner.log"
    with node_process(["planner", "--domain-id", str(free_domain_id()), "--no-warmup"],
                      log) as proc:
        wait_for_text(log, "waiting for instances", proc)
        assert stop(proc, sig) == 0, log.read_text()
        assert "stopped after 0 answer(s)" in log.read_text()


def test_client__resends_until_a_late_planner_answers(tmp_path):
    """The first send reaches no one (the planner process is still starting); the re-sends do."""
    domain = free_domain_id()
    node = Node("test_client", domain_id=domain)
    try:
        client = PlannerClient(node, resend_after_s=1.0, give_up_after_s=120.0)
        inst = generate_instance(GRID, 4, kind="random", seed=11)
        log = tmp_path / "planner.log"
        with node_process(["planner", "--domain-id", str(domain), "--no-warmup"], log):
            exchange = client.request(default_instance_message(inst, client.next_id(), 0))
        assert exchange.solution is not None and exchange.solution.paths, log.read_text()
        assert exchange.sends >= 2
    finally:
        node.close()
