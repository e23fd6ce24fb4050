"""The GUI's run controller without Qt: a stand-in view, timer and worker (no thread, no widget).

The worker stand-in holds the captures of a real episode (``run_episode`` with a
``TrajectoryLog``) and hands them over only when the test says so, so every ordering of permits,
arrivals and button presses is exact and immediate.
"""

from __future__ import annotations

import numpy as np
import pytest

from mapf_env.gui.playback import RunController
from mapf_env.gui.session import Session

TINY_MAP = """type octile
height 4
width 7
map
.......
.@@.@@.
.......
...@...
"""
ROWS = [(0, 0, 0, 6, 2, 8.0), (0, 6, 0, 0, 2, 8.0), (0, 0, 3, 6, 3, 6.0)]


class View:
    def __init__(self) -> None:
        self.calls: list[str] = []
        self.errors: list[str] = []

    def show_step(self) -> None:
        self.calls.append("step")

    def show_frame(self) -> None:
        self.calls.append("frame")

    def show_progress(self) -> None:
        self.calls.append("progress")

    def show_playing(self) -> None:
        self.calls.append("playing")

    def fail(self, message: str) -> bool:
        self.errors.append(message)
        return False

    def notify(self, message: str) -> None:
        self.calls.append("notify")


class Timer:
    def __init__(self) -> None:
        self.active = False
        self.interval = 0

    def start(self, msec: int) -> None:
        self.active, self.interval = True, msec

    def stop(self) -> None:
        self.active = False

    def isActive(self) -> bool:  # noqa: N802 - QTimer's name
        return self.active

    def setInterval(self, msec: int) -> None:  # noqa: N802
        self.interval = msec


class Worker:
    """Replays a recorded episode: ``deliver(k)`` sends the next ``k`` permitted captures."""

    def __init__(self, controller_ref, run_id: int, env, policy) -> None:
        from mapf_env.evaluation import run_episode
        from mapf_env.render.trajectory import TrajectoryLog

        self.run_id, self.ref = run_id, controller_ref
        self.captures = []
        log = TrajectoryLog(policy, on_capture=self.captures.append)
        self.record = run_episode(env, policy, seed=None, on_reset=log.on_reset, on_step=log.on_step)
        self.permits = self.sent = 0
        self.started = self.aborted = False

    def start(self) -> None:
        self.started = True

    def permit(self, n: int) -> None:
        self.permits += n

    def revoke(self) -> int:
        taken, self.permits = self.permits, 0
        return taken

    def abort(self) -> None:
        self.aborted = True

    alive = False

    def join(self, timeout=None) -> bool:
        return True

    def deliver(self, k: int = 1) -> None:
        ctrl = self.ref()
        for _ in range(min(k, self.permits)):
            capture = self.captures[self.sent]
            self.sent += 1
            self.permits -= 1
            ctrl.on_stepped(self.run_id, capture)
            if capture.done:
                ctrl.on_finished(self.run_id, self.record)
                return


@pytest.fixture
def run(tmp_path):
    (tmp_path / "tiny.map").write_text(TINY_MAP)
    lines = ["version 1"] + [f"{b}\ttiny.map\t7\t4\t{sx}\t{sy}\t{gx}\t{gy}\t{L:.8f}"
                             for b, sx, sy, gx, gy, L in ROWS]
    (tmp_path / "tiny.scen").write_text("\n".join(lines) + "\n")
    session = Session()
    session.load_map(tmp_path / "tiny.map")
    session.load_scenario(tmp_path / "tiny.scen")
    session.set_policy("CBS")
    holder: dict = {}
    controller = RunController(session, View(), Timer(),
                               lambda rid, env, pol: Worker(lambda: holder["c"], rid, env, pol))
    holder["c"] = controller
    return controller


def test_step_forward_asks_for_one_step_and_shows_it_on_arrival(run):
    assert run.step_forward()
    worker = run.worker
    assert worker.started and worker.permits == 1 and run.requested == 1 and run.planning
    assert run.session.cursor == 0
    worker.deliver()
    assert run.session.last_step == 1 and run.session.cursor == 1 and run.requested == 0
    assert run.animating  # the move is animated in substeps frames
    for _ in range(run.substeps):
        run.tick()
    assert not run.animating and run.idle
    assert run.view.calls.count("frame") == run.substeps


def test_frame_interpolates_between_the_two_steps(run):
    run.substeps = 4
    run.step_forward()
    run.worker.deliver()
    s = run.session
    grid = s.instance.grid
    before, after = grid.coords(s.history[0]), grid.coords(s.history[1])
    run.tick()  # a quarter of the way
    positions, _headings, plan_step = run.frame()
    assert plan_step == 0
    np.testing.assert_allclose(positions, before + 0.25 * (after - before))
    while run.animating:
        run.tick()
    positions, _headings, plan_step = run.frame()
    assert plan_step == 1 and np.array_equal(positions, s.history[1])


def test_step_back_during_the_wait_cancels_the_advance(run):
    run.compute(2)
    run.worker.deliver(2)
    run.show(2)
    assert run.step_forward() and run.requested == 1
    assert run.step_back() and run.session.cursor == 1   # stop() revoked the permit
    assert run.requested == 0 and run.worker.permits == 0


def test_jump_past_the_newest_step_waits_for_it(run):
    assert run.jump_to(3)
    assert run.requested == 3
    run.worker.deliver(2)
    assert run.session.cursor == 0   # not there yet
    run.worker.deliver(1)
    assert run.session.cursor == 3 and not run.animating


def test_playing_keeps_two_steps_ahead_and_stops_at_the_end(run):
    run.substeps = 1
    assert run.start() and run.playing and run.timer.active
    for _ in range(200):
        run.tick()
        run.worker and run.worker.deliver()
        if not run.playing:
            break
        assert run.session.last_step + run.requested - run.session.cursor <= 2
    s = run.session
    assert s.done and s.record is not None and s.record.success
    assert s.cursor == s.last_step == s.record.num_steps and not run.playing
    assert not run.start() and "notify" in run.view.calls   # over: Reset to run again


def test_stop_revokes_permits_and_abandon_ignores_late_steps(run):
    run.compute(3)
    worker = run.worker
    worker.deliver(1)
    run.stop()
    assert run.requested == 0 and worker.permits == 0
    run.abandon()
    assert run.worker is None and worker.aborted
    late = worker.captures[1]
    run.on_stepped(worker.run_id, late)   # the old run's signal arrives after the abandon
    assert run.session.last_step == 1


def test_a_failed_run_reports_and_ends(run):
    run.compute(1)
    run.on_failed(run.worker.run_id, "boom")
    assert run.session.done and run.worker is None
    assert run.view.errors == ["the episode stopped: boom"]
    assert not run.compute(1)


def test_no_files_no_run():
    controller = RunController(Session(), View(), Timer(), lambda *a: None)
    assert not controller.start() and not controller.step_forward()
    assert not controller.compute(2)
    assert len(controller.view.errors) == 3 and "map" in controller.view.errors[0]
