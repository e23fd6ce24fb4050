"""The ROS 2 interface package shipped with mapf_env: ``mapf_env/ros2/mapf_interfaces/``.

It holds ``package.xml``, ``CMakeLists.txt`` and ``msg/*.msg`` (THESIS.md's definitions), so that
copying the folder into a ROS 2 workspace (``colcon build``) gives the same types as
:mod:`mapf_env.ros2.messages`. This module reads the ``.msg`` texts (for rosbag2 files and for
the tests that check our CDR bytes with an independent serialiser); it needs no DDS library.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

PACKAGE = "mapf_interfaces"
#: message names in dependency order (a message after the ones it uses)
MESSAGE_NAMES: tuple[str, ...] = ("Position", "CheckpointInfo", "PathInfo", "StatisticInfo",
                                  "MapInfo", "RobotInfo", "RobotAction", "MAPFInstance",
                                  "MAPFSolution")


def package_dir() -> Path:
    """The folder of the ROS 2 interface package (copy it into ``<ws>/src``)."""
    return Path(str(resources.files("mapf_env.ros2") / PACKAGE))


def msg_text(name: str) -> str:
    """The text of ``msg/<name>.msg``."""
    if name not in MESSAGE_NAMES:
        raise KeyError(f"expected one of {list(MESSAGE_NAMES)}, found {name!r}")
    return (package_dir() / "msg" / f"{name}.msg").read_text(encoding="utf-8")


def ros_type_name(name: str) -> str:
    """``Position`` -> ``mapf_interfaces/msg/Position`` (the name in rosbag2 files)."""
    return f"{PACKAGE}/msg/{name}"
