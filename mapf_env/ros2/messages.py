"""The thesis's ``mapf_interfaces`` messages as DDS types, named the way ROS 2 names them.

Each class is a Cyclone DDS ``IdlStruct`` whose fields are exactly those of the ``.msg`` file of
the same name in :mod:`mapf_env.ros2.mapf_interfaces` (names, types and order; THESIS.md). ROS 2
maps the message ``mapf_interfaces/msg/Position`` to the DDS type
``mapf_interfaces::msg::dds_::Position_`` and serialises it as plain (XCDR1, final) CDR, so a ROS 2
node built from those ``.msg`` files and one of ours read each other's samples. The test suite
checks the bytes against ``rosbags``, an independent serialiser that reads the ``.msg`` texts.

ROS 2 types map as: ``int64`` -> ``types.int64``, ``int16`` -> ``types.int16``, ``float64`` ->
``types.float64``, ``bool`` -> ``bool``, ``string`` -> ``str`` (unbounded), ``T[]`` ->
``types.sequence[T]`` (unbounded).

Coordinates (``Position.pos_x`` / ``pos_y``) are MovingAI's x (column) and y (row); the only place
that turns them into cells is :mod:`mapf_env.ros2.convert`.
"""

# no ``from __future__ import annotations``: cyclonedds resolves the field annotations itself
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

if TYPE_CHECKING:   # cyclonedds's sequence annotations are runtime objects mypy cannot read
    seq = list
else:
    seq = t.sequence

PACKAGE = "mapf_interfaces"


def dds_type_name(message: str) -> str:
    """The DDS type name ROS 2 gives ``mapf_interfaces/msg/<message>``."""
    return f"{PACKAGE}::msg::dds_::{message}_"


@dataclass
class Position(IdlStruct, typename=dds_type_name("Position")):
    pos_x: t.int64 = 0
    pos_y: t.int64 = 0
    theta: t.float64 = 0.0


if TYPE_CHECKING:   # a list of Position, or decoded: a numpy record array (mapf_env.ros2.cdr)
    Positions = Any
else:
    Positions = seq[Position]


@dataclass
class MapInfo(IdlStruct, typename=dds_type_name("MapInfo")):
    id: t.int64 = 0
    step: t.int64 = 0
    number_robots: t.int64 = 0
    size_x: t.int64 = 0
    size_y: t.int64 = 0
    blocked: Positions = field(default_factory=list)


@dataclass
class CheckpointInfo(IdlStruct, typename=dds_type_name("CheckpointInfo")):
    visited: bool = False
    position: Position = field(default_factory=Position)


@dataclass
class RobotInfo(IdlStruct, typename=dds_type_name("RobotInfo")):
    id: t.int64 = 0
    step: t.int64 = 0
    robot_id: t.int64 = 0
    bucket: t.int64 = 0
    optimal_length: t.float64 = 0.0
    position: Position = field(default_factory=Position)
    checkpoints: seq[CheckpointInfo] = field(default_factory=list)


@dataclass
class PathInfo(IdlStruct, typename=dds_type_name("PathInfo")):
    step: t.int64 = 0
    robot_id: t.int64 = 0
    path: Positions = field(default_factory=list)


@dataclass
class RobotAction(IdlStruct, typename=dds_type_name("RobotAction")):
    id: t.int64 = 0
    step: t.int64 = 0
    robot_id: t.int64 = 0
    move_x: t.int16 = 0
    move_y: t.int16 = 0
    rotate: t.float64 = 0.0
    path: PathInfo = field(default_factory=PathInfo)


@dataclass
class StatisticInfo(IdlStruct, typename=dds_type_name("StatisticInfo")):
    step: t.int64 = 0
    highlevel_generated_nodes: t.int64 = 0
    highlevel_expanded_nodes: t.int64 = 0
    lowlevel_generated_nodes: t.int64 = 0
    lowlevel_expanded_nodes: t.int64 = 0
    name_algorithm: str = ""
    sum_of_cost: t.float64 = 0.0
    runtime: t.float64 = 0.0


@dataclass
class MAPFInstance(IdlStruct, typename=dds_type_name("MAPFInstance")):
    id: t.int64 = 0
    step: t.int64 = 0
    map: MapInfo = field(default_factory=MapInfo)
    robots: seq[RobotInfo] = field(default_factory=list)


@dataclass
class MAPFSolution(IdlStruct, typename=dds_type_name("MAPFSolution")):
    id: t.int64 = 0
    step: t.int64 = 0
    name_algorithm: str = ""
    paths: seq[PathInfo] = field(default_factory=list)
    statistics: StatisticInfo = field(default_factory=StatisticInfo)


#: every message type by its ROS 2 name (the .msg file stem)
MESSAGES: dict[str, type[IdlStruct]] = {
    cls.__name__: cls for cls in (Position, MapInfo, CheckpointInfo, RobotInfo, PathInfo,
                                  RobotAction, StatisticInfo, MAPFInstance, MAPFSolution)
}

# ---------------------------------------------------------------------------------------------
# topics (THESIS.md): ROS 2 topic /name is the DDS topic rt/name
# ---------------------------------------------------------------------------------------------
MAP_INFO = "/mapf_map_info"
INSTANCE_INFO = "/mapf_instance_info"
INSTANCE_SOLUTION = "/mapf_instance_solution"


def robot_info_topic(robot_id: int) -> str:
    return f"/mapf_robot_info_{int(robot_id)}"


def robot_action_topic(robot_id: int) -> str:
    return f"/mapf_robot_action_{int(robot_id)}"


def dds_topic_name(ros_topic: str) -> str:
    """ROS 2's DDS topic name for a topic: ``/mapf_map_info`` -> ``rt/mapf_map_info``."""
    return "rt/" + ros_topic.lstrip("/")
