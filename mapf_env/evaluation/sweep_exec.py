"""Executors of :mod:`mapf_env.evaluation.sweep`: where a sweep's cells run.

An executor has numbered *slots* (one cell at a time each) and four operations the scheduler
uses: ``free_slots(running)``, ``start(slot, config, cell)``, ``poll(running, timeout)`` (the
slots that finished, with their records), ``started(slot)`` (when the worker began the cell,
after its imports; None: unknown, the clock runs from submission) and ``kill(slot)`` (stop a
cell over its time limit; the slot gets a fresh worker on its next start); optionally
``prepare(config, todo)``, called once before the first cell.

* :class:`InProcessExecutor` (``workers=0``): one slot, in this process, nothing to kill.
* :class:`ProcessExecutor`: one worker process per slot, fed through a pipe, running many cells;
  a worker that exits (a crash, the OOM killer) closes its pipe and its cell is recorded as
  ``"crashed: ..."``. On Linux workers are *forked* from this process after it has warmed up
  (imports, the env's kernels, each built-in planner of the grid: :meth:`ProcessExecutor.
  prepare`), so a worker, and the replacement of a killed one, starts in milliseconds with
  numba's kernels loaded; elsewhere (or ``start_method="spawn"``) each worker is a fresh
  interpreter that imports the package and warms up itself, which costs about 2 s per worker
  and dominated sweeps of short cells. The package has no numba ``parallel=True`` kernel (so no
  thread pool to fork), and the first workers fork before the progress bar starts; a
  replacement for a killed worker forks while the bar may be running.
* :class:`RayExecutor`: one Ray actor (1 CPU) per slot on the cluster that ``ray.init(address)``
  joins (``"auto"``: the running cluster, e.g. after ``ray start --head``; an existing
  ``ray.init`` in this process is reused); a dead actor is a crash, a killed one is replaced.
  A fresh actor's cell clock starts once it has imported the package.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from multiprocessing.connection import Connection, wait
from typing import Any

from mapf_env.evaluation.records import EpisodeRecord
from mapf_env.evaluation.sweep_cells import (
    Cell,
    SweepConfig,
    failure_record,
    prepare_cell,
    run_cell_safely,
    warm_env,
)

#: ``start_method`` choices of :class:`ProcessExecutor` (None: :func:`default_start_method`).
START_METHODS = ("fork", "spawn", "forkserver")


def default_start_method() -> str:
    """``"fork"`` on Linux (workers inherit the warmed-up parent), else ``"spawn"`` (macOS'
    system libraries are not fork-safe; Windows has no fork)."""
    return "fork" if sys.platform.startswith("linux") else "spawn"


class InProcessExecutor:
    """Cells run one after the other in this process (no time limit can be enforced)."""

    slots = 1

    def started(self, slot: int) -> float | None:
        return None

    def __init__(self) -> None:
        self._done: list[tuple[int, EpisodeRecord]] = []

    def free_slots(self, running: dict) -> list[int]:
        return [] if 0 in running else [0]

    def start(self, slot: int, config: SweepConfig, cell: Cell) -> None:
        self._done.append((slot, run_cell_safely(config, cell)))

    def poll(self, running: dict, timeout: float) -> list[tuple[int, EpisodeRecord]]:
        done, self._done = self._done, []
        return done

    def kill(self, slot: int) -> None:
        pass

    def close(self) -> None:
        pass


def _worker_main(conn: Connection) -> None:
    """A worker process: run each (config, cell) received, send back its record."""
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        config, cell = job
        with contextlib.suppress(Exception):
            prepare_cell(config, cell)   # warm-up: untimed
        conn.send("started")   # the cell's clock starts here, after imports and warm-up
        conn.send(run_cell_safely(config, cell))


class ProcessExecutor:
    """``workers`` local worker processes, forked (Linux) or spawned (module docstring)."""

    def __init__(self, workers: int, start_method: str | None = None) -> None:
        self.slots = max(1, int(workers))
        self.start_method = start_method or default_start_method()
        if self.start_method not in START_METHODS:
            raise ValueError(f"expected start_method in {list(START_METHODS)}, found "
                             f"{self.start_method!r}")
        self._ctx: Any = mp.get_context(self.start_method)
        self._procs: list[Any] = [None] * self.slots
        self._conns: list[Connection | None] = [None] * self.slots
        self._jobs: dict[int, tuple[SweepConfig, Cell]] = {}
        self._started: dict[int, float] = {}

    def free_slots(self, running: dict) -> list[int]:
        return [s for s in range(self.slots) if s not in running]

    def started(self, slot: int) -> float | None:
        """When the worker began the slot's cell (None: still starting up)."""
        return self._started.get(slot)

    def prepare(self, config: SweepConfig, todo: Sequence[Cell],
                notice: Callable[[], AbstractContextManager[Any]] | None = None) -> None:
        """Before the first cell, with ``fork``: warm up here what every worker would warm up
        (the env's kernels; each (map, built-in policy) of ``todo``, as :func:`prepare_cell`
        does), inside ``notice()`` (the CLI's "compiling kernels" heartbeat, whose thread has
        ended before anything forks), then fork all workers, which inherit it. ``py:`` policies
        (user code) are not built here: they warm up in their worker, where a crash costs only
        that cell."""
        if self.start_method != "fork":
            return
        with (notice or contextlib.nullcontext)():
            warm_env()
            seen: set[tuple] = set()
            for cell in todo:
                pair = cell.chain[0::2]
                if pair not in seen and not cell.policy.startswith("py:"):
                    seen.add(pair)
                    prepare_cell(config, cell)
        for slot in range(min(self.slots, len(todo))):
            self._spawn(slot)

    def _spawn(self, slot: int) -> None:
        if self.start_method == "fork":   # a child flushes inherited buffers when it exits
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker_main, args=(child,), daemon=True,
                                 name=f"mapf-sweep-{slot}")
        proc.start()
        child.close()  # the worker's end: its exit must close the pipe for our EOF
        self._procs[slot], self._conns[slot] = proc, parent

    def start(self, slot: int, config: SweepConfig, cell: Cell) -> None:
        proc = self._procs[slot]
        if proc is None or not proc.is_alive():
            self._spawn(slot)
        conn = self._conns[slot]
        assert conn is not None
        self._jobs[slot] = (config, cell)
        self._started.pop(slot, None)
        conn.send((config, cell))

    def poll(self, running: dict, timeout: float) -> list[tuple[int, EpisodeRecord]]:
        by_conn = {self._conns[s]: s for s in running if self._conns[s] is not None}
        out = []
        for ready in wait(list(by_conn), timeout=timeout):
            conn: Any = ready
            slot = by_conn[conn]
            message: Any
            try:
                message = conn.recv()
            except (EOFError, OSError):
                config, cell = self._jobs.pop(slot)
                code = self._reap(slot)
                message = failure_record(config, cell, f"crashed: worker exited with code {code}")
            if message == "started":
                self._started[slot] = time.monotonic()
                continue
            self._jobs.pop(slot, None)
            out.append((slot, message))
        return out

    def _reap(self, slot: int, grace: float = 5.0) -> int | None:
        proc, conn = self._procs[slot], self._conns[slot]
        if conn is not None:
            conn.close()
        code = None
        if proc is not None:
            proc.join(timeout=grace)
            if proc.is_alive():
                proc.kill()
                proc.join()
            code = proc.exitcode
        self._procs[slot] = self._conns[slot] = None
        return code

    def kill(self, slot: int) -> None:
        proc = self._procs[slot]
        if proc is not None and proc.is_alive():
            proc.kill()
        self._jobs.pop(slot, None)
        self._reap(slot)

    def close(self) -> None:
        # every record is in by now: ask all workers to stop at once, then give each a moment
        # (a worker's interpreter teardown is seconds of nothing useful) before killing it
        for slot in range(self.slots):
            conn = self._conns[slot]
            if conn is not None:
                with contextlib.suppress(OSError):
                    conn.send(None)
        for slot in range(self.slots):
            self._reap(slot, grace=0.5)


class RayExecutor:
    """One Ray actor per slot on the cluster ``ray.init(address=address)`` joins."""

    def __init__(self, workers: int | None, address: str, num_chains: int | None = None) -> None:
        import ray

        self._ray = ray
        if not ray.is_initialized():
            ray.init(address=None if address == "local" else address,
                     runtime_env={"env_vars": {k: v for k, v in os.environ.items()
                                               if k.startswith(("MAPF_ENV", "PYTHONPATH"))}},
                     log_to_driver=False)
        if workers is None:
            workers = int(ray.cluster_resources().get("CPU", 1))
        self.slots = max(1, min(int(workers), num_chains or int(workers)))
        self._remote = ray.remote(num_cpus=1)(_RayWorker)
        self._actors: list[Any] = [None] * self.slots
        self._refs: dict[int, Any] = {}
        self._ready: dict[int, Any] = {}
        self._started: dict[int, float] = {}
        self._jobs: dict[int, tuple[SweepConfig, Cell]] = {}

    def free_slots(self, running: dict) -> list[int]:
        return [s for s in range(self.slots) if s not in running]

    def started(self, slot: int) -> float | None:
        return self._started.get(slot)

    def start(self, slot: int, config: SweepConfig, cell: Cell) -> None:
        self._started.pop(slot, None)
        if self._actors[slot] is None:
            # a fresh actor imports the package first; its ``ready`` answer (methods of an
            # actor run in order) starts the cell's clock
            self._actors[slot] = self._remote.remote()
            self._ready[slot] = self._actors[slot].ready.remote()
        else:
            self._started[slot] = time.monotonic()
        self._jobs[slot] = (config, cell)
        self._refs[slot] = self._actors[slot].run.remote(config, cell)

    def poll(self, running: dict, timeout: float) -> list[tuple[int, EpisodeRecord]]:
        by_ref = {self._refs[s]: s for s in running if s in self._refs}
        if not by_ref:
            return []
        readies = {self._ready[s]: s for s in running if s in self._ready}
        ready, _ = self._ray.wait(list(by_ref) + list(readies), num_returns=1, timeout=timeout)
        if ready:   # everything else that is done by now, without waiting again
            ready, _ = self._ray.wait(list(by_ref) + list(readies),
                                      num_returns=len(by_ref) + len(readies), timeout=0)
        out = []
        for ref in ready:
            if ref in readies:
                slot = readies[ref]
                del self._ready[slot]
                self._started[slot] = time.monotonic()
                continue
            slot = by_ref[ref]
            self._ready.pop(slot, None)
            config, cell = self._jobs.pop(slot)
            del self._refs[slot]
            try:
                record = self._ray.get(ref)
            except Exception as exc:  # noqa: BLE001 - RayActorError, WorkerCrashedError, ...
                self._actors[slot] = None
                record = failure_record(config, cell, f"crashed: {type(exc).__name__}")
            out.append((slot, record))
        return out

    def kill(self, slot: int) -> None:
        actor = self._actors[slot]
        if actor is not None:
            self._ray.kill(actor)
        self._actors[slot] = None
        self._refs.pop(slot, None)
        self._ready.pop(slot, None)
        self._jobs.pop(slot, None)

    def close(self) -> None:
        for slot in range(self.slots):
            if self._actors[slot] is not None:
                self._ray.kill(self._actors[slot])
                self._actors[slot] = None


class _RayWorker:
    def ready(self) -> bool:
        import mapf_env.evaluation.runner  # noqa: F401 - the imports a cell needs

        return True

    def run(self, config: SweepConfig, cell: Cell) -> EpisodeRecord:
        # Ray's clock runs from submission (or the fresh actor's ``ready``), so the warm-up of
        # a new (map, policy) counts towards the cell's limit here
        return run_cell_safely(config, cell)


def make_executor(workers: int | None, ray: str | None, num_chains: int,
                  start_method: str | None = None) -> Any:
    """The executor for ``workers`` / ``ray`` / ``start_method`` (see
    :func:`mapf_env.evaluation.sweep.run_sweep`), never with more slots than chains to run."""
    if ray is not None:
        return RayExecutor(workers, ray, num_chains)
    if workers is None:
        workers = os.cpu_count() or 1
    if workers == 0:
        return InProcessExecutor()
    return ProcessExecutor(min(int(workers), max(1, num_chains)), start_method)
