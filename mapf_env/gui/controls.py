"""The left pane and the menus: widgets that call the window's public methods.

:class:`ControlsPanel` builds the *Files*, *Agents*, *Policy*, *Simulation* and *View* groups; every
button and field calls one method of its *target* (the main window: ``open_map``,
``set_buckets``, ``toggle_run``, ``step_back``...), so scripts and tests go through the same code
paths as a user. :meth:`ControlsPanel.sync` writes the session's settings back into the fields with
their signals blocked, so showing a value never sets it again. :func:`build_menus` fills the menu
bar with the same actions and their shortcuts.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMainWindow,
    QMenu,
    QPushButton,
    QScrollArea,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from mapf_env.gui.session import POLICY_CHOICES, REPLAN_CHOICES, Session

MODEL_CHOICE = "Model file…"
PATH_MODES = ("none", "selected", "all")

HELP_TEXT = """\
<h3>mapf_env simulation</h3>
<p><b>1. Files.</b> <i>Open Map File</i> reads a MovingAI <tt>.map</tt>; <i>Open Agents File</i>
a <tt>.scen</tt> that fits it. A file that fails validation changes nothing; the message names
the file, the line and the problem.</p>
<p><b>2. Agents.</b> <i>Bucket</i> takes one or several buckets (<tt>0</tt>, <tt>0-9</tt>,
<tt>0-2,5</tt>); <i>Max. Number Agents</i> keeps at most that many of them in file order
(0 = all).</p>
<p><b>3. Policy.</b> PBS, CBS, prioritized planning, random actions, or a trained model file.
<i>Replan</i>: <tt>every_step</tt> plans from the current state at every step (the thesis);
<tt>on_deviation</tt> replans only when the robots leave the plan; <tt>once</tt> follows the first
plan. <i>Time limit</i> bounds every planner call; a call that runs out leaves the robots on the
previous plan, or waiting.</p>
<p><b>4. Run.</b> <i>Start</i>/<i>Stop</i> plays and pauses (space). Planning runs in the
background; Stop takes effect at once and the step being planned is kept for later.
<i>Step back</i>/<i>Step forward</i> (arrow keys) and <i>Jump to step</i> move through the steps
computed so far (forward past the last one computes new steps). <i>Reset</i> goes back to step 0
and starts a new run (a new line in the charts); <i>Clear</i> also removes all chart data.
Changing the files, buckets, limit or policy resets.</p>
<p><b>5. View.</b> Click a robot (or its goal) to select it: its goal is highlighted and its table
row selected; selecting a table row selects the robot. <i>Paths</i> shows the planned paths.
Zoom with the buttons, + / -, or Ctrl + wheel; drag to pan. Robot numbers appear from 16 pixels
per cell.</p>
<p><b>Table.</b> position/start/goal are (row, col); <i>step</i> is the robot's cost so far (the
step at which it last reached its goal, else the current step); <i>heuristic</i> is its
single-agent shortest path length; click a header to sort.</p>
<p><b>Charts.</b> Planner runtime and sum of costs of each step's plan, one line per run (random
and learned policies: their decision time); node counts in the second tab.</p>
"""


def _button(text: str, slot: Callable[[], Any], tip: str = "") -> QPushButton:
    button = QPushButton(text)
    button.clicked.connect(lambda _checked=False: slot())
    if tip:
        button.setToolTip(tip)
    return button


class ControlsPanel(QScrollArea):
    """The controls dock's content (module docstring); ``target`` is the main window."""

    def __init__(self, target: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.target = target
        panel = QWidget()
        layout = QVBoxLayout(panel)
        for group in (self._files(), self._agents(), self._policy(), self._simulation(),
                      self._view()):
            layout.addWidget(group)
        extra = QHBoxLayout()
        extra.addWidget(_button("Export GIF…", target.choose_gif))
        extra.addWidget(_button("Help", target.show_help))
        layout.addLayout(extra)
        layout.addStretch(1)
        self.setWidgetResizable(True)
        self.setWidget(panel)
        self.setMinimumWidth(260)

    # -- groups -----------------------------------------------------------------------------------
    def _files(self) -> QGroupBox:
        t = self.target
        box = QGroupBox("Files")
        fl = QVBoxLayout(box)
        fl.addWidget(_button("Open Map File…", t.choose_map, "a MovingAI .map file"))
        self.map_label = QLabel("no map")
        self.map_label.setWordWrap(True)
        fl.addWidget(self.map_label)
        fl.addWidget(_button("Open Agents File…", t.choose_scenario,
                             "a MovingAI .scen file for the loaded map"))
        self.scen_label = QLabel("no agents")
        self.scen_label.setWordWrap(True)
        fl.addWidget(self.scen_label)
        return box

    def _agents(self) -> QGroupBox:
        t = self.target
        box = QGroupBox("Agents")
        al = QFormLayout(box)
        self.bucket_edit = QLineEdit("0")
        self.bucket_edit.setToolTip("one or several buckets: 0, 0-9, 0-2,5")
        self.bucket_edit.editingFinished.connect(
            lambda: self.bucket_edit.text() != t.session.bucket_text
            and t.set_buckets(self.bucket_edit.text()))
        al.addRow("Bucket", self.bucket_edit)
        self.max_agents_spin = QSpinBox()
        self.max_agents_spin.setRange(0, 100000)
        self.max_agents_spin.setSpecialValueText("all")
        self.max_agents_spin.setKeyboardTracking(False)
        self.max_agents_spin.valueChanged.connect(t.set_max_agents)
        al.addRow("Max. Number Agents", self.max_agents_spin)
        self.agents_label = QLabel("")
        al.addRow(self.agents_label)
        return box

    def _policy(self) -> QGroupBox:
        t = self.target
        box = QGroupBox("Policy")
        pl = QFormLayout(box)
        self.policy_combo = QComboBox()
        self.policy_combo.addItems([*POLICY_CHOICES, MODEL_CHOICE])
        self.policy_combo.activated.connect(lambda _i: t.choose_policy(self.policy_combo.currentText()))
        pl.addRow("Planner", self.policy_combo)
        self.replan_combo = QComboBox()
        self.replan_combo.addItems(REPLAN_CHOICES)
        self.replan_combo.activated.connect(lambda _i: t.set_replan(self.replan_combo.currentText()))
        pl.addRow("Replan", self.replan_combo)
        self.time_limit_spin = QDoubleSpinBox()
        self.time_limit_spin.setRange(0.01, 3600.0)
        self.time_limit_spin.setDecimals(2)
        self.time_limit_spin.setSuffix(" s")
        self.time_limit_spin.setKeyboardTracking(False)
        self.time_limit_spin.valueChanged.connect(t.set_time_limit)
        pl.addRow("Time limit", self.time_limit_spin)
        self.max_steps_spin = QSpinBox()
        self.max_steps_spin.setRange(1, 100000)
        self.max_steps_spin.setKeyboardTracking(False)
        self.max_steps_spin.valueChanged.connect(t.set_max_steps)
        pl.addRow("Max. steps", self.max_steps_spin)
        return box

    def _simulation(self) -> QGroupBox:
        t = self.target
        box = QGroupBox("Simulation")
        sl = QGridLayout(box)
        self.start_button = _button("Start Sim", t.toggle_run, "start / stop (space)")
        self.start_button.setCheckable(True)
        sl.addWidget(self.start_button, 0, 0, 1, 2)
        sl.addWidget(_button("◀ Step back", t.step_back, "left arrow"), 1, 0)
        sl.addWidget(_button("Step forward ▶", t.step_forward, "right arrow"), 1, 1)
        self.jump_spin = QSpinBox()
        self.jump_spin.setRange(0, 100000)
        sl.addWidget(self.jump_spin, 2, 0)
        sl.addWidget(_button("Jump to step", lambda: t.jump_to(self.jump_spin.value())), 2, 1)
        sl.addWidget(_button("Reset", t.reset, "back to step 0, new run"), 3, 0)
        sl.addWidget(_button("Clear", t.clear, "reset and remove all chart data"), 3, 1)
        self.speed_spin = QDoubleSpinBox()
        self.speed_spin.setRange(0.1, 50.0)
        self.speed_spin.setValue(t.run.steps_per_second)
        self.speed_spin.setSuffix(" steps/s")
        self.speed_spin.valueChanged.connect(t.set_speed)
        sl.addWidget(QLabel("Speed"), 4, 0)
        sl.addWidget(self.speed_spin, 4, 1)
        self.step_label = QLabel("step 0 / 0")
        sl.addWidget(self.step_label, 5, 0, 1, 2)
        return box

    def _view(self) -> QGroupBox:
        t = self.target
        box = QGroupBox("View")
        vl = QGridLayout(box)
        vl.addWidget(_button("Zoom in", t.zoom_in, "+ or Ctrl + wheel"), 0, 0)
        vl.addWidget(_button("Zoom out", t.zoom_out, "- or Ctrl + wheel"), 0, 1)
        self.paths_combo = QComboBox()
        self.paths_combo.addItems(PATH_MODES)
        self.paths_combo.activated.connect(lambda _i: t.set_path_mode(self.paths_combo.currentText()))
        vl.addWidget(QLabel("Paths"), 1, 0)
        vl.addWidget(self.paths_combo, 1, 1)
        self.numbers_check = QCheckBox("robot numbers when zoomed in")
        self.numbers_check.setChecked(True)
        self.numbers_check.toggled.connect(lambda _on: t.update_canvas())
        vl.addWidget(self.numbers_check, 2, 0, 1, 2)
        return box

    # -- showing the state ------------------------------------------------------------------------
    def sync(self, session: Session, playing: bool, path_mode: str) -> None:
        """Show the session's settings (signals blocked: showing a value does not set it)."""
        s = session
        widgets = (self.bucket_edit, self.max_agents_spin, self.policy_combo, self.replan_combo,
                   self.time_limit_spin, self.max_steps_spin, self.paths_combo, self.start_button)
        for w in widgets:
            w.blockSignals(True)
        try:
            self.bucket_edit.setText(s.bucket_text)
            self.max_agents_spin.setValue(s.max_agents or 0)
            last = self.policy_combo.count() - 1
            index = self.policy_combo.findText(s.policy_label)
            if index < 0:
                self.policy_combo.setItemText(last, f"Model: {s.policy_label}")
                index = last
            else:
                self.policy_combo.setItemText(last, MODEL_CHOICE)
            self.policy_combo.setCurrentIndex(index)
            self.replan_combo.setCurrentText(s.replan)
            self.time_limit_spin.setValue(s.time_limit)
            self.max_steps_spin.setValue(s.max_steps)
            self.paths_combo.setCurrentText(path_mode)
            self.show_playing(playing)
        finally:
            for w in widgets:
                w.blockSignals(False)
        self.map_label.setText(f"map: {Path(s.map_path).name}" if s.map_path else "no map")
        self.scen_label.setText(f"agents: {Path(s.scenario_path).name}" if s.scenario_path
                                else "no agents")
        if s.scenario is not None:
            self.agents_label.setText(f"{s.num_agents} robots selected "
                                      f"(file: {s.scenario.num_agents} in "
                                      f"{len(s.scenario.bucket_ids())} buckets)")
        else:
            self.agents_label.setText("")

    def show_playing(self, playing: bool) -> None:
        blocked = self.start_button.blockSignals(True)
        self.start_button.setChecked(playing)
        self.start_button.setText("Stop Sim" if playing else "Start Sim")
        self.start_button.blockSignals(blocked)

    def show_step(self, session: Session) -> None:
        s = session
        self.step_label.setText(f"step {s.cursor} / {s.last_step}" + (" (end)" if s.done else ""))
        self.jump_spin.setMaximum(max(s.last_step, s.max_steps))


def _action(window: QMainWindow, menu: QMenu, text: str, slot: Callable[[], Any],
            shortcut: str | QKeySequence | QKeySequence.StandardKey | None = None) -> QAction:
    action = QAction(text, window)
    if shortcut is not None:
        action.setShortcut(QKeySequence(shortcut))
    action.triggered.connect(lambda _checked=False: slot())
    menu.addAction(action)
    return action


def build_menus(window: Any, docks: tuple = ()) -> None:
    """File, Simulation, View (with a toggle per dock) and Help menus calling ``window``'s methods."""
    bar = window.menuBar()
    file = bar.addMenu("&File")
    _action(window, file, "Open &Map File…", window.choose_map, QKeySequence.StandardKey.Open)
    _action(window, file, "Open &Agents File…", window.choose_scenario, "Ctrl+Shift+O")
    file.addSeparator()
    _action(window, file, "Export &GIF…", window.choose_gif)
    _action(window, file, "Save &Records…", window.choose_records)
    _action(window, file, "Save &Screenshot…", window.choose_screenshot)
    file.addSeparator()
    _action(window, file, "&Quit", window.close, QKeySequence.StandardKey.Quit)
    sim = bar.addMenu("&Simulation")
    _action(window, sim, "Start / Stop", window.toggle_run, "Space")
    _action(window, sim, "Step forward", window.step_forward, "Right")
    _action(window, sim, "Step back", window.step_back, "Left")
    _action(window, sim, "Reset", window.reset, "Ctrl+R")
    _action(window, sim, "Clear", window.clear)
    view = bar.addMenu("&View")
    _action(window, view, "Zoom in", window.zoom_in, QKeySequence.StandardKey.ZoomIn)
    _action(window, view, "Zoom out", window.zoom_out, QKeySequence.StandardKey.ZoomOut)
    _action(window, view, "Fit map", window.zoom_fit, "Ctrl+0")
    view.addSeparator()
    for dock in docks:
        view.addAction(dock.toggleViewAction())
    help_menu = bar.addMenu("&Help")
    _action(window, help_menu, "&Help", window.show_help, QKeySequence.StandardKey.HelpContents)


__all__ = ["HELP_TEXT", "MODEL_CHOICE", "PATH_MODES", "ControlsPanel", "build_menus"]
