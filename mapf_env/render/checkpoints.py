"""Robots' checkpoint sequences as the renderer reads them: :class:`Checkpoints`.

The env's contract (``env.unwrapped.task_state()``, :class:`mapf_env.envs.tasks.TaskState`) is
three arrays: ``cells`` (int32 flat ids of all checkpoints, agent-major), ``offsets`` (``N + 1``)
and ``cursor`` (``N``): agent ``i``'s checkpoints are ``cells[offsets[i]:offsets[i+1]]``, the
ones before ``cursor[i]`` are visited, and its current goal is the one at ``cursor[i]`` (the last
one once ``cursor[i]`` equals the sequence length, i.e. all are visited). Anything with those
three attributes (and optionally ``mode``) is accepted; :meth:`Checkpoints.of` validates it once
and copies it, so a frame never sees a half-updated state.

What a frame draws (:meth:`~mapf_env.render.scene.SceneRenderer.render`): every pending
checkpoint as an empty red square, the current goal as the goal square, visited checkpoints
faded with a centre dot, and the selected robot's checkpoints in the highlight colour. In
``mode="lifelong"`` visited checkpoints pile up over thousands of steps, so only the selected
robot's visited ones are drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mapf_env.errors import RenderError


@dataclass(frozen=True)
class Checkpoints:
    """A validated copy of a task state (module docstring)."""

    cells: np.ndarray
    offsets: np.ndarray
    cursor: np.ndarray
    mode: str = "one_shot"

    @classmethod
    def of(cls, state: Any, num_agents: int | None = None) -> Checkpoints:
        """Validate ``state`` (``cells``, ``offsets``, ``cursor``; optional ``mode``)."""
        if isinstance(state, Checkpoints) and (num_agents is None or state.num_agents == num_agents):
            return state
        try:
            cells = np.array(state.cells, dtype=np.int64).reshape(-1)
            offsets = np.array(state.offsets, dtype=np.int64).reshape(-1)
            cursor = np.array(state.cursor, dtype=np.int64).reshape(-1)
        except AttributeError as exc:
            raise RenderError("expected checkpoints with cells, offsets and cursor arrays "
                              f"(env.unwrapped.task_state()), found {type(state).__name__}") from exc
        n = cursor.shape[0]
        if num_agents is not None and n != num_agents:
            raise RenderError(f"expected checkpoints of {num_agents} robots, found {n}")
        if offsets.shape[0] != n + 1 or offsets[0] != 0 or offsets[-1] != cells.shape[0]:
            raise RenderError(f"expected offsets of length {n + 1} from 0 to {cells.shape[0]}, "
                              f"found {offsets.tolist()[:8]}")
        lengths = np.diff(offsets)
        if (lengths < 1).any():
            raise RenderError(f"expected at least one checkpoint per robot, found none for robot "
                              f"{int(np.flatnonzero(lengths < 1)[0])}")
        if ((cursor < 0) | (cursor > lengths)).any():
            bad = int(np.flatnonzero((cursor < 0) | (cursor > lengths))[0])
            raise RenderError(f"expected cursor[{bad}] in 0..{int(lengths[bad])}, found "
                              f"{int(cursor[bad])}")
        return cls(cells, offsets, cursor, str(getattr(state, "mode", "one_shot")))

    @property
    def num_agents(self) -> int:
        return int(self.cursor.shape[0])

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def owners(self) -> np.ndarray:
        """Per checkpoint, the robot it belongs to."""
        return np.repeat(np.arange(self.num_agents), self.lengths)

    def visited(self) -> np.ndarray:
        """Per checkpoint, whether its robot has visited it."""
        owner = self.owners()
        return np.arange(self.cells.shape[0]) - self.offsets[owner] < self.cursor[owner]

    def current(self) -> np.ndarray:
        """``(N,)`` each robot's current goal cell (its last checkpoint once all are visited)."""
        index = np.minimum(self.cursor, self.lengths - 1)
        return self.cells[self.offsets[:-1] + index]

    def of_agent(self, agent: int) -> tuple[np.ndarray, int]:
        """Robot ``agent``'s checkpoint cells in order, and how many of them are visited."""
        a = int(agent)
        return self.cells[self.offsets[a]:self.offsets[a + 1]], int(self.cursor[a])

    def subset(self, rows: np.ndarray | Any) -> Checkpoints:
        """The checkpoints of robots ``rows`` only (in that order), e.g. the live ones."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        lengths = self.lengths[rows]
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        cells = (np.concatenate([self.cells[self.offsets[r]:self.offsets[r + 1]] for r in rows])
                 if rows.size else np.zeros(0, np.int64))
        return Checkpoints(cells, offsets, self.cursor[rows].copy(), self.mode)

    def layers(self, selected: int | None) -> dict[str, np.ndarray]:
        """Cells to draw, by layer: ``pending`` and ``visited`` (the other robots' checkpoints),
        ``selected_pending`` and ``selected_visited`` (the selected robot's). A pending current
        goal is the goal layer's, so it is in none of these; a robot's last checkpoint once all
        are visited is its goal *and* visited (the goal square gets the visited dot)."""
        owner = self.owners()
        visited = self.visited()
        index = np.arange(self.cells.shape[0]) - self.offsets[owner]
        is_current = index == np.minimum(self.cursor, self.lengths - 1)[owner]
        mine = owner == selected if selected is not None else np.zeros_like(visited)
        pending = ~visited & ~is_current
        others_visited = visited & ~mine
        if self.mode == "lifelong":
            others_visited &= False
        return {
            "pending": self.cells[pending & ~mine],
            "visited": self.cells[others_visited],
            "selected_pending": self.cells[pending & mine],
            "selected_visited": self.cells[visited & mine],
        }


__all__ = ["Checkpoints"]
