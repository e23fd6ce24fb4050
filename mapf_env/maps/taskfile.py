"""Task files: starts plus ordered checkpoint sequences (MovingAI has no such format).

A task file is ASCII text, one record per line, coordinates as ``row col`` (0-based, row 0 the
map's first line; *not* MovingAI's ``x y``)::

    mapf-tasks 1
    map warehouse-10-20-10-2-1.map
    height 63
    width 161
    agents 2
    # start row col : checkpoint row col, checkpoint row col, ...
    5 30 : 7 40, 12 2
    9 31 : 1 1

* Line 1 is ``mapf-tasks <version>``; this module reads and writes version 1.
* ``map <name>`` (the map file name the tasks were made for, as a ``.scen`` names it),
  ``height``, ``width`` and ``agents <N>`` follow in this order.
* Then exactly ``N`` agent lines: the start, ``:``, and one or more checkpoints separated by
  commas, in visiting order. Lines starting with ``#`` and blank lines are ignored anywhere
  after the header line.

The loader is strict: anything else raises :class:`~mapf_env.errors.TaskFileError` naming the
file, the 1-based line, what was expected and what was found. :meth:`TaskSet.check_fits`
checks a map (size, passable cells, distinct starts). :func:`format_tasks` /
:func:`write_tasks` write the exact layout above, so reading a written file gives an equal
:class:`TaskSet`. Generation: :func:`mapf_env.envs.tasks.generate_tasks`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import TaskFileError

FORMAT_NAME = "mapf-tasks"
VERSION = 1

PathLike = str | os.PathLike


@dataclass(frozen=True, eq=False)
class TaskSet:
    """Starts and checkpoint sequences of a task file (row, col coordinates).

    Attributes:
        map_name: the map file name the tasks belong to.
        height, width: the map's size.
        starts: ``(N, 2)`` int64 start per agent.
        sequences: one ``(k_i, 2)`` int64 array of checkpoints per agent (``k_i >= 1``).
        name: a label (the file stem when loaded).
    """

    map_name: str
    height: int
    width: int
    starts: np.ndarray
    sequences: list = field(default_factory=list)
    name: str = ""

    @property
    def num_agents(self) -> int:
        return int(self.starts.shape[0])

    def start_coords(self) -> list[tuple[int, int]]:
        return [(int(r), int(c)) for r, c in self.starts]

    def goal_coords(self) -> list[list[tuple[int, int]]]:
        return [[(int(r), int(c)) for r, c in seq] for seq in self.sequences]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TaskSet):
            return NotImplemented
        return (self.map_name == other.map_name and self.height == other.height
                and self.width == other.width and np.array_equal(self.starts, other.starts)
                and len(self.sequences) == len(other.sequences)
                and all(np.array_equal(a, b) for a, b in zip(self.sequences, other.sequences,
                                                             strict=True)))

    __hash__ = None  # type: ignore[assignment]

    def check_fits(self, grid: GridMap, path: PathLike | None = None) -> None:
        """Raise :class:`TaskFileError` unless the tasks fit ``grid`` (size, free cells,
        distinct starts)."""
        if (self.height, self.width) != (grid.height, grid.width):
            raise TaskFileError(f"expected a {grid.height}x{grid.width} map like "
                                f"{grid.name or 'the map'}, found tasks for "
                                f"{self.height}x{self.width} ({self.map_name})", path=path)
        free = grid.passable
        for i, (r, c) in enumerate(self.starts):
            if not free[r, c]:
                raise TaskFileError(f"expected agent {i}'s start ({r}, {c}) on a free cell, "
                                    f"found a blocked one", path=path)
        for i, seq in enumerate(self.sequences):
            for k, (r, c) in enumerate(seq):
                if not free[r, c]:
                    raise TaskFileError(f"expected agent {i}'s checkpoint {k} ({r}, {c}) on "
                                        f"a free cell, found a blocked one", path=path)
        ids = self.starts[:, 0] * self.width + self.starts[:, 1]
        if np.unique(ids).size != ids.size:
            raise TaskFileError("expected distinct starts, found a cell used twice", path=path)


def parse_tasks(text: str, path: PathLike | None = None, name: str = "") -> TaskSet:
    """Parse task file text (module docstring for the format)."""

    def fail(message: str, line: int | None) -> TaskFileError:
        return TaskFileError(message, path=path, line=line)

    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    if not lines or not text.strip():
        raise fail("expected a task file, found an empty file", None)
    head = lines[0].split()
    if len(head) != 2 or head[0] != FORMAT_NAME:
        raise fail(f"expected the header '{FORMAT_NAME} {VERSION}', found {lines[0]!r}", 1)
    if head[1] != str(VERSION):
        raise fail(f"expected version {VERSION}, found {head[1]!r}", 1)
    body = [(k + 1, ln) for k, ln in enumerate(lines) if k > 0 and ln.strip()
            and not ln.lstrip().startswith("#")]
    fields: dict[str, str] = {}
    for key in ("map", "height", "width", "agents"):
        if not body:
            raise fail(f"expected '{key} <value>', found the end of the file", len(lines))
        number, ln = body.pop(0)
        parts = ln.split(maxsplit=1)
        if len(parts) != 2 or parts[0] != key:
            raise fail(f"expected '{key} <value>', found {ln!r}", number)
        fields[key] = parts[1].strip()
        if key != "map":
            try:
                value = int(fields[key])
            except ValueError:
                raise fail(f"expected an integer {key}, found {fields[key]!r}", number) from None
            if value <= 0:
                raise fail(f"expected a positive {key}, found {value}", number)
    height, width, agents = (int(fields[k]) for k in ("height", "width", "agents"))
    if len(body) != agents:
        where = body[agents][0] if len(body) > agents else len(lines)
        raise fail(f"expected {agents} agent lines, found {len(body)}", where)
    starts = np.empty((agents, 2), dtype=np.int64)
    sequences: list[np.ndarray] = []
    for i, (number, ln) in enumerate(body):
        start_text, sep, rest = ln.partition(":")
        if not sep:
            raise fail(f"expected 'row col : row col, ...' for agent {i}, found {ln!r}", number)
        starts[i] = _cell(start_text, height, width, f"agent {i}'s start", fail, number)
        parts = rest.split(",")
        seq = np.array([_cell(p, height, width, f"agent {i}'s checkpoint {k}", fail, number)
                        for k, p in enumerate(parts)], dtype=np.int64).reshape(-1, 2)
        sequences.append(seq)
    return TaskSet(map_name=fields["map"], height=height, width=width, starts=starts,
                   sequences=sequences, name=name)


def _cell(text: str, height: int, width: int, label: str, fail, number: int) -> tuple[int, int]:
    parts = text.split()
    if len(parts) != 2:
        raise fail(f"expected {label} as 'row col', found {text.strip()!r}", number)
    try:
        r, c = int(parts[0]), int(parts[1])
    except ValueError:
        raise fail(f"expected integers for {label}, found {text.strip()!r}", number) from None
    if not (0 <= r < height and 0 <= c < width):
        raise fail(f"expected {label} inside the {height}x{width} map, found ({r}, {c})", number)
    return r, c


def load_tasks(path: PathLike) -> TaskSet:
    """Read a task file (strict; :class:`TaskFileError` names file and line)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise TaskFileError("expected an existing file, found none", path=path) from None
    except IsADirectoryError:
        raise TaskFileError("expected a file, found a directory", path=path) from None
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise TaskFileError(f"expected ASCII text, found byte 0x{raw[exc.start]:02x}",
                            path=path, line=line) from None
    return parse_tasks(text, path=path, name=path.stem)


def format_tasks(tasks: TaskSet) -> str:
    """The task file text of ``tasks`` (module docstring layout)."""
    out = [f"{FORMAT_NAME} {VERSION}", f"map {tasks.map_name}", f"height {tasks.height}",
           f"width {tasks.width}", f"agents {tasks.num_agents}"]
    for (r, c), seq in zip(tasks.starts, tasks.sequences, strict=True):
        out.append(f"{r} {c} : " + ", ".join(f"{a} {b}" for a, b in seq))
    return "\n".join(out) + "\n"


def write_tasks(tasks: TaskSet, path: PathLike) -> Path:
    """Write ``tasks`` to ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(format_tasks(tasks), encoding="ascii")
    return path


def resolve_tasks(tasks: TaskSet | PathLike, grid: GridMap) -> TaskSet:
    """A :class:`TaskSet` from an object or a path, checked against ``grid``."""
    path = None
    if not isinstance(tasks, TaskSet):
        path = tasks
        tasks = load_tasks(tasks)
    tasks.check_fits(grid, path=path)
    return tasks


__all__ = ["TaskSet", "format_tasks", "load_tasks", "parse_tasks", "resolve_tasks",
           "write_tasks"]
