"""``mapf-env ros2 planner|sim|controller|config``: the thesis's ROS 2 nodes (needs the ros2 extra).

The parser is built without importing cyclonedds, so ``mapf-env --help`` works without the extra;
each command imports its node when it runs (a missing extra is then the usual "install the ros2
extra" message of ``mapf-env``).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path


def _add_dds_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain-id", type=int, default=0,
                   help="DDS domain (ROS_DOMAIN_ID) 0..232 (default: 0)")
    p.add_argument("--interface", default=None, metavar="NAME",
                   help="open this network interface (name such as eth0, or its address) for "
                        "discovery and data; default: loopback only, nothing leaves this host")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="log level on stderr (default: INFO)")


def _logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")


def cmd_planner(args: argparse.Namespace) -> int:
    from mapf_env.ros2.planner_node import PlannerNode

    _logging(args.log_level)
    node = PlannerNode(args.planner, time_limit=args.time_limit, seed=args.seed,
                       domain_id=args.domain_id, interface=args.interface,
                       warmup=not args.no_warmup)
    try:
        node.serve(max_instances=args.max_instances)
    finally:
        node.close()
    return 0


def cmd_sim(args: argparse.Namespace) -> int:
    from mapf_env.ros2.sim_node import SimNode

    _logging(args.log_level)
    node = SimNode(args.map, args.scen, agents=args.agents, buckets=args.buckets,
                   max_cycles=args.max_cycles, domain_id=args.domain_id,
                   interface=args.interface, period_s=args.period)
    try:
        node.serve(episodes=args.episodes)
    finally:
        node.close()
    return 0


def cmd_controller(args: argparse.Namespace) -> int:
    from mapf_env.ros2.controller_node import run_controller

    _logging(args.log_level)
    return run_controller(args)


def cmd_config(args: argparse.Namespace) -> int:
    from mapf_env.ros2.dds import cyclone_config

    print(cyclone_config(args.interface))
    return 0


def add_subparser(sub: argparse._SubParsersAction) -> None:
    """Add ``ros2`` and its commands to the ``mapf-env`` parser."""
    from mapf_env.cli_options import add_planning_options as _add_planning_options
    from mapf_env.cli_options import positive_float as _positive_float

    ros2 = sub.add_parser("ros2", help="the thesis's ROS 2 nodes over DDS (with the ros2 extra)",
                          description="The thesis's planner, simulation and controller nodes, "
                                      "speaking mapf_interfaces over Cyclone DDS with ROS 2's "
                                      "names and QoS. Loopback only unless --interface.")
    cmds = ros2.add_subparsers(dest="ros2_command", metavar="NODE", required=True)

    planner = cmds.add_parser("planner", help="MAPFInstance in, MAPFSolution out",
                              description="Answer every MAPFInstance on /mapf_instance_info "
                                          "with a MAPFSolution on /mapf_instance_solution.")
    planner.add_argument("--planner", default="pbs",
                         help="planner spec, e.g. pbs, cbs, cbs:heuristic=wdg (default: pbs)")
    planner.add_argument("--time-limit", type=_positive_float, default=60.0,
                         help="seconds per planner call (default: 60)")
    planner.add_argument("--seed", type=int, default=None, help="seed of every planner call")
    planner.add_argument("--max-instances", type=int, default=None,
                         help="stop after this many answers (default: serve until SIGINT/SIGTERM)")
    planner.add_argument("--no-warmup", action="store_true",
                         help="skip compiling the planner before serving")
    _add_dds_options(planner)
    planner.set_defaults(func=cmd_planner)

    sim = cmds.add_parser("sim", help="the simulation and robot nodes: map and robot infos out, "
                                      "robot actions in",
                          description="Publish /mapf_map_info and /mapf_robot_info_<id>, execute "
                                      "/mapf_robot_action_<id> through the env's step rule, one "
                                      "step once every robot has its action.")
    sim.add_argument("--map", required=True, help="a .map file, benchmark name or built-in map")
    sim.add_argument("--scen", required=True, help="a .scen file or benchmark scenario name")
    sim.add_argument("--agents", type=int, default=None, help="number of robots")
    sim.add_argument("--buckets", default=None, help="scenario buckets, e.g. 0-9")
    sim.add_argument("--max-cycles", type=int, default=256, help="episode limit (default: 256)")
    sim.add_argument("--episodes", type=int, default=1,
                     help="episodes to run before exiting; 0 runs until SIGINT/SIGTERM "
                          "(default: 1)")
    sim.add_argument("--period", type=_positive_float, default=0.5,
                     help="re-publish the current state after this many seconds without all "
                          "actions (default: 0.5)")
    _add_dds_options(sim)
    sim.set_defaults(func=cmd_sim)

    ctl = cmds.add_parser("controller", help="infos in, instance to the planner, actions out; "
                                             "records and charts as mapf-env run",
                          description="Collect the map and robot infos, send a MAPFInstance, "
                                      "turn the MAPFSolution into one RobotAction per robot, "
                                      "record every step through the evaluator.")
    ctl.add_argument("--out", type=Path, default=Path("mapf_env_ros2"),
                     help="folder for records and charts (default: ./mapf_env_ros2)")
    ctl.add_argument("--resend-after", type=_positive_float, default=5.0,
                     help="re-send the instance when the planner has not answered after this "
                          "many seconds (default: 5)")
    ctl.add_argument("--give-up-after", type=_positive_float, default=120.0,
                     help="count a planner call as failed after this many seconds without an "
                          "answer (default: 120)")
    ctl.add_argument("--wait-for-sim", type=_positive_float, default=60.0,
                     help="seconds to wait for the simulation's infos (default: 60)")
    ctl.add_argument("--wait-for-planner", type=_positive_float, default=120.0,
                     help="seconds to wait for a planner node to appear (default: 120)")
    ctl.add_argument("--max-cycles", type=int, default=256,
                     help="episode limit, as the simulation's --max-cycles (default: 256)")
    ctl.add_argument("--scenario-label", default="ros2", help="scenario name in the records")
    ctl.add_argument("--rosbag", type=Path, default=None,
                     help="also write the episode as a rosbag2 (MCAP) at this path")
    _add_planning_options(ctl, time_limit=60.0)
    _add_dds_options(ctl)
    ctl.set_defaults(func=cmd_controller)

    config = cmds.add_parser("config", help="print the Cyclone DDS XML the nodes use (for "
                                            "CYCLONEDDS_URI of a ROS 2 node)")
    config.add_argument("--interface", default=None, metavar="NAME",
                        help="as the nodes' --interface (default: loopback only)")
    config.set_defaults(func=cmd_config)
