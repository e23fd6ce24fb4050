# Over 500 lines: 28 tests of one window, each a GUI action through the methods its buttons
# call; they share the module-scoped Qt application and the fixtures below.
"""The simulation GUI, driven through the methods its buttons call (QT_QPA_PLATFORM=offscreen)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("PySide6")
from conftest import data_file  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from mapf_env.gui.session import Session  # noqa: E402

TINY_MAP = """type octile
height 4
width 7
map
.......
.@@.@@.
.......
...@...
"""
# bucket, map, width, height, start x, start y, goal x, goal y, optimal length
TINY_ROWS = [
    (0, 0, 0, 6, 2, 8.0),
    (0, 6, 0, 0, 2, 8.0),
    (1, 0, 3, 6, 3, 6.0),
    (1, 6, 3, 0, 3, 6.0),
    (2, 3, 0, 3, 2, 2.0),
]


def write_scen(path: Path, rows, map_name="tiny.map", width=7, height=4) -> Path:
    lines = ["version 1"]
    for bucket, sx, sy, gx, gy, length in rows:
        lines.append(f"{bucket}\t{map_name}\t{width}\t{height}\t{sx}\t{sy}\t{gx}\t{gy}\t{length:.8f}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def qapp():
    return QApplication.instance() or QApplication([])


@pytest.fixture
def files(tmp_path):
    map_path = tmp_path / "tiny.map"
    map_path.write_text(TINY_MAP)
    return map_path, write_scen(tmp_path / "tiny.scen", TINY_ROWS)


@pytest.fixture
def window(qapp):
    from mapf_env.gui import MainWindow

    win = MainWindow()
    win.resize(1200, 800)
    win.show()
    qapp.processEvents()
    yield win
    win.close()
    win.deleteLater()
    qapp.processEvents()


@pytest.fixture
def loaded(window, files):
    map_path, scen_path = files
    assert window.open_map(map_path), window.last_error
    assert window.open_scenario(scen_path), window.last_error
    assert window.set_buckets("0-2")
    # CBS: optimal and complete on this tiny map, so the episode always ends.
    assert window.set_policy("CBS")
    assert window.set_time_limit(10.0)
    window.run.steps_per_second = 20.0  # playback speed only; keeps the tests short
    return window


def table(window) -> list[dict[str, str]]:
    model = window.table.source
    from mapf_env.gui.session import TABLE_COLUMNS

    return [{c: model.cell_text(r, c) for c in TABLE_COLUMNS} for r in range(model.rowCount())]


# -- blocking helpers: the window never blocks, the tests wait for its worker thread ---------
def wait_until(condition, timeout: float) -> bool:
    """Process Qt events until ``condition()`` holds; False if ``timeout`` seconds pass first
    (a bound that keeps a broken run from hanging the suite, not a measurement)."""
    import time

    from PySide6.QtCore import QCoreApplication, QEventLoop

    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 20)
        time.sleep(0.002)
    QCoreApplication.processEvents()
    return True


def run_steps(window, n: int, wait: bool = True, timeout: float | None = None) -> int:
    """Compute ``n`` more steps through the window's worker (as playing does); with ``wait``
    wait for them and show the last one. Returns how many arrived (fewer when the episode ended
    or failed)."""
    s, run = window.session, window.run
    before = s.last_step
    if not run.compute(n) or not wait:
        return 0
    limit = timeout if timeout is not None else n * (s.time_limit + 5.0) + 30.0
    wait_until(lambda: s.last_step >= before + n or s.done or run.worker is None, limit)
    run.show(s.last_step)
    return s.last_step - before


def wait_idle(window, timeout: float = 30.0) -> bool:
    """Until no animation runs and every requested step has arrived."""
    return wait_until(lambda: window.run.idle, timeout)


# -- files and selection ----------------------------------------------------------------------
def test_load_map_and_scenario_fill_the_table(loaded):
    rows = table(loaded)
    assert len(rows) == 5
    assert rows[0] == {"id": "0", "position": "(0,0)", "start": "(0,0)", "goal": "(2,6)",
                       "checkpoints": "", "step": "0", "last action": "", "heuristic": "8",
                       "bucket": "0"}
    assert [r["bucket"] for r in rows] == ["0", "0", "1", "1", "2"]
    assert rows[4]["heuristic"] == "2"  # (0,3) -> (2,3) around nothing: straight down
    assert loaded.step == 0 and loaded.session.last_step == 0


def test_buckets_and_max_agents_change_the_robots_shown(loaded):
    assert loaded.set_buckets("1")
    assert [r["id"] for r in table(loaded)] == ["0", "1"]
    assert table(loaded)[0]["start"] == "(3,0)"
    assert loaded.set_buckets("0,2")
    assert [r["start"] for r in table(loaded)] == ["(0,0)", "(0,6)", "(0,3)"]
    assert loaded.set_max_agents(2)
    assert len(table(loaded)) == 2
    assert loaded.set_max_agents(0)  # 0 = all of the buckets
    assert len(table(loaded)) == 3
    assert loaded.controls.bucket_edit.text() == "0,2" and loaded.controls.max_agents_spin.value() == 0


# -- running, stepping, selecting ---------------------------------------------------------------
def test_run_steps_step_back_and_jump(loaded):
    assert run_steps(loaded, 3) == 3
    assert loaded.step == 3 and loaded.session.last_step == 3
    positions3 = [r["position"] for r in table(loaded)]
    assert loaded.step_back()
    assert loaded.step == 2
    grid = loaded.session.instance.grid
    expected = [f"({r},{c})" for r, c in grid.coords(loaded.session.history[2])]
    assert [r["position"] for r in table(loaded)] == expected
    assert loaded.controls.step_label.text().startswith("step 2 / 3")
    assert loaded.jump_to(0)
    assert [r["position"] for r in table(loaded)] == [r["start"] for r in table(loaded)]
    assert loaded.step_forward() and wait_idle(loaded)
    assert loaded.step == 1
    assert loaded.jump_to(3)
    assert [r["position"] for r in table(loaded)] == positions3
    # Every recorded move is one cell or a wait.
    coords = np.stack([grid.coords(h) for h in loaded.session.history])
    assert np.abs(np.diff(coords, axis=0)).sum(axis=2).max() <= 1


def test_step_forward_at_the_end_computes_a_step(loaded):
    assert loaded.step_forward()
    assert wait_idle(loaded, 30)
    assert loaded.step == 1 and loaded.session.last_step == 1
    assert loaded.jump_to(3) and wait_idle(loaded, 30)
    assert loaded.step == 3 and loaded.session.last_step == 3


def test_select_robot_highlights_goal_and_row(loaded):
    run_steps(loaded, 1)
    assert loaded.select_robot(3)
    assert loaded.selected == 3
    assert loaded.selected_goal == (3, 0)
    assert loaded.table.selected_robot() == 3
    assert loaded.grid_view.canvas.selected == 3
    assert "robot 3" in loaded.statusBar().currentMessage()
    # A table row selects the robot.
    loaded.table.selectRow(loaded.table.proxy.mapFromSource(loaded.table.source.index(1, 0)).row())
    assert loaded.selected == 1 and loaded.selected_goal == (2, 0)
    # A mouse click on a robot in the grid selects it; a click on its goal too.
    from PySide6.QtCore import QPoint, Qt
    from PySide6.QtTest import QTest

    r, c = loaded.session.instance.grid.coord(int(loaded.session.positions()[4]))
    canvas = loaded.grid_view.canvas
    ts = canvas.renderer.tile_size
    QTest.mouseClick(canvas, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier,
                     QPoint(c * ts + ts // 2, r * ts + ts // 2))
    assert loaded.selected == 4 and loaded.table.selected_robot() == 4
    loaded.grid_view.canvas.clicked.emit(2, 6)  # robot 0's goal (if nobody stands there)
    assert loaded.selected in (0, loaded.session.robot_at(2, 6))
    assert not loaded.select_robot(99)
    assert "0..4" in loaded.last_error


def test_selected_goal_is_drawn_highlighted(loaded):
    from mapf_env.render.frame import SELECTED_COLOR

    loaded.select_robot(2)
    pixels, origin = loaded.grid_view.canvas.frame()
    ts = loaded.grid_view.canvas.renderer.tile_size
    r, c = loaded.selected_goal
    assert tuple(pixels[r * ts + 1 - origin.y(), c * ts + ts // 2 - origin.x()]) == SELECTED_COLOR


def test_episode_to_the_end_table_sums_to_the_records_soc(loaded):
    assert loaded.start()
    assert wait_until(lambda: loaded.session.record is not None and not loaded.run.playing, 60)
    record = loaded.session.record
    assert record.success
    assert loaded.step == loaded.session.last_step == record.num_steps
    rows = table(loaded)
    assert all(r["position"] == r["goal"] for r in rows)
    assert sum(int(r["step"]) for r in rows) == record.sum_of_costs
    assert loaded.table.isColumnHidden(4)   # one goal per robot: no checkpoints column
    # The charts: one line for the run, one point per planner call, the planner's own numbers.
    loaded.refresh_charts()
    runtime = loaded.charts.main.series(0)
    soc = loaded.charts.main.series(1)
    assert list(runtime) == ["CBS #1"] == list(soc)
    x, y = soc["CBS #1"]
    calls = [s for s in record.steps if s.planner_stats is not None]
    assert len(x) == len(calls)
    assert y.tolist() == [float(s.planner_stats.sum_of_costs) for s in calls]
    assert np.all(runtime["CBS #1"][1] >= 0)
    assert not loaded.start()  # over: Reset to run again


def test_reset_and_clear_keep_or_drop_chart_lines(loaded):
    run_steps(loaded, 2)
    loaded.reset()
    assert loaded.step == 0 and loaded.session.last_step == 0
    assert [r["position"] for r in table(loaded)] == [r["start"] for r in table(loaded)]
    assert loaded.set_policy("pp")
    run_steps(loaded, 2)
    loaded.refresh_charts()
    assert sorted(loaded.charts.main.series(0)) == ["CBS #1", "Prioritized (PP) #2"]
    loaded.clear()
    assert loaded.session.runs == [] and loaded.charts.main.series(0) == {}


def test_named_specs_with_options_are_policies_not_model_files():
    from mapf_env.gui.session import POLICY_CHOICES, Session

    session = Session()
    assert session.set_policy("Learned in LaCAM") == "Learned in LaCAM"
    assert session.policy_spec == POLICY_CHOICES["Learned in LaCAM"] == "learned:shield=lacam"
    assert session._model_policy is None  # rebuilt per run, like every named policy
    assert session.set_policy("PIBT + guide paths") == "PIBT + guide paths"
    assert session.policy_spec == "pibt:guide=true"
    session.set_policy("PIBT:lanes=2")
    assert session.policy_spec == "pibt:lanes=2" and session._model_policy is None


def test_stop_pauses_and_start_resumes(loaded):
    assert loaded.set_policy("random")
    assert loaded.start()
    assert wait_until(lambda: loaded.step >= 2, 30)
    loaded.stop()
    assert not loaded.run.playing and loaded.controls.start_button.text() == "Start Sim"
    wait_idle(loaded, 10)
    frozen = loaded.session.last_step
    wait_until(lambda: False, 0.3)  # events flow, nothing advances
    assert loaded.session.last_step == frozen
    loaded.toggle_run()
    assert loaded.run.playing
    wait_until(lambda: loaded.session.last_step > frozen, 30)
    assert loaded.session.last_step > frozen
    loaded.stop()


def test_path_overlay_and_zoom(loaded):
    run_steps(loaded, 1)
    loaded.jump_to(0)
    assert loaded.set_path_mode("all")
    paths = loaded.grid_view.canvas.paths
    assert paths is not None and len(paths) == 5
    assert paths[0][0] == loaded.session.history[0][0]  # drawn from where the robot is
    assert loaded.set_path_mode("selected") and loaded.grid_view.canvas.paths is None
    loaded.select_robot(1)
    assert list(loaded.grid_view.canvas.paths) == [1]
    assert not loaded.set_path_mode("sideways")
    before = loaded.grid_view.tile_size
    assert loaded.zoom_in() > before
    assert loaded.zoom_out() == before


# -- checkpoints (issue 14): a stand-in for env.unwrapped.task_state() -------------------------
def with_checkpoints(session, monkeypatch):
    """Give every run's env a stand-in ``task_state()``: robot i's checkpoints are its start and
    its goal, visited in order when it stands on them (the start at once)."""
    from mapf_env.envs.tasks import TaskState

    real_new_env = session.new_env

    def new_env():
        env = real_new_env()
        inst = session.instance
        n = inst.num_agents
        cells = np.stack([inst.starts, inst.goals], axis=1).reshape(-1).astype(np.int32)
        cursor = np.zeros(n, np.int32)

        def task_state():
            here = env.unwrapped.instance().starts
            for i in range(n):
                while cursor[i] < 2 and cells[2 * i + cursor[i]] == here[i]:
                    cursor[i] += 1
            return TaskState(cells, np.arange(0, 2 * n + 1, 2, dtype=np.int32), cursor.copy())

        env.task_state = task_state
        return env

    monkeypatch.setattr(session, "new_env", new_env)


def test_checkpoints_are_drawn_and_listed(loaded, monkeypatch, tmp_path):
    from mapf_env.render.frame import GOAL_COLOR, SELECTED_COLOR

    with_checkpoints(loaded.session, monkeypatch)
    assert run_steps(loaded, 1) == 1
    loaded.jump_to(0)
    assert {r["checkpoints"] for r in table(loaded)} == {"1/2"}   # the starts: visited at once
    assert not loaded.table.isColumnHidden(4)
    assert loaded.grid_view.canvas.checkpoints is not None
    assert loaded.start()
    assert wait_until(lambda: loaded.session.record is not None and not loaded.run.playing, 60)
    rows = table(loaded)
    assert {r["checkpoints"] for r in rows} == {"2/2"}
    assert all(r["position"] == r["goal"] for r in rows)
    assert sum(int(r["step"]) for r in rows) == loaded.session.record.sum_of_costs

    def start_centre():
        pixels, origin = loaded.grid_view.canvas.frame()
        ts = loaded.grid_view.canvas.renderer.tile_size
        return tuple(pixels[ts // 2 - origin.y(), ts // 2 - origin.x()])  # robot 0's start (0,0)

    assert start_centre() == GOAL_COLOR          # visited: the red dot
    loaded.select_robot(0)
    assert start_centre() == SELECTED_COLOR      # the selected robot's checkpoints: highlighted
    out = tmp_path / "checkpoints.gif"
    assert loaded.export_animation(out, substeps=2, tile_size=12)
    assert loaded.session.trajectory().tasks is not None


def test_lifelong_random_goals_through_the_env(loaded):
    """The real env's task_state(): generated goals keep coming, the table follows them."""
    assert loaded.set_task_options("lifelong", "random", 2)
    assert loaded.set_policy("PBS")
    assert run_steps(loaded, 8) == 8
    s = loaded.session
    assert all(t is not None for t in s.tasks) and s.tasks[-1].mode == "lifelong"
    grid = s.instance.grid
    last = s.tasks[-1]
    counts = list(zip(last.cursor, last.lengths, strict=True))
    for row, goal, (done, total) in zip(table(loaded), grid.coords(last.current()), counts,
                                        strict=True):
        assert row["goal"] == f"({goal[0]},{goal[1]})"
        assert row["checkpoints"] == f"{done}/{total}" and total >= 2
    assert loaded.grid_view.canvas.checkpoints is s.tasks[-1]
    assert not loaded.set_task_options("lifelong", None)   # a scenario's goals would not follow
    assert "generated goals" in loaded.last_error
    assert not loaded.set_task_options("sometimes")
    assert s.env_options["task_mode"] == "lifelong"       # unchanged by the refused calls


# -- bad input changes nothing ------------------------------------------------------------------
def test_bad_map_file_leaves_state_and_shows_message(loaded, tmp_path):
    grid, scen, n = loaded.session.grid, loaded.session.scenario, loaded.session.num_agents
    run_steps(loaded, 1)
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 3\nwidth 7\nmap\n.......\n.......\n")
    assert not loaded.open_map(bad)
    assert "bad.map" in loaded.last_error
    assert loaded.message_box is not None and loaded.message_box.isVisible()
    assert loaded.message_box.text() == loaded.last_error
    assert loaded.session.grid is grid and loaded.session.scenario is scen
    assert loaded.session.num_agents == n and loaded.session.last_step == 1
    assert loaded.controls.map_label.text() == "map: tiny.map"
    assert not loaded.open_map(tmp_path / "missing.map")
    assert loaded.session.grid is grid


def test_bad_scenario_files_leave_state(loaded, tmp_path):
    scen = loaded.session.scenario
    other_size = write_scen(tmp_path / "big.scen", TINY_ROWS, width=8)
    assert not loaded.open_scenario(other_size)
    assert "width" in loaded.last_error and "big.scen" in loaded.last_error
    on_wall = write_scen(tmp_path / "wall.scen", [(0, 1, 1, 0, 0, 1.0)])
    assert not loaded.open_scenario(on_wall)
    assert "passable" in loaded.last_error and "line 2" in loaded.last_error
    garbage = tmp_path / "garbage.scen"
    garbage.write_text("version 1\n0\ttiny.map\t7\t4\tx\t0\t1\t1\t1.0\n")
    assert not loaded.open_scenario(garbage)
    assert "garbage.scen" in loaded.last_error
    assert not loaded.open_scenario(tmp_path / "tiny.map")
    assert loaded.session.scenario is scen and len(table(loaded)) == 5


def test_bad_settings_leave_state(loaded):
    assert not loaded.set_buckets("7")
    assert "bucket" in loaded.last_error
    assert not loaded.set_buckets("zero")
    assert loaded.session.buckets == [0, 1, 2] and loaded.controls.bucket_edit.text() == "0-2"
    assert not loaded.set_max_agents(-3)
    assert not loaded.set_policy("astar-but-not-registered")
    assert not loaded.set_policy("/no/such/model.zip")
    assert loaded.session.policy_label == "CBS" and loaded.controls.policy_combo.currentText() == "CBS"
    assert not loaded.set_replan("sometimes")
    assert not loaded.set_time_limit(-1)
    assert loaded.session.time_limit == 10.0 and len(table(loaded)) == 5


def test_scenario_before_map_is_refused(window, files):
    assert not window.open_scenario(files[1])
    assert "map" in window.last_error
    assert not window.start() and not window.step_forward()
    assert run_steps(window, 2) == 0


# -- screenshot and help ------------------------------------------------------------------------
def test_screenshot_is_written_and_not_blank(loaded, tmp_path):
    from PIL import Image

    run_steps(loaded, 2)
    loaded.select_robot(0)
    path = loaded.screenshot(tmp_path / "gui.png")
    with Image.open(path) as im:
        pixels = np.asarray(im.convert("RGB"))
    assert pixels.shape[0] > 300 and pixels.shape[1] > 500
    colours = np.unique(pixels.reshape(-1, 3), axis=0).shape[0]
    assert colours > 50, f"only {colours} distinct colours: a blank window?"
    grid_png = loaded.screenshot(tmp_path / "grid.png", loaded.grid_view.canvas)
    with Image.open(grid_png) as im:
        canvas = np.asarray(im.convert("RGB"))
    assert np.unique(canvas.reshape(-1, 3), axis=0).shape[0] > 5


def test_export_gif_of_the_run(loaded, tmp_path):
    from PIL import Image

    run_steps(loaded, 3)
    out = tmp_path / "run.gif"
    assert loaded.export_animation(out, substeps=4, tile_size=16)
    with Image.open(out) as im:
        assert im.n_frames <= 3 * 4 + 1 and im.n_frames >= 4


def test_help_is_shown_without_blocking(window):
    text = window.show_help()
    assert "Bucket" in text and "Max. Number Agents" in text
    assert window.help_box.isVisible()


# -- the session without Qt ---------------------------------------------------------------------
def test_session_setters_validate_before_changing(files):
    session = Session()
    session.load_map(files[0])
    session.load_scenario(files[1])
    assert session.num_agents == 2  # bucket 0
    with pytest.raises(ValueError, match="bucket"):
        session.set_buckets("5")
    assert session.buckets == [0] and session.num_agents == 2
    session.set_buckets("0-2")
    assert session.table_rows()[4].bucket == 2


# -- the thesis setting: warehouse, even-1, buckets 0-9 -----------------------------------------
def test_warehouse_even1_through_the_gui(window):
    map_path = data_file("maps", "warehouse-10-20-10-2-1.map")
    scen_path = data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen")
    assert window.open_map(map_path) and window.open_scenario(scen_path)
    assert window.set_buckets("0-9") and window.session.num_agents == 100
    assert window.set_max_agents(30) and window.session.num_agents == 30
    assert window.set_policy("PBS") and window.set_time_limit(30.0)
    assert run_steps(window, 4) == 4
    assert window.step == 4
    rows = table(window)
    assert {r["bucket"] for r in rows} <= {str(b) for b in range(10)}
    scen = window.session.scenario
    first = scen.select(buckets=range(10))[0]
    assert rows[0]["start"] == f"({scen.starts[first][0]},{scen.starts[first][1]})"


def test_command_line_options_go_through_the_window_methods(window, files):
    from mapf_env.gui.app import build_parser, configure

    map_path, scen_path = files
    args = build_parser().parse_args(["--map", str(map_path), "--scen", str(scen_path),
                                      "--buckets", "0-1", "--agents", "3", "--policy", "cbs",
                                      "--replan", "once", "--time-limit", "5",
                                      "--goals", "random", "--checkpoints", "3"])
    configure(window, args)
    assert window.session.env_options == {"goals": "random", "num_checkpoints": 3}
    assert window.last_error is None
    assert window.session.num_agents == 3 and window.session.buckets == [0, 1]
    assert window.session.policy_label == "CBS" and window.session.replan == "once"
    assert window.controls.time_limit_spin.value() == 5.0


class SlowPlanner:
    """A planner that searches until its deadline: it honours the time limit and cancellation
    exactly as the real planners do (``Deadline.expired()``). With ``hold`` set, a call that has
    ended waits for that event before it returns, so a test can see the call still running
    without looking at a clock."""

    name = "slow"
    hold: threading.Event | None = None

    def __init__(self) -> None:
        self.calls = 0
        self.cancelled = False

    def solve(self, instance, *, time_limit=60.0, seed=None):
        import time

        from mapf_env.planners.base import Deadline, PlannerStats, PlanResult

        self.calls += 1
        deadline = Deadline(time_limit)
        while not deadline.expired():
            time.sleep(0.005)
        self.cancelled = deadline.cancel is not None and deadline.cancel.is_set()
        if SlowPlanner.hold is not None:
            SlowPlanner.hold.wait()
        return PlanResult("timeout", [], PlannerStats("slow", runtime_s=deadline.elapsed()))


def test_reset_interrupts_a_long_planner_call(loaded, monkeypatch):
    from mapf_env.planners import base

    hold = threading.Event()
    monkeypatch.setattr(SlowPlanner, "hold", hold)
    monkeypatch.setitem(base._REGISTRY, "slow", f"{__name__}:SlowPlanner")
    assert loaded.set_policy("slow") and loaded.set_time_limit(60.0)
    run_steps(loaded, 1, wait=False)
    worker = loaded.run.worker
    assert wait_until(lambda: worker.policy.planner.calls == 1, 10)
    try:
        loaded.reset()  # returns while the planner call is still held: it never waits on it
        assert not worker.join(0.0)
    finally:
        hold.set()
    assert worker.join(60.0), "the abandoned planner call did not end"   # a hang guard only
    assert worker.policy.planner.cancelled   # the reset reached the call as a cancel
    assert loaded.step == 0 and loaded.session.last_step == 0


def test_stop_does_not_block_on_a_long_planner_call(loaded, monkeypatch):
    from mapf_env.planners import base

    hold = threading.Event()
    monkeypatch.setattr(SlowPlanner, "hold", hold)
    monkeypatch.setitem(base._REGISTRY, "slow", f"{__name__}:SlowPlanner")
    assert loaded.set_policy("slow") and loaded.set_time_limit(2.0)
    assert loaded.start()
    assert wait_until(lambda: loaded.run.worker.policy.planner.calls == 1, 10)
    try:
        loaded.stop()   # returns while the planner call is still held
        assert not loaded.run.playing and not loaded.run.worker.join(0.0)
    finally:
        hold.set()
    # The call times out (the policy then waits), the step arrives and is kept, then nothing more.
    assert wait_until(lambda: loaded.session.last_step == 1, 60), "the step did not arrive"
    wait_until(lambda: False, 0.5)
    assert loaded.session.last_step == 1
    assert loaded.session.captures[0].record.planner_status == "timeout"


def test_main_opens_the_window_and_returns_on_quit(qapp, files):
    from PySide6.QtCore import QTimer

    from mapf_env.gui import main

    seen = {}

    def inspect_and_quit() -> None:
        from mapf_env.gui.window import MainWindow

        windows = [w for w in qapp.topLevelWidgets() if isinstance(w, MainWindow) and w.isVisible()]
        seen["agents"] = [w.session.num_agents for w in windows]
        for w in windows:
            w.close()
        qapp.quit()

    QTimer.singleShot(300, inspect_and_quit)
    code = main(["--map", str(files[0]), "--scen", str(files[1]), "--buckets", "0-2"])
    assert code == 0
    assert seen["agents"] == [5]


def test_mapf_env_gui_subcommand(qapp, files):
    from PySide6.QtCore import QTimer

    from mapf_env.cli import main as cli_main
    from mapf_env.gui.window import MainWindow

    seen = {}

    def inspect_and_quit() -> None:
        windows = [w for w in qapp.topLevelWidgets() if isinstance(w, MainWindow) and w.isVisible()]
        seen["policies"] = [w.session.policy_label for w in windows]
        for w in windows:
            w.close()
        qapp.quit()

    QTimer.singleShot(300, inspect_and_quit)
    assert cli_main(["gui", "--map", str(files[0]), "--scen", str(files[1]), "--policy", "cbs"]) == 0
    assert seen["policies"] == ["CBS"]




# -- starting without a display: one line, not Qt's abort -------------------------------------
def test_display_problem_names_the_fix():
    from mapf_env.gui.app import display_problem

    def found(name):
        return f"lib{name}.so"

    def check(env, **kw):
        kw.setdefault("find_library", found)
        kw.setdefault("x11_connects", lambda display: True)
        return display_problem(env, "linux", **kw)

    assert "QT_QPA_PLATFORM=offscreen" in check({})
    assert check({"QT_QPA_PLATFORM": "offscreen"}) is None
    assert check({"DISPLAY": ":0"}) is None and check({"WAYLAND_DISPLAY": "wayland-0"}) is None
    assert "libxcb-cursor0" in check({"DISPLAY": ":0"}, find_library=lambda name: None)
    assert "':9'" in check({"DISPLAY": ":9"}, x11_connects=lambda display: False)
    assert "no display" in check({"QT_QPA_PLATFORM": "xcb"})
    assert display_problem({}, "darwin") is None   # macOS and Windows have their own platforms


def test_gui_without_a_display_fails_with_one_line(tmp_path):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("QT_QPA_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "mapf_env", "gui"], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "QT_QPA_PLATFORM=offscreen" in lines[0], done.stderr
