"""Episodes as rosbag2 (MCAP): ``mapf-env run --rosbag`` writes the thesis's topics, rosbags reads
them with the shipped .msg definitions, and the bag reads back into the same episode record."""

from __future__ import annotations

import pytest

pytest.importorskip("rosbags")
pytest.importorskip("cyclonedds")
pytestmark = pytest.mark.ros2

from rosbags.rosbag2 import Reader  # noqa: E402

from mapf_env.cli import main  # noqa: E402
from mapf_env.evaluation import read_json  # noqa: E402
from mapf_env.maps import write_map, write_scenario  # noqa: E402
from mapf_env.maps.generators import warehouse  # noqa: E402
from mapf_env.maps.scenarios import generate  # noqa: E402
from mapf_env.ros2 import bag as ros2_bag  # noqa: E402
from mapf_env.ros2 import interfaces  # noqa: E402
from mapf_env.ros2 import messages as m  # noqa: E402

AGENTS = 6


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bag")
    grid = warehouse("2-2-3-1-1")
    scen = generate(grid, AGENTS, kind="random", seed=5)
    map_path = write_map(grid, folder / f"{grid.name}.map")
    scen_path = write_scenario(scen, folder / "small.scen")
    bag, out = folder / "episode_bag", folder / "out"
    assert main(["run", "--map", str(map_path), "--scen", str(scen_path), "--agents",
                 str(AGENTS), "--policy", "pbs", "--out", str(out), "--rosbag", str(bag),
                 "--no-progress", "--max-cycles", "64"]) == 0
    (record,) = read_json(out / "episode.json")
    return bag, record


def test_rosbag__mcap_with_the_thesis_topics(episode):
    bag, record = episode
    assert list(bag.glob("*.mcap")) and (bag / "metadata.yaml").exists()
    assert "storage_identifier: mcap" in (bag / "metadata.yaml").read_text()
    store = ros2_bag.typestore()
    with Reader(bag) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics[m.MAP_INFO] == interfaces.ros_type_name("MapInfo")
        assert topics[m.INSTANCE_INFO] == interfaces.ros_type_name("MAPFInstance")
        assert topics[m.INSTANCE_SOLUTION] == interfaces.ros_type_name("MAPFSolution")
        for i in range(AGENTS):
            assert topics[m.robot_info_topic(i)] == interfaces.ros_type_name("RobotInfo")
            assert topics[m.robot_action_topic(i)] == interfaces.ros_type_name("RobotAction")
        solutions = [store.deserialize_cdr(raw, conn.msgtype)   # rosbags' own decoder
                     for conn, _, raw in reader.messages()
                     if conn.topic == m.INSTANCE_SOLUTION]
    assert len(solutions) == record.planner_calls
    assert all(s.name_algorithm == "pbs" and len(s.paths) == AGENTS for s in solutions)
    assert [int(s.statistics.sum_of_cost) for s in solutions] == \
        [s.planner_stats.sum_of_costs for s in record.steps]


def test_rosbag__reads_back_into_the_episode_record(episode):
    bag, record = episode
    back = ros2_bag.read_episode(bag)
    assert record.success and record.num_steps > 3
    for key in ("num_agents", "success", "sum_of_costs", "makespan", "num_steps",
                "agent_costs", "planner_calls", "planner_failures", "policy", "scenario"):
        assert getattr(back, key) == getattr(record, key), key
    for ours, theirs in zip(back.steps, record.steps, strict=True):
        assert ours.agents_at_goal == theirs.agents_at_goal
        assert ours.planner_status == theirs.planner_status
        a, b = ours.planner_stats, theirs.planner_stats
        assert (a.algorithm, a.runtime_s, a.sum_of_costs, a.hl_generated, a.hl_expanded,
                a.ll_generated, a.ll_expanded) == (b.algorithm, b.runtime_s, b.sum_of_costs,
                                                   b.hl_generated, b.hl_expanded,
                                                   b.ll_generated, b.ll_expanded)


def test_rosbag__refuses_an_existing_folder(episode, capsys):
    bag, _ = episode
    assert main(["run", "--map", "x", "--rosbag", str(bag), "--no-progress"]) == 2
