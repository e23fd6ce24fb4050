"""The main window of the simulation GUI (the thesis's desktop program, on Qt 6).

Layout: the controls dock on the left, the animated grid in the centre, the robot table dock on
the right and the charts dock at the bottom. Docks can be resized, moved, floated (detached) and
closed; the View menu brings them back.

The window only wires its parts together: :class:`~mapf_env.gui.session.Session` holds the files,
the selection and the history; :class:`~mapf_env.gui.playback.RunController` runs and plays the
episode; :mod:`mapf_env.gui.controls` builds the left pane and the menus; the grid, the table and
the charts draw what the window hands them. Every button and field calls a public method of
:class:`MainWindow` (``open_map``, ``set_buckets``, ``start``, ``step_back``...), so tests and
scripts drive the same code paths as the user. A method whose input is bad shows a message
(non-modal), stores it in :attr:`MainWindow.last_error`, returns False and changes nothing.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QCoreApplication, Qt, QTimer
from PySide6.QtWidgets import QDockWidget, QFileDialog, QMainWindow, QMessageBox, QWidget

from mapf_env.gui.controls import HELP_TEXT, MODEL_CHOICE, PATH_MODES, ControlsPanel, build_menus
from mapf_env.gui.grid_view import GridView
from mapf_env.gui.panels import ChartsPanel, RobotTable
from mapf_env.gui.playback import RunController
from mapf_env.gui.session import TABLE_COLUMNS, Session
from mapf_env.gui.worker import EpisodeWorker


class MainWindow(QMainWindow):
    """The simulation window (module docstring).

    Attributes:
        session: the :class:`~mapf_env.gui.session.Session` (files, selection, history, runs).
        run: the :class:`~mapf_env.gui.playback.RunController` (playing, stepping, the worker;
            ``run.substeps`` and ``run.steps_per_second`` set the animation).
        controls: the :class:`~mapf_env.gui.controls.ControlsPanel` (the left pane's fields).
        last_error: the latest message shown for a bad input or a failed run, else None.
        errors: every such message, oldest first.
        selected: the selected robot, or None.
        path_mode: the path overlay, one of :data:`~mapf_env.gui.controls.PATH_MODES`.
    """

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("mapf_env — multi-agent path finding")
        self.session = Session()
        self.last_error: str | None = None
        self.errors: list[str] = []
        self.message_box: QMessageBox | None = None
        self.selected: int | None = None
        self.path_mode = "none"
        self._charts_dirty = False

        self._timer = QTimer(self)
        self.run = RunController(self.session, self, self._timer, self._make_worker)
        self._timer.timeout.connect(self.run.tick)
        self._chart_timer = QTimer(self)
        self._chart_timer.setSingleShot(True)
        self._chart_timer.timeout.connect(self._charts_due)

        self.grid_view = GridView()
        self.setCentralWidget(self.grid_view)
        self.grid_view.canvas.clicked.connect(lambda r, c: self.select_robot(self.session.robot_at(r, c)))
        self.table = RobotTable()
        self.table.robot_selected.connect(self.select_robot)
        self.charts = ChartsPanel()
        self.controls = ControlsPanel(self)
        build_menus(self, self._build_docks())
        self.resize(1500, 900)
        self._refresh_all()

    def _make_worker(self, run_id: int, env: Any, policy: Any) -> EpisodeWorker:
        worker = EpisodeWorker(run_id, env, policy, self)
        worker.stepped.connect(self.run.on_stepped)
        worker.finished.connect(self.run.on_finished)
        worker.failed.connect(self.run.on_failed)
        worker.started.connect(self.run.on_started)
        return worker

    def _dock(self, title: str, widget: QWidget, area: Qt.DockWidgetArea, name: str) -> QDockWidget:
        dock = QDockWidget(title, self)
        dock.setObjectName(name)
        dock.setWidget(widget)
        dock.setFeatures(QDockWidget.DockWidgetFeature.DockWidgetMovable
                         | QDockWidget.DockWidgetFeature.DockWidgetFloatable
                         | QDockWidget.DockWidgetFeature.DockWidgetClosable)
        self.addDockWidget(area, dock)
        return dock

    def _build_docks(self) -> tuple[QDockWidget, ...]:
        areas = Qt.DockWidgetArea
        self.controls_dock = self._dock("Controls", self.controls, areas.LeftDockWidgetArea,
                                        "controls")
        self.table_dock = self._dock("Robots", self.table, areas.RightDockWidgetArea, "robots")
        self.charts_dock = self._dock("Charts", self.charts, areas.BottomDockWidgetArea, "charts")
        self.charts_dock.visibilityChanged.connect(self._charts_shown)
        self.resizeDocks([self.table_dock], [470], Qt.Orientation.Horizontal)
        self.resizeDocks([self.charts_dock], [260], Qt.Orientation.Vertical)
        return (self.controls_dock, self.table_dock, self.charts_dock)

    # =============================================================================================
    # messages (also the controller's view)
    # =============================================================================================
    def fail(self, message: str) -> bool:
        """Show ``message`` (non-modal), remember it, return False."""
        self.last_error = message
        self.errors.append(message)
        self.statusBar().showMessage(message, 15000)
        if self.message_box is not None:
            self.message_box.close()
        box = QMessageBox(QMessageBox.Icon.Warning, "mapf_env", message, QMessageBox.StandardButton.Ok,
                          self)
        box.setModal(False)
        box.show()
        self.message_box = box
        return False

    def notify(self, message: str) -> None:
        self.statusBar().showMessage(message, 5000)

    def _guard(self, action, *args) -> bool:
        """Run a session change; on a bad input report it and keep everything as it was."""
        try:
            action(*args)
        except (ValueError, OSError) as exc:  # MapfEnvError is a ValueError
            return self.fail(str(exc))
        self.last_error = None
        return True

    def show_help(self) -> str:
        """Show the help (non-modal); returns its text."""
        box = QMessageBox(QMessageBox.Icon.Information, "mapf_env help", HELP_TEXT,
                          QMessageBox.StandardButton.Ok, self)
        box.setTextFormat(Qt.TextFormat.RichText)
        box.setModal(False)
        box.show()
        self.help_box = box
        return HELP_TEXT

    # =============================================================================================
    # files and settings (the buttons' code paths)
    # =============================================================================================
    def _start_dir(self) -> str:
        for candidate in (self.session.scenario_path, self.session.map_path):
            if candidate:
                return str(Path(candidate).parent)
        return os.environ.get("MAPF_ENV_DATA", str(Path.cwd()))

    def choose_map(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open Map File", self._start_dir(),
                                              "MovingAI maps (*.map);;All files (*)")
        if path:
            self.open_map(path)

    def choose_scenario(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open Agents File", self._start_dir(),
                                              "MovingAI scenarios (*.scen);;All files (*)")
        if path:
            self.open_scenario(path)

    def open_map(self, path: str | os.PathLike) -> bool:
        """Load a ``.map`` file; a bad file changes nothing (returns False, shows why)."""
        if not self._guard(self.session.load_map, path):
            return False
        self.run.abandon()
        self.selected = None
        self.grid_view.set_grid(self.session.grid)
        self._refresh_all()
        return True

    def open_scenario(self, path: str | os.PathLike) -> bool:
        """Load a ``.scen`` file for the loaded map; a bad file changes nothing."""
        if not self._guard(self.session.load_scenario, path):
            return False
        self._after_selection()
        return True

    def set_buckets(self, text: str) -> bool:
        """Select agents by bucket (``"0"``, ``"0-9"``, ``"0-2,5"``)."""
        if not self._guard(self.session.set_buckets, text):
            self._sync_controls()
            return False
        self._after_selection()
        return True

    def set_max_agents(self, limit: int | None) -> bool:
        """At most ``limit`` agents of the buckets (0 or None: all)."""
        if not self._guard(self.session.set_max_agents, limit):
            self._sync_controls()
            return False
        self._after_selection()
        return True

    def _after_selection(self) -> None:
        self.run.abandon()
        if self.selected is not None and self.selected >= self.session.num_agents:
            self.selected = None
        self._refresh_all()

    def choose_policy(self, text: str) -> None:
        """The planner combo: a named policy, or a file dialog for a model."""
        if text == MODEL_CHOICE:
            path, _ = QFileDialog.getOpenFileName(self, "Open trained model", self._start_dir(),
                                                  "Models (*.zip *.pt);;All files (*)")
            if not path:
                self._sync_controls()
                return
            text = path
        self.set_policy(text)

    def _setting(self, setter, value) -> bool:
        ok = self._guard(setter, value)
        if ok:
            self.run.abandon()
        self._refresh_all()
        return ok

    def set_policy(self, spec: str) -> bool:
        """``"PBS"``/``"pbs"``, ``"CBS"``, ``"Prioritized (PP)"``/``"pp"``, ``"Random"``, or a model
        file path."""
        return self._setting(self.session.set_policy, spec)

    def set_replan(self, mode: str) -> bool:
        return self._setting(self.session.set_replan, mode)

    def set_time_limit(self, seconds: float) -> bool:
        if float(seconds) == self.session.time_limit:
            return True
        return self._setting(self.session.set_time_limit, seconds)

    def set_max_steps(self, steps: int) -> bool:
        if int(steps) == self.session.max_steps:
            return True
        return self._setting(self.session.set_max_steps, steps)

    def set_task_options(self, task_mode: str = "one_shot", goals: str | None = None,
                         num_checkpoints: int = 1) -> bool:
        """Checkpoint sequences for the next runs (:meth:`Session.set_task_options`)."""
        return self._setting(lambda k: self.session.set_task_options(task_mode, goals, k),
                             num_checkpoints)

    def set_speed(self, steps_per_second: float) -> None:
        self.run.set_speed(steps_per_second)

    def set_path_mode(self, mode: str) -> bool:
        """Path overlay: ``"none"``, ``"selected"`` (the selected robot's plan) or ``"all"``."""
        if mode not in PATH_MODES:
            return self.fail(f"expected a path mode in {list(PATH_MODES)}, found {mode!r}")
        self.path_mode = mode
        self._sync_controls()
        self.update_canvas()
        return True

    # =============================================================================================
    # the run (the controller's buttons)
    # =============================================================================================
    def start(self) -> bool:
        """Play: animate through computed steps and compute new ones until the episode ends."""
        return self.run.start()

    def stop(self) -> None:
        """Pause; the step being computed finishes in the background and is kept."""
        self.run.stop()

    def toggle_run(self) -> None:
        self.run.toggle()

    def step_forward(self) -> bool:
        """One step on: show the next computed step, or compute it."""
        return self.run.step_forward()

    def step_back(self) -> bool:
        """One step back (replay; nothing is recomputed)."""
        return self.run.step_back()

    def jump_to(self, step: int) -> bool:
        """Show ``step``; steps beyond the computed ones are computed first."""
        return self.run.jump_to(step)

    def reset(self) -> None:
        """Back to step 0 of the selection; the next Start is a new run (a new chart line)."""
        self.run.abandon()
        self.session.clear_history()
        self._refresh_all()

    def clear(self) -> None:
        """Reset and forget all chart data."""
        self.reset()
        self.session.clear_runs()
        self.refresh_charts()

    # =============================================================================================
    # selection and view
    # =============================================================================================
    def select_robot(self, robot: int | None) -> bool:
        """Select a robot (its goal highlighted, its table row selected); None clears."""
        if robot is not None:
            robot = int(robot)
            if not 0 <= robot < self.session.num_agents:
                return self.fail(f"expected a robot id in 0..{self.session.num_agents - 1}, "
                                 f"found {robot}")
        self.selected = robot
        self.table.select_robot(robot)
        self.update_canvas()
        self._refresh_status()
        return True

    @property
    def selected_goal(self) -> tuple[int, int] | None:
        """``(row, col)`` of the selected robot's current goal (the highlighted square)."""
        if self.selected is None or self.session.instance is None:
            return None
        return self.session.instance.grid.coord(int(self.session.goals()[self.selected]))

    @property
    def step(self) -> int:
        """The step on display."""
        return self.session.cursor

    def zoom_in(self) -> int:
        tile = self.grid_view.zoom(+1)
        self.update_canvas()
        return tile

    def zoom_out(self) -> int:
        tile = self.grid_view.zoom(-1)
        self.update_canvas()
        return tile

    def zoom_fit(self) -> int:
        if self.session.grid is not None:
            self.grid_view.tile_size = self.grid_view.fit_tile_size(self.session.grid)
            self.grid_view.canvas.set_tile_size(self.grid_view.tile_size)
        self.update_canvas()
        return self.grid_view.tile_size

    # =============================================================================================
    # refresh (the controller's view)
    # =============================================================================================
    def show_step(self) -> None:
        s = self.session
        self.table.set_rows(s.table_rows())
        self.table.setColumnHidden(TABLE_COLUMNS.index("checkpoints"), not s.has_sequences)
        if self.selected is not None:
            self.table.select_robot(self.selected)
        self.update_canvas()
        self._refresh_status()
        self.charts.move_cursor(s.cursor)
        self._schedule_charts()

    def show_progress(self) -> None:
        self._schedule_charts()
        self._refresh_status()

    def show_playing(self) -> None:
        self.controls.show_playing(self.run.playing)

    def _refresh_all(self) -> None:
        self._sync_controls()
        rows_before = self.table.source.rowCount()
        if self.grid_view.canvas.renderer is None and self.session.grid is not None:
            self.grid_view.set_grid(self.session.grid)
        self.show_step()
        if rows_before == 0 and self.table.source.rowCount():
            self._fit_table_dock()
            QTimer.singleShot(0, self.zoom_fit)  # the centre changed size: fit the map again

    def _fit_table_dock(self) -> None:
        """Make the robot dock as wide as the table's columns (once agents appear)."""
        self.table.resizeColumnsToContents()
        width = (self.table.horizontalHeader().length() + self.table.verticalScrollBar().sizeHint().width()
                 + 2 * self.table.frameWidth() + 8)
        self.resizeDocks([self.table_dock], [min(width, self.width() // 2)], Qt.Orientation.Horizontal)

    def update_canvas(self) -> None:
        """Hand the canvas what to draw now (the controller's frame, paths, selection)."""
        s = self.session
        canvas = self.grid_view.canvas
        if s.instance is None or canvas.renderer is None:
            if canvas.renderer is not None:
                canvas.set_scene(np.zeros((0, 2)), None, None, None, None)
            return
        positions, headings, plan_step = self.run.frame()
        paths: Any = None
        if self.path_mode != "none":
            paths = s.plan_paths(plan_step)
            if paths is not None and self.path_mode == "selected":
                paths = {self.selected: paths[self.selected]} if self.selected is not None else None
        canvas.numbers = None if self.controls.numbers_check.isChecked() else False
        canvas.set_scene(positions, s.goals(plan_step), headings, paths, self.selected,
                         s.tasks[plan_step])

    show_frame = update_canvas  # the controller's animation frame: the canvas only

    def _sync_controls(self) -> None:
        self.controls.sync(self.session, self.run.playing, self.path_mode)

    def _refresh_status(self) -> None:
        s = self.session
        text = s.summary()
        if self.selected is not None and s.instance is not None:
            here = s.instance.grid.coord(int(s.history[s.cursor][self.selected]))
            text += f"   robot {self.selected}: at {here}, goal {self.selected_goal}"
        if self.run.planning:
            text += "   planning…"
        self.statusBar().showMessage(text)
        self.controls.show_step(s)

    def _schedule_charts(self) -> None:
        """Redraw the charts soon; bursts of steps and cursor moves share one redraw."""
        self._charts_dirty = True
        if not self._chart_timer.isActive():
            self._chart_timer.start(200)

    def _charts_shown(self, shown: bool) -> None:
        if shown:
            self._schedule_charts()

    def _charts_due(self) -> None:
        if self._charts_dirty and self.charts.isVisible():
            self.refresh_charts()

    def refresh_charts(self) -> None:
        """Redraw the charts now (they otherwise follow the run within 0.2 s)."""
        self._charts_dirty = False
        self.charts.redraw(self.session.runs, self.session.cursor)

    # =============================================================================================
    # export
    # =============================================================================================
    def choose_gif(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export GIF", "episode.gif", "GIF (*.gif);;MP4 (*.mp4)")
        if path:
            self.export_animation(path)

    def export_animation(self, path: str | os.PathLike, **kwargs: Any) -> bool:
        """Write the run so far as a GIF/MP4 (:func:`mapf_env.render.animation.save_animation`)."""
        from mapf_env.render.animation import save_animation

        if self.session.instance is None:
            return self.fail("expected loaded agents to export, found none")
        kwargs.setdefault("selected", self.selected)
        kwargs.setdefault("paths", self.path_mode != "none")
        try:
            save_animation(self.session.trajectory(), path, **kwargs)
        except (ValueError, OSError, RuntimeError) as exc:
            return self.fail(str(exc))
        self.statusBar().showMessage(f"wrote {path}", 8000)
        return True

    def choose_records(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Save records into folder", self._start_dir())
        if path:
            self.save_records(path)

    def save_records(self, folder: str | os.PathLike) -> bool:
        """Write the finished episode's records (JSON, CSV) via :mod:`mapf_env.evaluation`."""
        from mapf_env.evaluation.records import save_records

        if self.session.record is None:
            return self.fail("expected a finished episode to save, found none: run it to the end")
        try:
            save_records([self.session.record], Path(folder), stem="gui_episode")
        except (ValueError, OSError) as exc:
            return self.fail(str(exc))
        return True

    def choose_screenshot(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save screenshot", "mapf_env.png", "PNG (*.png)")
        if path:
            self.screenshot(path)

    def screenshot(self, path: str | os.PathLike, widget: QWidget | None = None) -> Path:
        """Save ``widget.grab()`` (default: the whole window) as an image file."""
        self.update_canvas()
        self.refresh_charts()
        for chart in (self.charts.main, self.charts.nodes):
            chart.draw()
        QCoreApplication.processEvents()
        pixmap = (widget or self).grab()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if not pixmap.save(str(path)):
            raise OSError(f"could not write the screenshot {path}")
        return path

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt's name
        self.run.close()
        super().closeEvent(event)


__all__ = ["HELP_TEXT", "MainWindow"]
