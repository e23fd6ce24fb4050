"""The run and its playback, without widgets: :class:`RunController`.

The controller owns the state machine of the *Simulation* buttons — the episode worker, how many
steps have been asked of it, the step on display and the sub-step animation between two steps —
and nothing that draws. It talks to the window through two duck-typed collaborators, so a test can
drive it with plain Python stand-ins:

* a *view* (:class:`PlaybackView`) that it tells what changed (the step on display, an animation
  frame, the run's progress, the Start button's state) and that shows messages;
* a *timer* with ``start(ms)``, ``stop()``, ``isActive()`` and ``setInterval(ms)`` (a ``QTimer``
  has exactly these) whose timeout calls :meth:`RunController.tick`.

Workers come from a factory ``make_worker(run_id, env, policy)``; the window's factory builds an
:class:`~mapf_env.gui.worker.EpisodeWorker` and connects its signals to :meth:`on_started`,
:meth:`on_stepped`, :meth:`on_finished` and :meth:`on_failed`. The rules:

* A worker computes a step only when permitted; :attr:`requested` counts the permits whose steps
  have not arrived. While playing the controller keeps the worker up to two steps ahead of the
  display (:meth:`tick`).
* Stop revokes the permits not yet begun; the step being computed finishes and is kept.
* Abandoning (a reset, new files or settings) aborts the worker and bumps the run id, so late
  signals of the old run are ignored.
* A step forward past the newest step asks for one step and shows it when it arrives, unless
  the user moved the display meanwhile; a jump past it asks for the missing steps and shows the
  target (or the last step, if the episode ends first).
* Each displayed step change after ``t -> t+1`` is animated in :attr:`substeps` frames:
  :meth:`frame` gives the positions half-way (``interpolate``) for the canvas.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from mapf_env.gui.session import Session
from mapf_env.render.scene import headings_between, interpolate


class PlaybackView(Protocol):
    """What the controller tells the window (see the module docstring)."""

    def show_step(self) -> None:
        """The step on display changed: table, canvas, status line, chart cursor."""

    def show_frame(self) -> None:
        """An animation frame: redraw the canvas only."""

    def show_progress(self) -> None:
        """Steps arrived or the run ended: status line and charts."""

    def show_playing(self) -> None:
        """:attr:`RunController.playing` changed (the Start button)."""

    def fail(self, message: str) -> bool:
        """Show an error; returns False."""

    def notify(self, message: str) -> None:
        """Show a passing note (the status bar)."""


class Timer(Protocol):
    def start(self, msec: int) -> None: ...
    def stop(self) -> None: ...
    def isActive(self) -> bool: ...  # noqa: N802 - QTimer's name
    def setInterval(self, msec: int) -> None: ...  # noqa: N802


WorkerFactory = Callable[[int, Any, Any], Any]


class RunController:
    """The run state machine of the window (module docstring).

    Attributes:
        session: the :class:`~mapf_env.gui.session.Session` whose history is played.
        playing: whether Start is on.
        substeps: animation frames per step (the thesis: 10).
        steps_per_second: playback speed.
        worker: the worker of the current run, or None.
        requested: steps asked of the worker whose captures have not arrived.
    """

    def __init__(self, session: Session, view: PlaybackView, timer: Timer,
                 make_worker: WorkerFactory) -> None:
        self.session = session
        self.view = view
        self.timer = timer
        self.make_worker = make_worker
        self.playing = False
        self.substeps = 10
        self.steps_per_second = 2.0
        self.worker: Any = None
        self.requested = 0
        self._retired: list[Any] = []
        self._run_id = 0
        self._anim_from: int | None = None
        self._anim_phase = 0.0
        self._advance_on_arrival = 0
        self._jump_target: int | None = None

    # -- what the view reads ----------------------------------------------------------------------
    @property
    def animating(self) -> bool:
        return self._anim_from is not None

    @property
    def idle(self) -> bool:
        """No animation runs and every requested step has arrived."""
        return self._anim_from is None and self.requested == 0

    @property
    def planning(self) -> bool:
        """A worker is computing steps that were asked for."""
        return self.worker is not None and self.requested > 0

    def frame(self) -> tuple[np.ndarray, np.ndarray, int]:
        """``(positions, headings, plan_step)`` to draw now: the cells of the step on display,
        or fractional ``(row, col)`` part of the way there from the previous step."""
        s = self.session
        if self._anim_from is None:
            return s.history[s.cursor], s.headings[s.cursor], s.cursor
        assert s.instance is not None
        grid = s.instance.grid
        before, after = s.history[self._anim_from], s.history[s.cursor]
        positions = interpolate(grid, before, after, min(1.0, self._anim_phase))
        headings = headings_between(grid, before, after, s.headings[self._anim_from])
        return positions, headings, self._anim_from

    def tick_ms(self) -> int:
        return max(5, int(1000.0 / (self.steps_per_second * max(1, self.substeps))))

    def set_speed(self, steps_per_second: float) -> None:
        self.steps_per_second = max(0.1, float(steps_per_second))
        if self.timer.isActive():
            self.timer.setInterval(self.tick_ms())

    # -- the buttons ------------------------------------------------------------------------------
    def start(self) -> bool:
        """Play: animate through computed steps and compute new ones until the episode ends."""
        s = self.session
        if not s.ready:
            return self.view.fail("expected a map and an agents file before Start: open both first")
        if s.done and s.cursor >= s.last_step:
            self.view.notify("the episode is over: Reset to run again")
            return False
        if s.cursor >= s.last_step and self._ensure_worker() is None and not s.done:
            return False
        self.playing = True
        self.view.show_playing()
        self.timer.start(self.tick_ms())
        return True

    def stop(self) -> None:
        """Pause: steps not yet begun are called off; the one being computed (a planner call in
        progress) finishes in the background and is kept."""
        self.playing = False
        self._jump_target = None
        if self.worker is not None:
            self.requested = max(0, self.requested - self.worker.revoke())
        if self.requested == 0:
            self._advance_on_arrival = 0
        self.view.show_playing()

    def toggle(self) -> None:
        if self.playing:
            self.stop()
        else:
            self.start()

    def step_forward(self) -> bool:
        """One step on: show the next computed step, or compute it and show it on arrival."""
        self.stop()
        s = self.session
        if not s.ready:
            return self.view.fail("expected a map and an agents file: open both first")
        if s.cursor < s.last_step:
            self._advance(animate=True)
            return True
        worker = self._ensure_worker()
        if worker is None:
            return False
        if self.requested == 0:
            self._permit(worker, 1)
        self._advance_on_arrival = 1  # the step asked for, or the one in flight
        return True

    def step_back(self) -> bool:
        """One step back (replay; nothing is recomputed)."""
        self.stop()
        if self.session.cursor == 0:
            return False
        self.show(self.session.cursor - 1)
        return True

    def jump_to(self, step: int) -> bool:
        """Show ``step``; steps beyond the computed ones are computed first."""
        self.stop()
        s = self.session
        step = int(step)
        if step < 0:
            return self.view.fail(f"expected a step >= 0, found {step}")
        if step <= s.last_step:
            self.show(step)
            return True
        if s.done:
            return self.view.fail(f"expected a step in 0..{s.last_step} (the episode ended "
                                  f"there), found {step}")
        worker = self._ensure_worker()
        if worker is None:
            return False
        self._jump_target = step
        need = step - s.last_step - self.requested
        if need > 0:
            self._permit(worker, need)
        return True

    def compute(self, n: int) -> bool:
        """Ask the worker for ``n`` more steps without moving the display (returns at once;
        False when nothing can be computed: no files, the episode over, a failed start)."""
        self.stop()
        if n <= 0 or self.session.done:
            return False
        worker = self._ensure_worker()
        if worker is None:
            return False
        self._permit(worker, int(n))
        return True

    def show(self, step: int) -> None:
        """Display ``step`` (no animation)."""
        self._anim_from = None
        self.session.set_cursor(step)
        self.view.show_step()

    # -- the worker -------------------------------------------------------------------------------
    def _ensure_worker(self) -> Any:
        if self.worker is not None:
            return self.worker
        s = self.session
        if not s.ready:
            self.view.fail("expected a map and an agents file before running: open both first")
            return None
        if s.done or s.last_step > 0:  # a finished or abandoned history cannot be continued
            return None
        try:
            env = s.new_env()
            policy = s.new_policy()
        except (ValueError, OSError) as exc:
            self.view.fail(str(exc))
            return None
        self._run_id += 1
        self.worker = self.make_worker(self._run_id, env, policy)
        self.worker.start()
        return self.worker

    def _permit(self, worker: Any, n: int) -> None:
        self.requested += int(n)
        worker.permit(int(n))

    def abandon(self) -> None:
        """Abort the running episode (its thread ends by itself; its results are ignored)."""
        self.stop()
        self._run_id += 1
        if self.worker is not None:
            self.worker.abort()
            self._retired.append(self.worker)
            self.worker = None
        self._retired = [w for w in self._retired if w.alive]
        self._anim_from = None
        self._advance_on_arrival = 0
        self._jump_target = None
        self.requested = 0

    def close(self, join_s: float = 0.2) -> None:
        """Abandon the run and give the aborted threads a moment to end."""
        self.abandon()
        for worker in self._retired:
            worker.join(join_s)

    def on_started(self, run_id: int, tasks: Any) -> None:
        """The run's env was reset: show its checkpoints (if it has any) at step 0."""
        if run_id != self._run_id or self.session.captures:
            return
        self.session.set_start_tasks(tasks)
        if tasks is not None:
            self.view.show_step()

    def on_stepped(self, run_id: int, capture: Any) -> None:
        if run_id != self._run_id:
            return
        self.requested = max(0, self.requested - 1)
        s = self.session
        if s.current_run is None:
            s.begin_run()
        s.add_capture(capture)
        if self._advance_on_arrival > 0:
            self._advance_on_arrival -= 1
            if s.cursor == s.last_step - 1:  # the user did not step back meanwhile
                self._advance(animate=True)
        if self._jump_target is not None and (s.last_step >= self._jump_target or s.done):
            target, self._jump_target = min(self._jump_target, s.last_step), None
            self.show(target)
        self.view.show_progress()

    def on_finished(self, run_id: int, record: Any) -> None:
        if run_id != self._run_id:
            return
        self.session.record = record
        self.session.done = True
        self.worker = None
        self.requested = 0
        self.view.show_progress()

    def on_failed(self, run_id: int, message: str) -> None:
        if run_id != self._run_id:
            return
        self.worker = None
        self.requested = 0
        self.stop()
        self.session.done = True
        self.view.fail(f"the episode stopped: {message}")

    # -- playback ---------------------------------------------------------------------------------
    def _advance(self, animate: bool) -> None:
        s = self.session
        if s.cursor >= s.last_step:
            return
        previous = s.cursor
        s.set_cursor(previous + 1)
        if animate and self.substeps > 1:
            self._anim_from, self._anim_phase = previous, 0.0
            if not self.timer.isActive():
                self.timer.start(self.tick_ms())
        self.view.show_step()

    def tick(self) -> None:
        """One timer tick: the next animation frame, else (playing) the next step."""
        s = self.session
        if self._anim_from is not None:
            self._anim_phase += 1.0 / self.substeps
            if self._anim_phase >= 1.0 - 1e-9:
                self._anim_from = None
            self.view.show_frame()
            return
        if not self.playing:
            self.timer.stop()
            return
        if s.cursor < s.last_step:
            self._advance(animate=True)
            self._request_ahead()
        elif s.done:
            self.stop()
            self.timer.stop()
            self.view.show_progress()
        else:
            self._request_ahead()

    def _request_ahead(self, lookahead: int = 2) -> None:
        """While playing, keep the worker up to ``lookahead`` steps ahead of the display."""
        s = self.session
        if s.done:
            return
        worker = self._ensure_worker()
        if worker is None:
            self.stop()
            return
        if s.last_step + self.requested - s.cursor < lookahead:
            self._permit(worker, 1)


__all__ = ["PlaybackView", "RunController", "Timer", "WorkerFactory"]
