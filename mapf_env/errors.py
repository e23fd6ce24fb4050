"""The package's exception hierarchy.

Every error a user can trigger with bad input derives from :class:`MapfEnvError`, which is a
``ValueError`` so that generic input handling keeps working. Messages are worded "expected X,
found Y" and name the file and line where one exists.
"""

from __future__ import annotations

import errno
import os


class MapfEnvError(ValueError):
    """Base class of all mapf_env input errors."""


class _FileError(MapfEnvError):
    """An error located in a file: keeps ``path`` and ``line`` (1-based, or None)."""

    def __init__(self, message: str, *, path: str | os.PathLike[str] | None = None,
                 line: int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = ""
        if self.path is not None:
            where = f"{self.path}"
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + message)


class MapFormatError(_FileError):
    """A ``.map`` file (or map text) that does not follow the MovingAI grid format."""


class _NotFound(_FileError, FileNotFoundError):
    """A named file that exists nowhere; ``errno`` and ``filename`` as ``FileNotFoundError``'s."""

    def __init__(self, message: str, *, path: str | os.PathLike[str] | None = None,
                 line: int | None = None) -> None:
        super().__init__(message, path=path, line=line)
        self.errno = errno.ENOENT
        self.filename = self.path

    def __str__(self) -> str:  # the "expected ..., found ..." message, not OSError's format
        return str(self.args[0])


class MapNotFoundError(_NotFound, MapFormatError):
    """A map named by path or name that exists nowhere: not a file, not in the data folders, not a
    built-in generator name. Also a ``FileNotFoundError`` (and, for code written before it
    existed, a :class:`MapFormatError`)."""


class ScenarioError(_FileError):
    """A ``.scen`` file that is malformed, or that does not fit the map or the selection."""


class ScenarioNotFoundError(_NotFound, ScenarioError):
    """A ``.scen`` named by path or name that exists nowhere (also a ``FileNotFoundError``)."""


class MapMismatchWarning(UserWarning):
    """A scenario whose rows name another map than the one it is used with (sizes agree)."""


class TaskFileError(_FileError):
    """A task file (starts and checkpoint sequences, :mod:`mapf_env.maps.taskfile`) that is
    malformed or does not fit the map."""


class InstanceError(MapfEnvError):
    """An :class:`~mapf_env.core.instance.Instance` that is not a valid MAPF instance."""


class PlannerError(MapfEnvError):
    """A planner was configured or called wrongly (bad option, unknown name)."""


class DatasetError(MapfEnvError):
    """A benchmark download or cache entry is missing, corrupted or unknown."""


class EnvConfigError(MapfEnvError):
    """The environment was constructed with inconsistent or invalid arguments."""


class RenderError(MapfEnvError):
    """Rendering or animation export was given unusable input (frames of mixed shapes, an
    unknown output format, positions outside the map, ...)."""


class InvalidActionError(MapfEnvError):
    """``step`` received an action outside the action space, or for an unknown agent.

    (A *valid* action that would leave the map or enter a blocked cell is not an error: the env
    turns it into a wait and reports ``invalid_action`` in ``infos``.)
    """


class MessageError(MapfEnvError):
    """A ROS 2 / DDS message (``mapf_env.ros2``) that cannot be decoded or does not describe a
    valid instance (truncated payload, a robot off the map, duplicate robot ids, ...)."""


__all__ = [
    "DatasetError",
    "EnvConfigError",
    "InstanceError",
    "InvalidActionError",
    "MapFormatError",
    "MapMismatchWarning",
    "MapNotFoundError",
    "MapfEnvError",
    "MessageError",
    "PlannerError",
    "RenderError",
    "ScenarioError",
    "ScenarioNotFoundError",
    "TaskFileError",
]
