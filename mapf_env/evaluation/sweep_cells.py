"""The cells of a sweep: its config, the grid of cells, running one cell, and the results
table (:mod:`mapf_env.evaluation.sweep` documents the rules and re-exports every name; the
executors of :mod:`mapf_env.evaluation.sweep_exec` run these cells, the scheduler in ``sweep``
drives the executors, so the imports point one way)."""

from __future__ import annotations

import contextlib
import json
import os
import tomllib
import traceback
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from mapf_env.errors import MapfEnvError
from mapf_env.evaluation.records import EpisodeRecord, read_csv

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


def warm_env() -> None:
    """Load the env's kernels (a tiny episode) and the runner's imports, once per process."""
    if () in _WARM:
        return
    import mapf_env
    import mapf_env.evaluation.runner  # noqa: F401 - what every cell imports

    env = mapf_env.parallel_env("empty-8-8", None, num_agents=2, max_cycles=2)
    env.reset(seed=0)
    env.step({})
    _WARM.add(())


def prepare_cell(config: SweepConfig, cell: Cell) -> None:
    """The untimed part of a cell: with ``config.warmup``, the first cell of a (map, policy) in
    this process warms the policy up (its planner's or PIBT-based policy's numba kernels
    compile or load their cache); always, the
    env's kernels are loaded on a tiny map. Workers call it before a cell's clock starts."""
    warm_env()
    if config.warmup and cell.chain[0::2] not in _WARM:
        from mapf_env.evaluation.warmup import warm_up

        # a no-op for policies without a planner; a broken spec fails in the cell itself
        with contextlib.suppress(Exception):
            warm_up([_make_policy(config, cell)], cell.map, cell.scenario,
                    one_step_policies=True)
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
