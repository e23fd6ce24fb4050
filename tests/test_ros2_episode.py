"""The thesis's experiment over DDS: simulation, controller and planner nodes as three processes
on a small warehouse. The controller's records equal those of the same episode run in one process
(mapf-env run's loop with the same planner): the same steps, SOC and per-robot costs."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("matplotlib")
pytestmark = pytest.mark.ros2

from ros2_helpers import (  # noqa: E402
    REPO,
    free_domain_id,
    node_env,
    node_process,
    stop,
    wait_for_text,
)

import mapf_env  # noqa: E402
from mapf_env.evaluation import read_json, run_episode  # noqa: E402
from mapf_env.maps import write_map, write_scenario  # noqa: E402
from mapf_env.maps.generators import warehouse  # noqa: E402
from mapf_env.maps.scenarios import generate  # noqa: E402
from mapf_env.policies import ExpertPolicy  # noqa: E402
from mapf_env.ros2.bag import read_episode  # noqa: E402

AGENTS = 8


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ros2_episode")
    grid = warehouse("2-2-3-1-1")
    scen = generate(grid, AGENTS, kind="random", seed=3)
    return write_map(grid, folder / f"{grid.name}.map"), write_scenario(scen, folder / "small.scen")


def test_three_nodes__episode_equals_the_in_process_run(files, tmp_path):
    map_path, scen_path = files
    domain = str(free_domain_id())
    out = tmp_path / "out"
    with node_process(["planner", "--planner", "pbs", "--time-limit", "20", "--domain-id",
                       domain], tmp_path / "planner.log") as planner, \
            node_process(["sim", "--map", str(map_path), "--scen", str(scen_path), "--agents",
                          str(AGENTS), "--max-cycles", "64", "--domain-id", domain,
                          "--period", "0.2"], tmp_path / "sim.log") as sim:
        wait_for_text(tmp_path / "planner.log", "waiting for instances", planner)
        ctl = subprocess.run(
            [sys.executable, "-m", "mapf_env", "ros2", "controller", "--out", str(out),
             "--max-cycles", "64", "--domain-id", domain, "--wait-for-sim", "60",
             "--rosbag", str(tmp_path / "bag")],
            cwd=REPO, env=node_env(), capture_output=True, text=True, timeout=300)
        assert ctl.returncode == 0, ctl.stderr + (tmp_path / "sim.log").read_text()
        sim.wait(timeout=30)   # one episode, then it exits by itself
        assert sim.returncode == 0, (tmp_path / "sim.log").read_text()
    (record,) = read_json(out / "episode.json")
    assert (out / "episode.csv").exists() and (out / "episode_steps.csv").exists()
    assert list(out.glob("*.png"))

    env = mapf_env.parallel_env(str(map_path), str(scen_path), num_agents=AGENTS, max_cycles=64)
    try:
        local = run_episode(env, ExpertPolicy("pbs", time_limit=float("inf")))
    finally:
        env.close()
    assert record.success and local.success and record.num_steps > 3
    assert (record.num_steps, record.sum_of_costs, record.makespan) == \
        (local.num_steps, local.sum_of_costs, local.makespan)
    assert record.agent_costs == local.agent_costs
    assert record.policy == "pbs" and record.planner_calls == local.planner_calls
    stats = [s.planner_stats for s in record.steps]
    assert all(s is not None and s.algorithm == "pbs" for s in stats)
    assert [s.sum_of_costs for s in stats] == [s.planner_stats.sum_of_costs for s in local.steps]
    back = read_episode(tmp_path / "bag")   # the controller's bag tells the same story
    assert (back.num_steps, back.sum_of_costs, back.agent_costs) == \
        (record.num_steps, record.sum_of_costs, record.agent_costs)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sim_node__stops_cleanly_on_signal(files, tmp_path, sig):
    map_path, scen_path = files
    log = tmp_path / "sim.log"
    with node_process(["sim", "--map", str(map_path), "--scen", str(scen_path), "--agents",
                       str(AGENTS), "--domain-id", str(free_domain_id())], log) as sim:
        wait_for_text(log, "waiting for actions", sim)
        assert stop(sim, sig) == 0, log.read_text()
    assert "stopped after" in log.read_text()


def test_controller_node__stops_on_signal_while_waiting(tmp_path):
    log = tmp_path / "controller.log"
    with node_process(["controller", "--out", str(tmp_path / "out"), "--domain-id",
                       str(free_domain_id()), "--log-level", "DEBUG"], log) as ctl:
        wait_for_text(log, "waiting for a planner node", ctl)
        assert stop(ctl, signal.SIGTERM) == 130, log.read_text()
