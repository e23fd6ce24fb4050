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

import json
import math
import os
import time
import tomllib
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from mapf_env.errors import MapfEnvError
from mapf_env.evaluation.progress import progress_bar
from mapf_env.evaluation.records import EpisodeRecord, read_csv, write_csv

TABLE = "sweep.csv"
#: Seconds a fresh worker may take to import the package before its cell's clock starts anyway.
STARTUP_GRACE_S = 120.0
FAILED_PREFIXES = ("timeout", "crashed", "error")


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep runs (module docstring); every cell shares the non-grid fields.

    Attributes:
        name: a label for the table and the progress bar.
        maps: map specs (names, paths).
        scenarios: scenario specs (``{map}`` is replaced by the map's name); ``"generated"``
            (or ``None``) generates a scenario per episode from the seed.
        agents: agent counts.
        policies: policy specs of :func:`mapf_env.policies.make_policy` (``"pbs"``,
            ``"cbs:heuristic=wdg"``, ``"random"``, a model ``.zip``), or ``"py:module:factory"``
            naming a function that returns a policy (importable in every worker).
        seeds: ``env.reset`` seeds; empty means one cell per combination with seed None (the
            scenario file's own instance).
        selection: ``"first-n"`` or ``"buckets"`` (see :mod:`mapf_env.evaluation.runner`).
        max_cycles, replan, switch, time_limit: episode limit, and the experts' options
            (``time_limit`` is per planner call).
        max_planner_failures: stop an episode after this many failed planner calls (None: never).
        skip_larger_after_failure: the thesis's rule (module docstring).
        cell_time_limit: wall seconds per cell (None: no limit).
        warmup: each worker first runs an untimed small episode per planner (numba compiles or
            loads its cache), as ``bench thesis`` does.
        env: further ``parallel_env`` keyword arguments.
    """

    maps: tuple[Any, ...]
    scenarios: tuple[Any, ...]
    agents: tuple[int, ...]
    policies: tuple[str, ...]
    seeds: tuple[int, ...] = ()
    name: str = "sweep"
    selection: str = "first-n"
    max_cycles: int = 256
    replan: str = "every_step"
    switch: str = "if_better"
    time_limit: float = 60.0
    max_planner_failures: int | None = None
    skip_larger_after_failure: bool = False
    cell_time_limit: float | None = 600.0
    warmup: bool = True
    env: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("maps", "scenarios", "agents", "policies"):
            if not getattr(self, name):
                raise MapfEnvError(f"expected at least one entry in the sweep's {name!r}")
        if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in self.agents):
            raise MapfEnvError(f"expected agent counts as integers >= 1, found {self.agents}")
        if self.cell_time_limit is not None and not self.cell_time_limit > 0:
            raise MapfEnvError(f"expected cell_time_limit > 0 or None, found "
                               f"{self.cell_time_limit}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> SweepConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise MapfEnvError(f"{source}: expected sweep fields among {sorted(known)}, found "
                               f"unknown {unknown}")
        values = dict(data)
        for name in ("maps", "scenarios", "agents", "policies", "seeds"):
            if name in values:
                raw = values[name]
                values[name] = tuple(raw if isinstance(raw, list | tuple) else [raw])
        try:
            return cls(**values)
        except TypeError as exc:
            raise MapfEnvError(f"{source}: expected the fields of a sweep config, {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def load_config(path: str | os.PathLike) -> SweepConfig:
    """A :class:`SweepConfig` from a ``.toml`` or ``.json`` file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapfEnvError(f"{path}: expected a sweep config file, found no such file") from None
    try:
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise MapfEnvError(f"{path}: expected TOML (or JSON for .json), {exc}") from None
    return SweepConfig.from_dict(data, source=str(path))


# ---------------------------------------------------------------------------------------------
# cells
# ---------------------------------------------------------------------------------------------
def _label(spec: Any) -> str | None:
    """A spec as text: a name or path as given, an object (GridMap, Scenario) by its name."""
    if spec is None or isinstance(spec, str):
        return spec
    if isinstance(spec, os.PathLike):
        return os.fspath(spec)
    return str(getattr(spec, "name", "") or type(spec).__name__)


@dataclass(frozen=True)
class Cell:
    """One episode of the grid (map and scenario: names, paths, or GridMap / Scenario objects)."""

    map: Any
    scenario: Any
    agents: int
    policy: str
    seed: int | None

    @property
    def key(self) -> str:
        return json.dumps([_label(self.map), _label(self.scenario), self.agents, self.policy,
                           self.seed])

    @property
    def chain(self) -> tuple[Any, ...]:
        return (_label(self.map), _label(self.scenario), self.policy)


def _map_label(spec: Any) -> str:
    text = _label(spec) or ""
    return Path(text).stem if text.endswith(".map") else Path(text).name


def cells(config: SweepConfig) -> list[Cell]:
    """The grid in :func:`~mapf_env.evaluation.runner.evaluate`'s order: map, scenario, agent
    count, policy, seed."""
    seeds: tuple[int | None, ...] = config.seeds or (None,)
    out: list[Cell] = []
    for m in config.maps:
        for s in config.scenarios:
            scen = None if s == "generated" else (
                s.replace("{map}", _map_label(m)) if isinstance(s, str) else s)
            for n in config.agents:
                for p in config.policies:
                    out.extend(Cell(m, scen, int(n), p, seed) for seed in seeds)
    return out


def chains(config: SweepConfig, todo: Sequence[Cell]) -> list[deque[Cell]]:
    """Cells grouped into what must run in order: one chain per (map, scenario, policy) in
    agent-count order under ``skip_larger_after_failure``, else one chain per cell."""
    if not config.skip_larger_after_failure:
        return [deque([c]) for c in todo]
    groups: dict[tuple, list[Cell]] = {}
    for c in todo:
        groups.setdefault(c.chain, []).append(c)
    return [deque(sorted(g, key=lambda c: (c.agents, -1 if c.seed is None else c.seed)))
            for g in groups.values()]


def _make_policy(config: SweepConfig, cell: Cell) -> Any:
    from mapf_env.policies import make_policy

    if cell.policy.startswith("py:"):  # "py:module:factory", a factory of a custom policy
        import importlib

        module, _, attr = cell.policy[3:].partition(":")
        return getattr(importlib.import_module(module), attr)()
    return make_policy(cell.policy, replan=config.replan, time_limit=config.time_limit,
                       switch=config.switch)


def failure_record(config: SweepConfig, cell: Cell, aborted: str) -> EpisodeRecord:
    """The record of a cell that timed out, crashed, raised, or was not run: what
    :func:`~mapf_env.evaluation.runner.evaluate` records for a skipped episode (no steps, not a
    success, ``aborted`` says why), with the cell key in ``params["cell"]``."""
    from mapf_env.evaluation.runner import _name_of, _policy_params, selection_label
    from mapf_env.policies.base import policy_name

    try:
        policy = _make_policy(config, cell)
        name, params = policy_name(policy), _policy_params(policy)
    except Exception:  # noqa: BLE001 - the spec itself may be what failed
        name, params = cell.policy, {}
    return EpisodeRecord(
        policy=name, map_name=_map_label(cell.map),
        scenario=_name_of(cell.scenario) if cell.scenario is not None else "generated",
        num_agents=cell.agents, selection=selection_label(config.selection, cell.agents),
        seed=cell.seed, aborted=aborted,
        params={**params, "max_cycles": config.max_cycles, "cell": cell.key})


_WARM: set[tuple] = set()


def prepare_cell(config: SweepConfig, cell: Cell) -> None:
    """The untimed part of a cell: with ``config.warmup``, the first cell of a (map, policy) in
    this process warms the policy's planner up (numba compiles or loads its cache); always, the
    env's kernels are loaded on a tiny map. Workers call it before a cell's clock starts."""
    import mapf_env

    if not _WARM:
        env = mapf_env.parallel_env("empty-8-8", None, num_agents=2, max_cycles=2)
        env.reset(seed=0)
        env.step({})
        _WARM.add(())
    if config.warmup and cell.chain[0::2] not in _WARM:
        from mapf_env.evaluation.warmup import warm_up

        try:   # a no-op for policies without a planner; a broken spec fails in the cell itself
            warm_up([_make_policy(config, cell)], cell.map, cell.scenario)
        except Exception:  # noqa: BLE001
            pass
        _WARM.add(cell.chain[0::2])


def run_cell(config: SweepConfig, cell: Cell) -> EpisodeRecord:
    """Run one cell in this process: its env, its policy, one episode."""
    import mapf_env
    from mapf_env.evaluation.runner import _name_of, run_episode, selection_kwargs, selection_label

    prepare_cell(config, cell)
    policy = _make_policy(config, cell)
    env = mapf_env.parallel_env(cell.map, cell.scenario, max_cycles=config.max_cycles,
                                **selection_kwargs(config.selection, cell.agents),
                                **dict(config.env))
    try:
        record = run_episode(env, policy, cell.seed,
                             max_planner_failures=config.max_planner_failures,
                             scenario=_name_of(cell.scenario) if cell.scenario else None,
                             selection=selection_label(config.selection, cell.agents))
    finally:
        env.close()
    record.params["cell"] = cell.key
    return record


def thesis_config(*, map: Any, scenarios: Sequence[Any], agent_counts: Sequence[int],
                  planners: Sequence[str], protocol: str, time_limit: float, replan: str,
                  switch: str, max_cycles: int, max_planner_failures: int | None,
                  skip_larger_after_failure: bool, warmup: bool) -> SweepConfig:
    """``bench thesis`` as a sweep (:func:`mapf_env.evaluation.thesis.run_thesis`'s arguments)."""
    return SweepConfig(
        name="thesis", maps=(map,), scenarios=tuple(scenarios),
        agents=tuple(sorted(int(n) for n in agent_counts)), policies=tuple(planners),
        selection=protocol, time_limit=time_limit, replan=replan, switch=switch,
        max_cycles=max_cycles, max_planner_failures=max_planner_failures,
        skip_larger_after_failure=skip_larger_after_failure, cell_time_limit=None,
        warmup=warmup)


def run_cell_safely(config: SweepConfig, cell: Cell) -> EpisodeRecord:
    """:func:`run_cell`, with an exception recorded as ``aborted="error: ..."``."""
    try:
        return run_cell(config, cell)
    except Exception as exc:  # noqa: BLE001 - a failing cell must not lose the others
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return failure_record(config, cell, f"error: {last}")


# ---------------------------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------------------------
def read_table(out: str | os.PathLike) -> dict[str, EpisodeRecord]:
    """The finished cells of ``out/sweep.csv`` by cell key (the newest row of a key wins)."""
    path = Path(out) / TABLE
    if not path.exists():
        return {}
    return {str(r.params.get("cell")): r for r in read_csv(path) if r.params.get("cell")}


def write_parquet(out: str | os.PathLike) -> Path | None:
    """``out/sweep.parquet`` from the table's episode rows (None without pyarrow)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    rows = []
    for r in read_table(out).values():
        row = {k: v for k, v in r.to_dict().items() if k not in ("steps", "agent_costs",
                                                                  "params")}
        row["cell"] = r.params.get("cell")
        row["params"] = json.dumps(r.params, default=str)
        rows.append(row)
    path = Path(out) / "sweep.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return path


def is_failed(record: EpisodeRecord) -> bool:
    return record.aborted.startswith(FAILED_PREFIXES)


# ---------------------------------------------------------------------------------------------
# the scheduler
# ---------------------------------------------------------------------------------------------
def run_sweep(config: SweepConfig, out: str | os.PathLike, *, workers: int | None = None,
              ray: str | None = None, retry_failed: bool = False, progress: bool = True,
              on_record: Callable[[EpisodeRecord], None] | None = None) -> list[EpisodeRecord]:
    """Run every cell of ``config`` not yet in ``out/sweep.csv``; returns the records of all
    cells of the grid, in :func:`cells` order (module docstring for the rules).

    Args:
        workers: worker processes (or Ray actors); 0 runs the cells in this process; default:
            the CPUs of this machine (with Ray: of the cluster).
        ray: None for local processes, else ``"auto"`` or a cluster address for ``ray.init``.
        retry_failed: rerun cells recorded as timed out, crashed or failing.
        on_record: called with each new record as it is written.
    """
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

    with progress_bar(len(todo), config.name, enabled=progress) as bar:
        if todo:
            executor = make_executor(0 if not todo else workers, ray, len(pending))
            try:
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
