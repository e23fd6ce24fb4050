"""The env's frame builder: :func:`draw_frame`, a pure function of the map and the positions.

It draws through the same :class:`~mapf_env.render.scene.SceneRenderer` as the GUI and the replay
export, so every view shows the same picture: free cells light, blocked cells dark, each agent a
filled circle in its own colour (a cycle that leaves out red), each goal an empty red square, an
optional tick towards each agent's heading, optional planned paths as polylines, and an optional
selected agent ringed in gold. Cell ``(row, col)`` covers pixels
``[row*ts, (row+1)*ts) x [col*ts, (col+1)*ts)``. Renderers (with their map background) are kept
per (map, tile size) in a small LRU cache; sprites are cached by the scene module.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import RenderError
from mapf_env.render.checkpoints import Checkpoints
from mapf_env.render.colors import (
    AGENT_COLORS,
    BLOCKED_COLOR,
    FREE_COLOR,
    GOAL_COLOR,
    HEADING_COLOR,
    RGB,
    SELECTED_COLOR,
    agent_color,
)
from mapf_env.render.scene import SceneRenderer

_RENDERERS: OrderedDict[tuple, SceneRenderer] = OrderedDict()
_RENDERERS_LOCK = threading.Lock()


def renderer_for(grid: GridMap, tile_size: int) -> SceneRenderer:
    """A cached renderer of ``grid`` at ``tile_size`` pixels per cell."""
    key = (id(grid), hash(grid), int(tile_size))
    with _RENDERERS_LOCK:
        renderer = _RENDERERS.get(key)
        if renderer is not None and renderer.grid is grid:
            _RENDERERS.move_to_end(key)
            return renderer
    renderer = SceneRenderer(grid, int(tile_size))
    with _RENDERERS_LOCK:
        _RENDERERS[key] = renderer
        while len(_RENDERERS) > 8:
            _RENDERERS.popitem(last=False)
    return renderer


def draw_frame(grid: GridMap, positions: np.ndarray | Sequence | None,
               goals: np.ndarray | Sequence | None, *, tile_size: int = 8,
               headings: np.ndarray | Sequence | None = None, paths: Sequence | None = None,
               selected: int | None = None, agent_ids: np.ndarray | Sequence | None = None,
               checkpoints: Any = None) -> np.ndarray:
    """Draw one frame.

    Args:
        grid: the map.
        positions: agents' cells, flat ids ``(n,)`` or ``(row, col)`` pairs ``(n, 2)``.
        goals: goal cells, one per agent (same forms), or None; drawn beneath the agents.
        tile_size: pixels per cell.
        headings: optional per-agent action of the last move (1 up, 2 down, 3 left, 4 right;
            0 draws no tick).
        paths: optional per-agent sequences of cells, drawn as polylines in the agent's colour.
        selected: optional index (into ``positions``) of an agent to ring in gold; its goal is
            drawn in gold too.
        agent_ids: optional colour index per agent (default ``0..n-1``), so that an agent keeps
            its colour when others are not drawn.
        checkpoints: optional checkpoint sequences (``env.unwrapped.task_state()``, see
            :mod:`mapf_env.render.checkpoints`), one per agent drawn — or one per agent of the
            env, then ``agent_ids`` picks the drawn agents' (the live ones).

    Returns:
        ``(H * tile_size, W * tile_size, 3)`` uint8, a fresh array.
    """
    positions = np.zeros(0, np.int64) if positions is None else positions
    _check_inside(grid, positions, "positions")
    if goals is not None:
        _check_inside(grid, goals, "goals")
    if selected is not None and not 0 <= int(selected) < len(np.asarray(positions)):
        raise RenderError(f"expected selected in 0..{len(np.asarray(positions)) - 1}, found {selected}")
    if checkpoints is not None:
        checkpoints = Checkpoints.of(checkpoints)
        n = len(np.asarray(positions))
        if checkpoints.num_agents != n and agent_ids is not None:
            checkpoints = checkpoints.subset(np.asarray(agent_ids))
    return renderer_for(grid, tile_size).render(
        positions, goals, headings=headings, paths=paths, selected=selected, numbers=False,
        colour_ids=agent_ids, checkpoints=checkpoints)


def _check_inside(grid: GridMap, cells: np.ndarray | Sequence, label: str) -> None:
    arr = np.asarray(cells)
    if arr.size == 0:
        return
    if arr.ndim == 1:
        inside = (arr >= 0) & (arr < grid.num_cells)
    elif arr.ndim == 2 and arr.shape[1] == 2:
        inside = ((arr[:, 0] >= 0) & (arr[:, 0] < grid.height) & (arr[:, 1] >= 0)
                  & (arr[:, 1] < grid.width))
    else:
        raise RenderError(f"expected {label} as flat cell ids (n,) or (row, col) pairs (n, 2), "
                         f"found shape {arr.shape}")
    if not inside.all():
        raise RenderError(f"expected {label} inside the {grid.height}x{grid.width} map")


__all__ = [
    "AGENT_COLORS", "BLOCKED_COLOR", "FREE_COLOR", "GOAL_COLOR", "HEADING_COLOR", "RGB",
    "SELECTED_COLOR", "agent_color", "draw_frame", "renderer_for",
]
