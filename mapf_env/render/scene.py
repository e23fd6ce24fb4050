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

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.errors import RenderError
from mapf_env.render import colors as basic
from mapf_env.types import Action

RGB = tuple[int, int, int]
#: ``(row0, col0, rows, cols)``: the block of cells a frame shows.
Window = tuple[int, int, int, int]

#: Smallest tile size (pixels) at which robot numbers are drawn.
NUMBERS_MIN_TILE = 16
#: Smallest tile size at which heading ticks are drawn (below it they would be one pixel).
TICKS_MIN_TILE = 6
#: Smallest tile size at which the background shows grid lines.
GRID_LINES_MIN_TILE = 8


@dataclass(frozen=True)
class Palette:
    """Colours of a scene (RGB, 0..255); the defaults are the basic renderer's
    (:mod:`mapf_env.render.frame`), so a robot has the same colour in every view."""

    free: RGB = basic.FREE_COLOR
    blocked: RGB = basic.BLOCKED_COLOR
    grid_line: RGB = (218, 218, 218)
    goal: RGB = basic.GOAL_COLOR
    highlight: RGB = basic.SELECTED_COLOR
    tick: RGB = basic.HEADING_COLOR
    robots: tuple[RGB, ...] = basic.AGENT_COLORS
    path_alpha: float = 0.75

    @classmethod
    def default(cls) -> Palette:
        return cls()

    def robot(self, index: int) -> RGB:
        return self.robots[int(index) % len(self.robots)]


# -- the 3x5 digit font for robot numbers ---------------------------------------------------------
_DIGITS = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111",
    "3": "111001111001111", "4": "101101111001001", "5": "111100111001111",
    "6": "111100111101111", "7": "111001001001001", "8": "111101111101111",
    "9": "111101111001111",
}


def text_mask(text: str, scale: int = 1) -> np.ndarray:
    """``(5*scale, (4*len-1)*scale)`` bool mask of ``text`` (digits only) in the 3x5 font."""
    glyphs = []
    for k, ch in enumerate(text):
        if ch not in _DIGITS:
            raise RenderError(f"expected digits only, found {ch!r} in {text!r}")
        if k:
            glyphs.append(np.zeros((5, 1), dtype=bool))
        glyphs.append(np.array([c == "1" for c in _DIGITS[ch]], dtype=bool).reshape(5, 3))
    mask = np.concatenate(glyphs, axis=1) if glyphs else np.zeros((5, 0), dtype=bool)
    return np.kron(mask, np.ones((scale, scale), dtype=bool)).astype(bool)


# -- sprites -----------------------------------------------------------------------------------
def _coverage(ts: int, inside, samples: int = 4) -> np.ndarray:
    """Per-pixel fraction (float32) of a ``ts x ts`` tile where ``inside(y, x)`` holds.

    ``y, x`` are arrays of sample points in tile units (0..1), supersampled for anti-aliasing.
    """
    offsets = (np.arange(samples) + 0.5) / samples
    pix = np.arange(ts)
    y = (pix[:, None, None, None] + offsets[None, None, :, None]) / ts
    x = (pix[None, :, None, None] + offsets[None, None, None, :]) / ts
    y, x = np.broadcast_arrays(y, x)
    return inside(y, x).mean(axis=(2, 3)).astype(np.float32)


class _Sprites:
    """All sprites for one (tile size, palette); built once, shared by every renderer."""

    def __init__(self, ts: int, palette: Palette) -> None:
        self.ts = ts
        free = np.array(palette.free, np.float32)
        blocked = np.array(palette.blocked, np.float32)
        free_tile = np.broadcast_to(free, (ts, ts, 3)).copy()
        if ts >= GRID_LINES_MIN_TILE:
            free_tile[-1, :] = palette.grid_line
            free_tile[:, -1] = palette.grid_line
        self.tiles = np.stack([np.broadcast_to(blocked, (ts, ts, 3)), free_tile]).astype(np.uint8)

        circle = _coverage(ts, lambda y, x: (y - 0.5) ** 2 + (x - 0.5) ** 2 <= 0.38**2)
        ring = _coverage(ts, lambda y, x: ((y - 0.5) ** 2 + (x - 0.5) ** 2 >= 0.40**2)
                         & ((y - 0.5) ** 2 + (x - 0.5) ** 2 <= 0.50**2))
        half = max(0.5 / ts, 0.06)
        ticks = np.zeros((len(Action), ts, ts), np.float32)
        if ts >= TICKS_MIN_TILE:
            # From near the centre to just past the circle's rim, in the move's direction.
            # From inside the circle to just past its rim, in the move's direction; the inner
            # end stays clear of the robot number in the middle.
            for action, inside in (
                (Action.UP, lambda y, x: (abs(x - 0.5) <= half) & (y >= 0.04) & (y <= 0.24)),
                (Action.DOWN, lambda y, x: (abs(x - 0.5) <= half) & (y <= 0.96) & (y >= 0.76)),
                (Action.LEFT, lambda y, x: (abs(y - 0.5) <= half) & (x >= 0.04) & (x <= 0.24)),
                (Action.RIGHT, lambda y, x: (abs(y - 0.5) <= half) & (x <= 0.96) & (x >= 0.76)),
            ):
                ticks[action] = _coverage(ts, inside)
        colours = np.array(palette.robots, np.float32)  # (k, 3)
        tick = np.array(palette.tick, np.float32)
        # robot_rgb[k, heading]: robot colour k with the heading's tick painted over it.
        t = ticks[None, :, :, :, None]
        self.robot_rgb = colours[:, None, None, None, :] * (1 - t) + tick * t
        self.robot_alpha = np.maximum(circle[None], ticks)  # (headings, ts, ts)
        self.ring = ring

        border = max(1, round(ts / 8))
        inset = 1 if ts >= 6 else 0
        self.goal_alpha = _square(ts, inset, border)
        self.goal_selected_alpha = np.maximum(_square(ts, inset, 2 * border),
                                              0.35 * _square(ts, inset, ts))
        self.path_width = max(1, round(ts / 8))


def _number_scale(ts: int, digits: int) -> int:
    """The largest font scale at which ``digits`` digits fit inside a robot (0: none fits).

    Glyphs are 3x5 pixels with a 1-pixel gap; the text may take 72% of the tile's width and half
    its height, or at scale 1 the tile's width less a pixel either side.
    """
    width = 4 * digits - 1
    scale = min(int(0.72 * ts) // width, (ts // 2) // 5)
    if scale >= 1:
        return scale
    return 1 if width <= ts - 2 else 0


def _square(ts: int, inset: int, border: int) -> np.ndarray:
    """Alpha of a square outline ``border`` pixels thick, ``inset`` pixels inside the tile."""
    alpha = np.zeros((ts, ts), np.float32)
    lo, hi = inset, ts - inset
    alpha[lo:hi, lo:hi] = 1.0
    b = min(border, (hi - lo) // 2)
    if hi - lo - 2 * b > 0:
        alpha[lo + b:hi - b, lo + b:hi - b] = 0.0
    return alpha


_SPRITE_CACHE: dict[tuple[int, Palette], _Sprites] = {}
_SPRITE_LOCK = threading.Lock()


def _sprites(ts: int, palette: Palette) -> _Sprites:
    key = (ts, palette)
    sprites = _SPRITE_CACHE.get(key)
    if sprites is None:
        sprites = _Sprites(ts, palette)
        with _SPRITE_LOCK:
            if len(_SPRITE_CACHE) > 32:  # zooming through many sizes: keep memory bounded
                _SPRITE_CACHE.clear()
            sprites = _SPRITE_CACHE.setdefault(key, sprites)
    return sprites


def _stamp(frame: np.ndarray, tops: np.ndarray, lefts: np.ndarray, rgb: np.ndarray,
           alpha: np.ndarray) -> None:
    """Alpha-blend sprites into ``frame`` in place, clipped to the frame.

    Args:
        tops, lefts: ``(k,)`` integer pixel corners.
        rgb: ``(k, h, w, 3)`` or ``(h, w, 3)`` float colours.
        alpha: ``(k, h, w)`` or ``(h, w)`` coverage in 0..1.

    Overlapping sprites read the frame as it was before this call; where they overlap, the last
    one wins (robots only overlap slightly, mid-rotation).
    """
    k = tops.shape[0]
    if k == 0:
        return
    h, w = alpha.shape[-2:]
    rows = np.asarray(tops, np.int64)[:, None, None] + np.arange(h)[None, :, None]
    cols = np.asarray(lefts, np.int64)[:, None, None] + np.arange(w)[None, None, :]
    rows, cols = np.broadcast_arrays(rows, cols)
    alpha = np.broadcast_to(alpha, (k, h, w))
    rgb = np.broadcast_to(rgb, (k, h, w, 3))
    keep = ((rows >= 0) & (rows < frame.shape[0]) & (cols >= 0) & (cols < frame.shape[1])
            & (alpha > 0))
    r, c = rows[keep], cols[keep]
    a = alpha[keep][:, None]
    blended = frame[r, c].astype(np.float32) * (1 - a) + rgb[keep] * a
    frame[r, c] = np.clip(blended + 0.5, 0, 255).astype(np.uint8)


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
        sprites = _sprites(self.tile_size, self.palette)
        if window is None or tuple(window) == self.full_window():
            if self._background is None:
                self._background = self._tile(sprites, self.full_window())
            return self._background.copy()
        return self._tile(sprites, self.clip_window(window))

    def _tile(self, sprites: _Sprites, window: Window) -> np.ndarray:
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
        """
        window = self.full_window() if window is None else self.clip_window(window)
        frame = self.background(window)
        sprites = _sprites(self.tile_size, self.palette)
        origin = np.array(window[:2], np.float64)
        coords = as_coords(self.grid, positions) - origin
        n = coords.shape[0]
        if paths is not None:
            self._draw_paths(frame, sprites, paths, origin)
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
        _stamp(frame, tops[idx], lefts[idx], colour, sprites.goal_alpha)
        if selected is not None and 0 <= selected < goal_xy.shape[0]:
            s = np.array([selected])
            _stamp(frame, tops[s], lefts[s], np.array(self.palette.highlight, np.float32),
                   sprites.goal_selected_alpha)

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
        _stamp(frame, tops[idx], lefts[idx], sprites.robot_rgb[colour_idx, heads[idx]],
               sprites.robot_alpha[heads[idx]])
        if selected is not None and 0 <= selected < n:
            s = np.array([selected])
            _stamp(frame, tops[s], lefts[s], np.array(self.palette.highlight, np.float32),
                   sprites.ring)

    def _draw_numbers(self, frame, sprites, coords) -> None:
        ts = self.tile_size
        tops, lefts, vis = self._corners(coords, frame)
        for i in np.flatnonzero(vis):
            text = str(int(i))
            scale = _number_scale(ts, len(text))
            if scale == 0:  # a number wider than the tile would hide its neighbours
                continue
            mask = text_mask(text, scale)
            colour = np.array(self.palette.robot(int(i)), np.float32)
            luminance = colour @ np.array([0.299, 0.587, 0.114], np.float32)
            ink = np.full(3, 0.0 if luminance > 150 else 255.0, np.float32)
            top = tops[i] + (ts - mask.shape[0]) // 2
            left = lefts[i] + (ts - mask.shape[1]) // 2
            _stamp(frame, np.array([top]), np.array([left]), ink, mask.astype(np.float32))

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
            _stamp(frame, lo[:, 0] * ts + offset, lo[:, 1] * ts + offset, rgb, alpha)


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
