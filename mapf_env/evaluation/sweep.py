"""Sweeps: a grid of maps x scenarios x agent counts x policies x seeds, one episode per cell.

A cell ``(map, scenario, agents, policy, seed)`` becomes one
:class:`~mapf_env.evaluation.records.EpisodeRecord`, exactly as :func:`~mapf_env.evaluation.
runner.evaluate` would record it. Cells run on an executor (:mod:`mapf_env.evaluation.
sweep_exec`): in this process (``workers=0``), on a pool of local worker processes, or on Ray
actors (``ray="auto"`` or an address). Rules:

* **Time limit per cell.** A cell still running ``cell_time_limit`` seconds after its worker
  began it (a local worker reports that after its imports; on Ray the clock starts when the cell
  is submitted) is
  stopped (its worker is killed and replaced) and recorded with ``aborted="timeout: ..."``; a
  worker that dies is recorded as ``"crashed: ..."``, an exception in the cell as
  ``"error: ..."``. Such a cell is not a success; no other cell is lost. (In-process,
  ``workers=0``, there is no one to stop a cell: only the planners' own time limits hold.)
* **One results table that resumes.** Every finished cell is appended at once to
  ``<out>/sweep.csv`` (episode rows, :func:`~mapf_env.evaluation.records.write_csv`; steps in
  ``sweep_steps.csv``), its cell key in ``params["cell"]``. A run into the same folder skips
  every cell already in the table (``retry_failed=True`` reruns the timed-out, crashed and
  failing ones; the newest row of a cell wins). ``sweep.parquet`` is rewritten from the table
  at the end when pyarrow is installed.
* **Order.** With one slot cells run in grid order; with several, the chains with the most
  agents (summed over their cells) start first, so that the last cells to finish are short ones.
* **Skipping larger counts.** With ``skip_larger_after_failure`` (the thesis's rule) the cells
  of one (map, scenario, policy) run in order of agent count, then seed, and once one fails the
  larger counts are recorded as ``"not run: failed with N agents"`` without running; such a
  chain runs on one worker at a time, different chains in parallel.

Config files are TOML or JSON with the fields of :class:`SweepConfig`; scenario names may use
``{map}`` for the map's name::

    maps = ["warehouse-10-20-10-2-1"]
    scenarios = ["{map}-even-1", "{map}-even-2"]
    agents = [10, 30, 50]
    policies = ["pbs", "cbs"]
    seeds = []              # [] = the scenario's own instance (seed None)
    cell_time_limit = 300.0
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mapf_env.evaluation.progress import progress_bar
from mapf_env.evaluation.records import EpisodeRecord, write_csv
from mapf_env.evaluation.sweep_cells import (  # noqa: F401 (re-exported: the public API)
    FAILED_PREFIXES,
    STARTUP_GRACE_S,
    TABLE,
    Cell,
    SweepConfig,
    cells,
    chains,
    failure_record,
    is_failed,
    load_config,
    prepare_cell,
    read_table,
    run_cell,
    run_cell_safely,
    thesis_config,
    write_parquet,
)


# ---------------------------------------------------------------------------------------------
# the scheduler
# ---------------------------------------------------------------------------------------------
def run_sweep(config: SweepConfig, out: str | os.PathLike, *, workers: int | None = None,
              ray: str | None = None, retry_failed: bool = False, progress: bool = True,
              on_record: Callable[[EpisodeRecord], None] | None = None,
              start_method: str | None = None) -> list[EpisodeRecord]:
    """Run every cell of ``config`` not yet in ``out/sweep.csv``; returns the records of all
    cells of the grid, in :func:`cells` order (module docstring for the rules).

    Args:
        workers: worker processes (or Ray actors); 0 runs the cells in this process; default:
            the CPUs of this machine (with Ray: of the cluster).
        ray: None for local processes, else ``"auto"`` or a cluster address for ``ray.init``.
        retry_failed: rerun cells recorded as timed out, crashed or failing.
        on_record: called with each new record as it is written.
        start_method: how local workers start: ``"fork"`` (the default on Linux: forked from
            this process once it has warmed up), ``"spawn"`` or ``"forkserver"`` (fresh
            interpreters that import and warm up themselves); see :mod:`.sweep_exec`.
    """
    from mapf_env.evaluation.compile_notice import compiling_notice
    from mapf_env.evaluation.sweep_exec import make_executor

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid = cells(config)
    done = read_table(out)
    todo = [c for c in grid if c.key not in done or (retry_failed and is_failed(done[c.key]))]
    pending = chains(config, todo)
    table = out / TABLE

    def finish(record: EpisodeRecord) -> None:
        write_csv([record], table, append=True)
        done[str(record.params["cell"])] = record
        if on_record is not None:
            on_record(record)
        bar.update(1)
        bar.set_postfix_str(f"{record.map_name} {record.scenario} n={record.num_agents} "
                            f"{record.policy}")

    if todo:
        executor = make_executor(workers, ray, len(pending), start_method)
        try:
            if hasattr(executor, "prepare"):   # before the bar: forks with no bar thread alive
                executor.prepare(config, todo, notice=compiling_notice if progress else None)
            with progress_bar(len(todo), config.name, enabled=progress) as bar:
                _schedule(config, pending, executor, finish)
        finally:
            executor.close()
    write_parquet(out)
    return [done[c.key] for c in grid if c.key in done]


def _schedule(config: SweepConfig, pending: list[deque[Cell]], executor: Any,
              finish: Callable[[EpisodeRecord], None]) -> None:
    """Hand out cells to free slots, chains in order, until all are recorded."""
    limit = math.inf if config.cell_time_limit is None else float(config.cell_time_limit)
    failed_at: dict[int, int] = {}            # chain index -> smallest failing agent count
    running: dict[int, tuple[int, Cell, float]] = {}   # slot -> (chain, cell, started)
    queue = deque(range(len(pending)))        # chains with cells left and none running
    if executor.slots > 1:   # largest first (by agents), so no long cell is left for the end
        queue = deque(sorted(queue, key=lambda k: -sum(c.agents for c in pending[k])))
    while queue or running:
        for slot in executor.free_slots(running):
            if not queue:
                break
            k = queue.popleft()
            cell = pending[k].popleft()
            while k in failed_at and cell.agents > failed_at[k]:
                finish(failure_record(config, cell, f"not run: failed with {failed_at[k]} agents"))
                if not pending[k]:
                    break
                cell = pending[k].popleft()
            else:
                running[slot] = (k, cell, time.monotonic())
                executor.start(slot, config, cell)
                continue
            # the chain's last cell was skipped: nothing started on this slot
        for slot, record in executor.poll(running, timeout=0.2):
            k, cell, _ = running.pop(slot)
            _chain_done(config, k, cell, record, pending, queue, failed_at, finish)
        now = time.monotonic()
        for slot, (k, cell, submitted) in list(running.items()):
            began = executor.started(slot)
            if now - (submitted + STARTUP_GRACE_S if began is None else began) > limit:
                executor.kill(slot)
                del running[slot]
                record = failure_record(config, cell, f"timeout: cell over {limit:g} s")
                _chain_done(config, k, cell, record, pending, queue, failed_at, finish)


def _chain_done(config: SweepConfig, k: int, cell: Cell, record: EpisodeRecord,
                pending: list[deque[Cell]], queue: deque[int], failed_at: dict[int, int],
                finish: Callable[[EpisodeRecord], None]) -> None:
    record.params["cell"] = cell.key
    finish(record)
    if config.skip_larger_after_failure and not record.success:
        failed_at.setdefault(k, cell.agents)
    if pending[k]:
        queue.append(k)
