"""Sprites of the scene renderer: colours, the tiny font, and alpha-blended stamping.

Everything :class:`~mapf_env.render.scene.SceneRenderer` stamps into a frame is built here once per
(tile size, palette) and shared through a module-level cache (as Minigrid's tile cache): the two
background tiles, anti-aliased robot circles with their heading ticks, the selection ring, the
goal and checkpoint squares, and a 3x5 pixel font for robot numbers and frame captions.

Checkpoint squares (the thesis draws checkpoints as empty red squares): a pending checkpoint is
the goal's empty square; a *visited* one is the same square at :attr:`Palette.visited_alpha`
with a filled dot in its centre, so it reads as "done" at every tile size from 3 px up.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from mapf_env.errors import RenderError
from mapf_env.render import colors as basic
from mapf_env.types import Action

RGB = tuple[int, int, int]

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
    #: opacity of a visited checkpoint's square (its centre dot is opaque)
    visited_alpha: float = 0.45
    caption: RGB = (250, 250, 250)
    caption_ink: RGB = (40, 40, 44)

    @classmethod
    def default(cls) -> Palette:
        return cls()

    def robot(self, index: int) -> RGB:
        return self.robots[int(index) % len(self.robots)]


# -- the 3x5 font for robot numbers and captions ---------------------------------------------------
_GLYPHS = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111",
    "3": "111001111001111", "4": "101101111001001", "5": "111100111001111",
    "6": "111100111101111", "7": "111001001001001", "8": "111101111101111",
    "9": "111101111001111",
    # the few letters and signs a caption needs ("step 12/50")
    "s": "011100010001110", "t": "111010010010010", "e": "111100111100111",
    "p": "111101111100100", "/": "001001010100100", ":": "000010000010000",
    " ": "000000000000000",
}


def text_mask(text: str, scale: int = 1) -> np.ndarray:
    """``(5*scale, (4*len-1)*scale)`` bool mask of ``text`` in the 3x5 font (digits, and the
    characters of ``"step /:"``)."""
    glyphs = []
    for k, ch in enumerate(text):
        if ch not in _GLYPHS:
            raise RenderError(f"expected digits or one of {''.join(sorted(_GLYPHS)[10:])!r}, "
                              f"found {ch!r} in {text!r}")
        if k:
            glyphs.append(np.zeros((5, 1), dtype=bool))
        glyphs.append(np.array([c == "1" for c in _GLYPHS[ch]], dtype=bool).reshape(5, 3))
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


class Sprites:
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
        # A visited checkpoint: the goal square, faded, with a filled centre dot (>= 1 px).
        dot = max(1, round(ts / 4))
        lo = (ts - dot) // 2
        centre = np.zeros((ts, ts), np.float32)
        centre[lo:lo + dot, lo:lo + dot] = 1.0
        self.visited_alpha = np.maximum(palette.visited_alpha * self.goal_alpha, centre)


def number_scale(ts: int, digits: int) -> int:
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


_SPRITE_CACHE: dict[tuple[int, Palette], Sprites] = {}
_SPRITE_LOCK = threading.Lock()


def sprites(ts: int, palette: Palette) -> Sprites:
    key = (ts, palette)
    sprites = _SPRITE_CACHE.get(key)
    if sprites is None:
        sprites = Sprites(ts, palette)
        with _SPRITE_LOCK:
            if len(_SPRITE_CACHE) > 32:  # zooming through many sizes: keep memory bounded
                _SPRITE_CACHE.clear()
            sprites = _SPRITE_CACHE.setdefault(key, sprites)
    return sprites


def stamp(frame: np.ndarray, tops: np.ndarray, lefts: np.ndarray, rgb: np.ndarray,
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


__all__ = [
    "GRID_LINES_MIN_TILE", "NUMBERS_MIN_TILE", "TICKS_MIN_TILE", "Palette", "RGB", "Sprites",
    "number_scale", "sprites", "stamp", "text_mask",
]
