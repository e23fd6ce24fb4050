"""A pygame window that shows RGB frames (the env's ``human`` render mode).

Headless-safe: on a Linux machine without ``DISPLAY`` / ``WAYLAND_DISPLAY`` (a CI box, an ssh
session) and without an explicit ``SDL_VIDEODRIVER``, SDL's ``dummy`` driver is selected, so the
window exists off-screen and nothing fails. pygame is an optional dependency (``mapf_env[viz]``);
its absence raises :class:`gymnasium.error.DependencyNotInstalled` on first use, not at import.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

from mapf_env.errors import RenderError


def _headless() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _import_pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    if _headless():
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise DependencyNotInstalled(
            "render_mode='human' needs pygame: pip install 'mapf_env[viz]'") from exc
    return pygame


class HumanWindow:
    """A window sized to the first frame it shows; ``fps`` caps the display rate (None: no cap).

    Closing the window by hand (the title bar's close button) hides it; the next :meth:`show`
    reopens it.
    """

    def __init__(self, title: str = "mapf_env", fps: float | None = None) -> None:
        self.title = title
        self.fps = fps
        self._pygame: Any = None   # the pygame module, imported on the first show
        self._screen: Any = None
        self._clock: Any = None

    @property
    def is_open(self) -> bool:
        return self._screen is not None

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` (``(H, W, 3)`` uint8) and process pending window events."""
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise RenderError(f"expected an (H, W, 3) uint8 frame, found {frame.shape} "
                             f"{frame.dtype}")
        pg = self._pygame or _import_pygame()
        self._pygame = pg
        size = (frame.shape[1], frame.shape[0])
        if self._screen is None or self._screen.get_size() != size:
            if not pg.display.get_init():
                pg.display.init()
            pg.display.set_caption(self.title)
            self._screen = pg.display.set_mode(size)
            self._clock = pg.time.Clock()
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.close()
                return
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self._screen.blit(surface, (0, 0))
        pg.display.flip()
        if self.fps:
            self._clock.tick(self.fps)

    def close(self) -> None:
        if self._pygame is not None and self._screen is not None:
            self._pygame.display.quit()
        self._screen = None
        self._clock = None
