"""The episode off the UI thread.

:class:`EpisodeWorker` runs the evaluator's :func:`~mapf_env.evaluation.run_episode` on a Python
daemon thread, with a :class:`~mapf_env.render.trajectory.TrajectoryLog` in its ``on_reset`` /
``on_step`` hooks. The log's gate waits for a *permit* before every step (before the
policy chooses the actions), so the episode advances one step per permit: the run controller
(:class:`~mapf_env.gui.playback.RunController`) grants permits while playing, one per "step
forward", or ``n`` in :meth:`~mapf_env.gui.playback.RunController.compute`. Each
step's capture (positions, plan, the evaluator's StepRecord), the final EpisodeRecord and any
error reach the UI thread as Qt signals (queued, since the receiver lives there).

Stopping: the controller stops granting permits; the step being computed finishes in the background
and is kept; the UI thread never waits for a planner call. Aborting (Reset, Clear, new files or
settings, closing) sets the run's cancel event: a running planner call sees its deadline expire
(:func:`mapf_env.planners.base.cancel_scope`) at its next deadline check and returns, and the gate
raises, which unwinds ``run_episode``. A daemon thread cannot keep the application alive.
"""

from __future__ import annotations

import contextlib
import threading
import traceback
from typing import Any

from PySide6.QtCore import QObject, Signal

from mapf_env.planners.base import cancel_scope
from mapf_env.render.trajectory import StepCapture, TrajectoryLog
from mapf_env.types import EnvLike


class _Aborted(Exception):
    """Raised inside the worker thread to unwind an episode the window gave up."""


class EpisodeWorker(QObject):
    """One episode of ``policy`` in ``env`` (see the module docstring).

    Signals:
        started(run_id, Checkpoints | None): the env was reset; its checkpoints (None for an
            env without them).
        stepped(run_id, StepCapture): a step happened.
        finished(run_id, EpisodeRecord): the episode ended.
        failed(run_id, str): the episode raised (the message names the exception).
    """

    started = Signal(int, object)
    stepped = Signal(int, object)
    finished = Signal(int, object)
    failed = Signal(int, str)

    def __init__(self, run_id: int, env: EnvLike, policy: Any, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.run_id = run_id
        self.env = env
        self.policy = policy
        self._permits = threading.Semaphore(0)
        self._abort = threading.Event()
        self._granted = 0
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._log: TrajectoryLog | None = None
        self._reported_start = False

    # -- control (UI thread) ----------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name=f"mapf-episode-{self.run_id}",
                                        daemon=True)
        self._thread.start()

    def permit(self, n: int = 1) -> None:
        """Let the episode take ``n`` more steps."""
        for _ in range(int(n)):
            with self._lock:
                self._granted += 1
            self._permits.release()

    def revoke(self) -> int:
        """Take back the permits the episode has not started to use; returns how many."""
        taken = 0
        while self._permits.acquire(blocking=False):
            taken += 1
        with self._lock:
            self._granted -= taken
        return taken

    @property
    def pending(self) -> int:
        """Permits granted but not yet turned into steps."""
        with self._lock:
            return self._granted

    def abort(self) -> None:
        self._abort.set()
        self._permits.release()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def join(self, timeout: float | None = None) -> bool:
        if self._thread is not None:
            self._thread.join(timeout)
        return not self.alive

    # -- the episode (worker thread) --------------------------------------------------------------
    def _gate(self) -> None:
        if not self._reported_start and self._log is not None:  # the first gate: after reset
            self._reported_start = True
            if not self._abort.is_set():
                self.started.emit(self.run_id, self._log.start_tasks)
        while not self._permits.acquire(timeout=0.05):
            if self._abort.is_set():
                raise _Aborted
        if self._abort.is_set():
            raise _Aborted
        with self._lock:
            self._granted -= 1

    def _on_step(self, capture: StepCapture) -> None:
        if not self._abort.is_set():
            self.stepped.emit(self.run_id, capture)

    def _run(self) -> None:
        from mapf_env.evaluation import run_episode
        from mapf_env.evaluation.warmup import warm_up

        log = TrajectoryLog(self.policy, on_capture=self._on_step, gate=self._gate)
        self._log = log
        try:
            with cancel_scope(self._abort):  # abort() also ends a running planner call
                # numba compiles on a built-in planner's or a PIBT-based policy's first call:
                # once per class, untimed
                warm_up([self.policy], num_agents=4, step_agents=None, max_cycles=32, once=True,
                        one_step_policies=True)
                record = run_episode(self.env, self.policy, seed=None, on_reset=log.on_reset,
                                     on_step=log.on_step)
        except _Aborted:
            return
        except Exception as exc:  # noqa: BLE001 - shown to the user, not swallowed
            if not self._abort.is_set():
                detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
                self.failed.emit(self.run_id, detail)
            return
        finally:
            with contextlib.suppress(Exception):  # closing must not mask the episode's result
                self.env.close()
        if not self._abort.is_set():
            self.finished.emit(self.run_id, record)


__all__ = ["EpisodeWorker"]
