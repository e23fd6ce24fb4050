"""The centre view: the grid, robots, goals, checkpoints and paths, drawn by :class:`SceneRenderer`.

The widget sits in a scroll area and is as large as the whole map at the current zoom, but each
paint renders only the cells in the exposed rectangle, so large zoom levels stay cheap. Zoom keeps
the cell under the mouse (wheel) or the centre of the view (buttons) in place; dragging with the
left or middle button pans; a click without dragging selects the robot (or the goal) under it.
Ctrl + wheel zooms.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from PySide6.QtCore import QPoint, QRect, QSize, Qt, Signal
from PySide6.QtGui import QImage, QMouseEvent, QPainter, QWheelEvent
from PySide6.QtWidgets import QScrollArea, QSizePolicy, QWidget

from mapf_env.core.grid import GridMap
from mapf_env.render.scene import SceneRenderer

#: Tile sizes the zoom buttons step through (pixels per cell).
ZOOM_LEVELS: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16, 20, 24, 32, 40, 48, 64)


class GridCanvas(QWidget):
    """Paints one scene; the window sets what to show with :meth:`set_scene`."""

    clicked = Signal(int, int)  # row, col of a click (press and release within 4 px)
    panned = Signal(int, int)  # dx, dy of a drag, in screen pixels

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.renderer: SceneRenderer | None = None
        self.positions: np.ndarray = np.zeros((0, 2))
        self.goals: np.ndarray | None = None
        self.headings: np.ndarray | None = None
        self.paths: list | None = None
        self.selected: int | None = None
        self.checkpoints: Any = None  # the robots' checkpoint sequences, or None
        self.numbers: bool | None = None  # None: the renderer decides by tile size
        self._press: QPoint | None = None
        self._last = QPoint()
        self.setSizePolicy(QSizePolicy.Policy.Fixed, QSizePolicy.Policy.Fixed)
        self.setMouseTracking(False)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)

    # -- content ----------------------------------------------------------------------------------
    def set_grid(self, grid: GridMap | None, tile_size: int) -> None:
        self.renderer = None if grid is None else SceneRenderer(grid, tile_size)
        self.positions = np.zeros((0, 2))
        self.goals = self.headings = self.paths = self.checkpoints = None
        self.selected = None
        self._resize()

    def set_tile_size(self, tile_size: int) -> None:
        if self.renderer is not None:
            self.renderer.tile_size = tile_size
        self._resize()

    def set_scene(self, positions: np.ndarray, goals: np.ndarray | None,
                  headings: np.ndarray | None, paths: Any, selected: int | None,
                  checkpoints: Any = None) -> None:
        self.positions, self.goals, self.headings = positions, goals, headings
        self.paths, self.selected, self.checkpoints = paths, selected, checkpoints
        self.update()

    def _resize(self) -> None:
        if self.renderer is None:
            self.setFixedSize(QSize(400, 300))
        else:
            h, w, _ = self.renderer.frame_shape()
            self.setFixedSize(QSize(w, h))
        self.update()

    def frame(self, rect: QRect | None = None) -> tuple[np.ndarray, QPoint] | None:
        """The rendered pixels of ``rect`` (widget coordinates, whole cells) and their origin."""
        if self.renderer is None:
            return None
        ts = self.renderer.tile_size
        rect = rect if rect is not None else self.rect()
        row0, col0 = max(0, rect.top() // ts), max(0, rect.left() // ts)
        rows = rect.bottom() // ts - row0 + 1
        cols = rect.right() // ts - col0 + 1
        window = self.renderer.clip_window((row0, col0, rows, cols))
        if len(self.positions):
            pixels = self.renderer.render(self.positions, self.goals, headings=self.headings,
                                          paths=self.paths, selected=self.selected, window=window,
                                          numbers=self.numbers, checkpoints=self.checkpoints)
        else:
            pixels = self.renderer.background(window)
        return pixels, QPoint(window[1] * ts, window[0] * ts)

    # -- Qt ---------------------------------------------------------------------------------------
    def paintEvent(self, event) -> None:  # noqa: N802 - Qt's name
        painter = QPainter(self)
        rendered = self.frame(event.rect())
        if rendered is None:
            painter.fillRect(event.rect(), self.palette().window())
            painter.drawText(self.rect(), Qt.AlignmentFlag.AlignCenter,
                             "Open a map file (.map) and an agents file (.scen)")
            return
        pixels, origin = rendered
        pixels = np.ascontiguousarray(pixels)
        image = QImage(pixels.data, pixels.shape[1], pixels.shape[0], pixels.strides[0],
                       QImage.Format.Format_RGB888)
        painter.drawImage(origin, image)
        painter.end()

    def mousePressEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        if event.button() in (Qt.MouseButton.LeftButton, Qt.MouseButton.MiddleButton):
            self._press = event.globalPosition().toPoint()
            self._last = self._press
            event.accept()
        else:
            super().mousePressEvent(event)

    def mouseMoveEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        if self._press is None:
            return super().mouseMoveEvent(event)
        point = event.globalPosition().toPoint()
        delta, self._last = point - self._last, point
        if (point - self._press).manhattanLength() > 4:
            self.setCursor(Qt.CursorShape.ClosedHandCursor)
            self.panned.emit(delta.x(), delta.y())
        event.accept()

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        press, self._press = self._press, None
        self.unsetCursor()
        if press is None:
            return super().mouseReleaseEvent(event)
        moved = (event.globalPosition().toPoint() - press).manhattanLength()
        point = event.position().toPoint()
        if self.renderer is not None and moved <= 4:
            cell = self.renderer.cell_at(point.x(), point.y())
            if cell is not None:
                self.clicked.emit(*cell)
        event.accept()


class GridView(QScrollArea):
    """The canvas in a scroll area, with zoom and drag-to-pan."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.canvas = GridCanvas()
        self.setWidget(self.canvas)
        self.setWidgetResizable(False)
        self.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.tile_size = 8
        self.canvas.panned.connect(self.pan)

    def fit_tile_size(self, grid: GridMap) -> int:
        """The largest zoom level at which the whole map fits the viewport."""
        vp = self.viewport().size()
        fit = min(max(vp.width(), 200) // grid.width, max(vp.height(), 150) // grid.height)
        levels = [z for z in ZOOM_LEVELS if z <= max(fit, ZOOM_LEVELS[0])]
        return levels[-1]

    def set_grid(self, grid: GridMap | None) -> None:
        if grid is not None:
            self.tile_size = self.fit_tile_size(grid)
        self.canvas.set_grid(grid, self.tile_size)

    def zoom(self, steps: int, anchor: QPoint | None = None) -> int:
        """Move ``steps`` zoom levels (positive: in) keeping ``anchor`` (viewport px) in place."""
        current = min(range(len(ZOOM_LEVELS)), key=lambda k: abs(ZOOM_LEVELS[k] - self.tile_size))
        new = ZOOM_LEVELS[max(0, min(len(ZOOM_LEVELS) - 1, current + int(steps)))]
        if new == self.tile_size or self.canvas.renderer is None:
            self.tile_size = new
            return new
        anchor = anchor if anchor is not None else QPoint(self.viewport().width() // 2,
                                                          self.viewport().height() // 2)
        hbar, vbar = self.horizontalScrollBar(), self.verticalScrollBar()
        canvas_pt = self.canvas.mapFrom(self.viewport(), anchor)
        fx = canvas_pt.x() / max(1, self.canvas.width())
        fy = canvas_pt.y() / max(1, self.canvas.height())
        self.tile_size = new
        self.canvas.set_tile_size(new)
        hbar.setValue(int(fx * self.canvas.width() - anchor.x()))
        vbar.setValue(int(fy * self.canvas.height() - anchor.y()))
        return new

    def pan(self, dx: int, dy: int) -> None:
        self.horizontalScrollBar().setValue(self.horizontalScrollBar().value() - dx)
        self.verticalScrollBar().setValue(self.verticalScrollBar().value() - dy)

    def wheelEvent(self, event: QWheelEvent) -> None:  # noqa: N802
        """Ctrl + wheel zooms about the mouse; the wheel alone scrolls."""
        if event.modifiers() & Qt.KeyboardModifier.ControlModifier:
            delta = event.angleDelta().y()
            if delta:
                self.zoom(1 if delta > 0 else -1, event.position().toPoint())
            event.accept()
        else:
            super().wheelEvent(event)


__all__ = ["ZOOM_LEVELS", "GridCanvas", "GridView"]
