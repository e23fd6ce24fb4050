"""A frame builder for animated views: sub-cell robot positions, heading ticks, robot numbers,
planned-path polylines, a selected robot and its highlighted goal, and a tile cache.

:class:`SceneRenderer` draws what the GUI and the GIF/MP4 export show; it works on the same
:class:`~mapf_env.core.grid.GridMap` model as every other part of the package and never changes
any state. Everything is drawn with numpy into an ``(H, W, 3)`` uint8 array:

* the background comes from two cached tiles (free: light with a faint grid line from 8 px up;
  blocked: dark), tiled by one fancy-index over ``grid.passable``;
* paths are axis-aligned polylines (a 4-connected path moves one cell at a time), drawn as one
  vectorised stamp of identical bars per direction;
* goals are empty red squares, the selected robot's goal a thicker, filled square in the
  highlight colour;
* checkpoint sequences (several goals per robot, :mod:`mapf_env.render.checkpoints`): pending
  checkpoints are empty red squares too, visited ones faded with a centre dot, the selected
  robot's in the highlight colour;
* robots are anti-aliased circles, one colour per robot from the basic renderer's cycle (which
  leaves out red: red means "goal"), with a dark tick towards the last move's direction and, when a tile is at least
  :data:`NUMBERS_MIN_TILE` pixels, the robot's number.

Positions may be fractional ``(row, col)`` pairs: a robot half-way between two cells is drawn
half-way between them, which is how the sub-step animation is made (:func:`interpolate`).

Pixel geometry: cell ``(row, col)`` covers pixels ``[row*ts, (row+1)*ts) x [col*ts, (col+1)*ts)``
of a full frame (``ts`` = tile size). A *window* ``(row0, col0, rows, cols)`` renders only that
block of cells (the GUI renders what is visible at large zoom), with ``(row0, col0)`` at pixel 0.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import RenderError
from mapf_env.render import sprites as sp
from mapf_env.render.checkpoints import Checkpoints
from mapf_env.render.sprites import NUMBERS_MIN_TILE, Palette, stamp, text_mask
from mapf_env.types import Action

RGB = tuple[int, int, int]
#: ``(row0, col0, rows, cols)``: the block of cells a frame shows.
Window = tuple[int, int, int, int]

# -- positions --------------------------------------------------------------------------------
def as_coords(grid: GridMap, positions: np.ndarray | Sequence) -> np.ndarray:
    """``(n, 2)`` float64 ``(row, col)`` from flat cell ids ``(n,)`` or coordinates ``(n, 2)``."""
    arr = np.asarray(positions)
    if arr.ndim == 1 or arr.size == 0:
        cells = arr.reshape(-1).astype(np.int64)
        return np.stack(np.divmod(cells, grid.width), axis=1).astype(np.float64)
    if arr.ndim == 2 and arr.shape[1] == 2:
        return arr.astype(np.float64)
    raise RenderError(f"expected flat cell ids (n,) or (row, col) pairs (n, 2), found shape {arr.shape}")


def interpolate(grid: GridMap, before: np.ndarray, after: np.ndarray, fraction: float) -> np.ndarray:
    """Robot coordinates a ``fraction`` (0..1) of the way from cells ``before`` to ``after``.

    Moves are one cell at a time, so the straight line between the two cell centres is the path
    the robot takes.
    """
    a = as_coords(grid, before)
    b = as_coords(grid, after)
    return a + (b - a) * float(fraction)


def headings_between(grid: GridMap, before: np.ndarray, after: np.ndarray,
                     previous: np.ndarray | None = None) -> np.ndarray:
    """Per robot, the :class:`Action` that moved it from ``before`` to ``after`` (cell ids).

    Robots that did not move keep ``previous`` (their last move's direction; ``WAIT`` = no tick).
    """
    before = np.asarray(before, np.int64).reshape(-1)
    after = np.asarray(after, np.int64).reshape(-1)
    delta = after - before
    out = (np.zeros(before.shape, np.int8) if previous is None
           else np.asarray(previous, np.int8).reshape(-1).copy())
    out[delta == -grid.width] = Action.UP
    out[delta == grid.width] = Action.DOWN
    out[delta == -1] = Action.LEFT
    out[delta == 1] = Action.RIGHT
    return out


def heading_history(grid: GridMap, positions: np.ndarray) -> np.ndarray:
    """``(T+1, n)`` headings for a ``(T+1, n)`` history of cells: the last move's direction."""
    positions = np.asarray(positions)
    out = np.zeros(positions.shape, np.int8)
    for t in range(1, positions.shape[0]):
        out[t] = headings_between(grid, positions[t - 1], positions[t], out[t - 1])
    return out


# -- the renderer -----------------------------------------------------------------------------
class SceneRenderer:
    """Draws frames of one grid at one tile size.

    Args:
        grid: the map.
        tile_size: pixels per cell (>= 1).
        palette: colours; the default agrees with the basic renderer's.

    The renderer keeps the full-map background of its tile size; sprites are shared by all
    renderers through a module-level cache keyed by (tile size, palette), as Minigrid's tile cache.
    """

    def __init__(self, grid: GridMap, tile_size: int = 16, palette: Palette | None = None) -> None:
        self.grid = grid
        self.palette = palette if palette is not None else Palette.default()
        self._tile_size = 0
        self._background: np.ndarray | None = None
        self.tile_size = tile_size

    @property
    def tile_size(self) -> int:
        return self._tile_size

    @tile_size.setter
    def tile_size(self, value: int) -> None:
        value = int(value)
        if value < 1:
            raise RenderError(f"expected a tile size >= 1 pixel, found {value}")
        if value != self._tile_size:
            self._tile_size = value
            self._background = None

    # -- geometry ------------------------------------------------------------------------------
    def full_window(self) -> Window:
        return (0, 0, self.grid.height, self.grid.width)

    def frame_shape(self, window: Window | None = None) -> tuple[int, int, int]:
        _, _, rows, cols = window or self.full_window()
        return (rows * self.tile_size, cols * self.tile_size, 3)

    def cell_at(self, x: float, y: float, window: Window | None = None) -> tuple[int, int] | None:
        """The ``(row, col)`` under frame pixel ``(x, y)``, or None outside the map."""
        row0, col0, _, _ = window or self.full_window()
        row = int(np.floor(y / self.tile_size)) + row0
        col = int(np.floor(x / self.tile_size)) + col0
        return (row, col) if self.grid.in_bounds(row, col) else None

    def clip_window(self, window: Window) -> Window:
        """``window`` cut to the map (at least one cell)."""
        row0, col0, rows, cols = (int(v) for v in window)
        row0 = min(max(row0, 0), self.grid.height - 1)
        col0 = min(max(col0, 0), self.grid.width - 1)
        rows = max(1, min(rows, self.grid.height - row0))
        cols = max(1, min(cols, self.grid.width - col0))
        return (row0, col0, rows, cols)

    # -- layers --------------------------------------------------------------------------------
    def background(self, window: Window | None = None) -> np.ndarray:
        """A fresh copy of the grid drawing (free light, blocked dark) of ``window``."""
        sprites = sp.sprites(self.tile_size, self.palette)
        if window is None or tuple(window) == self.full_window():
            if self._background is None:
                self._background = self._tile(sprites, self.full_window())
            return self._background.copy()
        return self._tile(sprites, self.clip_window(window))

    def _tile(self, sprites: sp.Sprites, window: Window) -> np.ndarray:
        row0, col0, rows, cols = window
        ts = self.tile_size
        block = self.grid.passable[row0:row0 + rows, col0:col0 + cols].astype(np.intp)
        tiles = sprites.tiles[block]  # (rows, cols, ts, ts, 3)
        return np.ascontiguousarray(tiles.transpose(0, 2, 1, 3, 4)).reshape(rows * ts, cols * ts, 3)

    def render(
        self,
        positions: np.ndarray | Sequence,
        goals: np.ndarray | Sequence | None = None,
        *,
        headings: np.ndarray | Sequence | None = None,
        paths: Sequence | Mapping[int, np.ndarray] | None = None,
        selected: int | None = None,
        numbers: bool | None = None,
        window: Window | None = None,
        colour_ids: np.ndarray | Sequence | None = None,
        checkpoints: Any = None,
    ) -> np.ndarray:
        """One frame, ``(H, W, 3)`` uint8.

        Args:
            positions: robot cells (flat ids ``(n,)``) or fractional ``(row, col)`` ``(n, 2)``.
            goals: goal cells, one per robot (ids or coordinates), or None.
            headings: per robot an :class:`Action` (the last move; ``WAIT`` draws no tick).
            paths: planned paths (flat cell ids), a sequence with one per robot (None entries
                skipped) or a mapping ``{robot: path}``; drawn as polylines in the robot's colour.
            selected: a robot index: its goal is highlighted and it gets a ring.
            numbers: draw robot numbers; default: when the tile is at least
                :data:`NUMBERS_MIN_TILE` pixels.
            window: render only this block of cells (see the module docstring).
            colour_ids: per robot the index of its colour (default: its position in
                ``positions``), so a robot keeps its colour when others are not drawn.
            checkpoints: the robots' checkpoint sequences (``env.unwrapped.task_state()`` or
                any object with its ``cells``/``offsets``/``cursor``, see
                :mod:`mapf_env.render.checkpoints`): pending ones as empty red squares,
                visited ones faded with a centre dot, the selected robot's in the highlight
                colour. ``goals`` defaults to their current goals.
        """
        window = self.full_window() if window is None else self.clip_window(window)
        frame = self.background(window)
        sprites = sp.sprites(self.tile_size, self.palette)
        origin = np.array(window[:2], np.float64)
        coords = as_coords(self.grid, positions) - origin
        n = coords.shape[0]
        if paths is not None:
            self._draw_paths(frame, sprites, paths, origin)
        if checkpoints is not None:
            checkpoints = Checkpoints.of(checkpoints, n)
            self._draw_checkpoints(frame, sprites, checkpoints, origin, selected)
            if goals is None:
                goals = checkpoints.current()
        if goals is not None:
            goal_xy = as_coords(self.grid, goals) - origin
            if goal_xy.shape[0] != n:
                raise RenderError(f"expected one goal per robot ({n}), found {goal_xy.shape[0]}")
            self._draw_goals(frame, sprites, goal_xy, selected)
        self._draw_robots(frame, sprites, coords, headings, selected, colour_ids)
        if numbers if numbers is not None else self.tile_size >= NUMBERS_MIN_TILE:
            self._draw_numbers(frame, sprites, coords)
        return frame

    def _corners(self, coords: np.ndarray, frame: np.ndarray, margin: int = 1) -> tuple:
        """Integer top-left pixels of tiles at ``coords`` and which of them touch the frame."""
        ts = self.tile_size
        tops = np.rint(coords[:, 0] * ts).astype(np.int64)
        lefts = np.rint(coords[:, 1] * ts).astype(np.int64)
        visible = ((tops > -margin * ts) & (tops < frame.shape[0] + (margin - 1) * ts)
                   & (lefts > -margin * ts) & (lefts < frame.shape[1] + (margin - 1) * ts))
        return tops, lefts, visible

    def _draw_goals(self, frame, sprites, goal_xy, selected) -> None:
        tops, lefts, vis = self._corners(goal_xy, frame)
        colour = np.array(self.palette.goal, np.float32)
        idx = np.flatnonzero(vis)
        if selected is not None:
            idx = idx[idx != selected]
        stamp(frame, tops[idx], lefts[idx], colour, sprites.goal_alpha)
        if selected is not None and 0 <= selected < goal_xy.shape[0]:
            s = np.array([selected])
            stamp(frame, tops[s], lefts[s], np.array(self.palette.highlight, np.float32),
                   sprites.goal_selected_alpha)

    def _draw_checkpoints(self, frame, sprites, checkpoints: Checkpoints, origin, selected) -> None:
        """Checkpoint squares (under the goals, which are drawn after them)."""
        layers = checkpoints.layers(selected)
        red = np.array(self.palette.goal, np.float32)
        gold = np.array(self.palette.highlight, np.float32)
        for key, colour, alpha in (("visited", red, sprites.visited_alpha),
                                   ("pending", red, sprites.goal_alpha),
                                   ("selected_visited", gold, sprites.visited_alpha),
                                   ("selected_pending", gold, sprites.goal_alpha)):
            cells = layers[key]
            if cells.size == 0:
                continue
            tops, lefts, vis = self._corners(as_coords(self.grid, cells) - origin, frame)
            stamp(frame, tops[vis], lefts[vis], colour, alpha)

    def _draw_robots(self, frame, sprites, coords, headings, selected, colour_ids=None) -> None:
        n = coords.shape[0]
        tops, lefts, vis = self._corners(coords, frame)
        idx = np.flatnonzero(vis)
        heads = (np.zeros(n, np.intp) if headings is None
                 else np.asarray(headings, np.intp).reshape(-1))
        if heads.shape[0] != n:
            raise RenderError(f"expected one heading per robot ({n}), found {heads.shape[0]}")
        ids = np.arange(n) if colour_ids is None else np.asarray(colour_ids, np.int64).reshape(-1)
        if ids.shape[0] != n:
            raise RenderError(f"expected one colour id per robot ({n}), found {ids.shape[0]}")
        colour_idx = ids[idx] % len(self.palette.robots)
        stamp(frame, tops[idx], lefts[idx], sprites.robot_rgb[colour_idx, heads[idx]],
               sprites.robot_alpha[heads[idx]])
        if selected is not None and 0 <= selected < n:
            s = np.array([selected])
            stamp(frame, tops[s], lefts[s], np.array(self.palette.highlight, np.float32),
                   sprites.ring)

    def _draw_numbers(self, frame, sprites, coords) -> None:
        ts = self.tile_size
        tops, lefts, vis = self._corners(coords, frame)
        for i in np.flatnonzero(vis):
            text = str(int(i))
            scale = sp.number_scale(ts, len(text))
            if scale == 0:  # a number wider than the tile would hide its neighbours
                continue
            mask = text_mask(text, scale)
            colour = np.array(self.palette.robot(int(i)), np.float32)
            luminance = colour @ np.array([0.299, 0.587, 0.114], np.float32)
            ink = np.full(3, 0.0 if luminance > 150 else 255.0, np.float32)
            top = tops[i] + (ts - mask.shape[0]) // 2
            left = lefts[i] + (ts - mask.shape[1]) // 2
            stamp(frame, np.array([top]), np.array([left]), ink, mask.astype(np.float32))

    def _draw_paths(self, frame, sprites, paths, origin) -> None:
        items = paths.items() if isinstance(paths, Mapping) else enumerate(paths)
        ts, width = self.tile_size, sprites.path_width
        offset = ts // 2 - width // 2
        segments: dict[bool, list[np.ndarray]] = {True: [], False: []}
        colours: dict[bool, list[np.ndarray]] = {True: [], False: []}
        for robot, path in items:
            if path is None or len(path) < 2:
                continue
            xy = as_coords(self.grid, np.asarray(path)).astype(np.int64)
            a, b = xy[:-1], xy[1:]
            moved = np.any(a != b, axis=1)
            a, b = a[moved], b[moved]
            lo = np.minimum(a, b) - origin.astype(np.int64)
            vertical = a[:, 1] == b[:, 1]
            colour = np.array(self.palette.robot(int(robot)), np.float32)
            for vert in (True, False):
                sel = lo[vertical == vert]
                segments[vert].append(sel)
                colours[vert].append(np.broadcast_to(colour, (sel.shape[0], 3)))
        for vert, (h, w) in ((True, (ts + width, width)), (False, (width, ts + width))):
            if not segments[vert]:
                continue
            lo = np.concatenate(segments[vert])
            if lo.shape[0] == 0:
                continue
            rgb = np.concatenate(colours[vert])[:, None, None, :]
            alpha = np.full((h, w), self.palette.path_alpha, np.float32)
            stamp(frame, lo[:, 0] * ts + offset, lo[:, 1] * ts + offset, rgb, alpha)


def render_scene(grid: GridMap, positions, goals=None, *, tile_size: int = 16, **kwargs) -> np.ndarray:
    """One-shot :meth:`SceneRenderer.render` (builds a renderer; reuse one for animations)."""
    return SceneRenderer(grid, tile_size).render(positions, goals, **kwargs)


__all__ = [
    "NUMBERS_MIN_TILE",
    "Palette",
    "SceneRenderer",
    "Window",
    "as_coords",
    "heading_history",
    "headings_between",
    "interpolate",
    "render_scene",
    "text_mask",
]
