"""Episode and step records, and their CSV / JSON files.

A :class:`StepRecord` is one env step: the time the policy took to choose the actions, the env's
step time, and for planning policies that step's planner call (status, wall time and the
thesis's ``StatisticInfo`` as :class:`~mapf_env.planners.base.PlannerStats`). An
:class:`EpisodeRecord` summarises one episode and holds its steps.

Cost definition (DESIGN.md), computed from the env's trajectory: an agent's cost is the step at
which it reaches its goal for the last time and stays there until the episode ends; an agent that
starts on its goal and never leaves costs 0. An agent that is not on its goal when the episode ends
costs the number of steps run (so failed episodes still have a comparable, pessimistic SOC).
Sum of costs is the sum over agents; makespan the largest cost. With several checkpoints per
agent (one-shot), "its goal" is its last checkpoint with all earlier ones visited (the env's
``at_goal`` means exactly that), so the cost is the step at which it finished its sequence for
the last time and stayed; the lower bound sums the shortest-path lengths of its legs.

Goals and throughput (the lifelong metric, POGEMA's ``avg_throughput``): ``goals_reached[i]`` is
the number of checkpoints agent ``i`` visited during the episode (the env's step rule: standing
on its current goal after a step; positions at reset count for nothing), a step's
``goals_reached`` those visited in that step summed over agents, and ``throughput`` their sum
over the episode divided by the steps run. In lifelong mode ``success`` means the episode ran
to ``max_cycles`` without being aborted, and SOC / makespan are computed by the rule above but
carry little meaning.

Files: :func:`write_json` writes all episodes with their steps to one JSON document;
:func:`write_csv` writes one row per episode to ``<name>.csv`` and one row per step to
``<name>_steps.csv`` (linked by ``episode``, the episode's index in the file). Reading either back
gives records equal to the ones written (floats are written with ``repr``, which round-trips).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.errors import MapfEnvError
from mapf_env.planners.base import PlannerStats

FORMAT = "mapf_env.records"
FORMAT_VERSION = 1


@dataclass
class StepRecord:
    """One env step.

    Attributes:
        step: index of the step in its episode (0 = the first actions, chosen at time 0).
        action_time_s: wall time of the policy's ``act`` call (perf_counter).
        env_step_time_s: wall time of ``env.step``.
        agents_at_goal: agents on their goals after the step.
        collisions: collisions the env prevented in this step (summed over agents).
        invalid_actions: actions into walls or off the map in this step.
        planner_called: whether the policy called a planner in this step.
        planner_status: that call's status, ``""`` when not called.
        planner_wall_s: wall time of the ``solve`` call measured by the policy.
        plan_source: where the actions came from (``"new"``, ``"previous"``, ``"wait"``,
            ``"policy"``; see :class:`mapf_env.policies.base.ActInfo`).
        failure: ``""``, or the reason a planner call gave no plan (``"timeout"`` ...).
        plan_cost: sum of costs of the plan the policy follows, from this step on (-1: none).
        goals_reached: checkpoints visited in this step, summed over agents.
        planner_stats: the call's statistics, None when no planner was called.
    """

    step: int
    action_time_s: float
    env_step_time_s: float = 0.0
    agents_at_goal: int = 0
    collisions: int = 0
    invalid_actions: int = 0
    planner_called: bool = False
    planner_status: str = ""
    planner_wall_s: float = 0.0
    plan_source: str = "policy"
    failure: str = ""
    plan_cost: int = -1
    goals_reached: int = 0
    planner_stats: PlannerStats | None = None

    @property
    def overhead_s(self) -> float:
        """Action-selection time outside the planner call (instance building, path -> actions)."""
        return self.action_time_s - self.planner_wall_s

    @property
    def planner_runtime_s(self) -> float:
        """The planner's own runtime for this step (``stats.runtime_s``), NaN when not called."""
        return self.planner_stats.runtime_s if self.planner_stats is not None else math.nan

    def to_dict(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        data["planner_stats"] = None if self.planner_stats is None else self.planner_stats.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StepRecord:
        values = {f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data}
        stats = values.get("planner_stats")
        if stats is not None and not isinstance(stats, PlannerStats):
            values["planner_stats"] = PlannerStats.from_dict(stats)
        return cls(**values)


@dataclass
class EpisodeRecord:
    """One episode of a policy in the env.

    Attributes:
        policy: the policy's name.
        map_name: the map's name.
        scenario: the scenario's name (or the instance label).
        num_agents: number of agents.
        selection: how agents were chosen (``"first-n"``, ``"buckets 0-9"``, ...).
        seed: the seed of ``env.reset`` (None for the scenario file's own instance).
        success: every agent on its goal at the same time before ``max_cycles``.
        sum_of_costs, makespan: module docstring (DESIGN.md definition).
        num_steps: env steps run.
        terminated, truncated: how the env ended the episode.
        aborted: ``""``, or why the evaluator stopped the episode early.
        wall_time_s: from the first ``act`` to the end of the last ``env.step`` (without time
            spent in the evaluator's ``on_step`` callbacks, e.g. rendering).
        action_time_s, planner_time_s, env_step_time_s: sums over the steps.
        planner_calls, planner_failures: planner calls and calls without a plan.
        lower_bound_soc: sum of the agents' single-agent shortest path lengths at the start
            (through all their checkpoints; 0 in lifelong mode).
        agent_costs: cost per agent (possible_agents order).
        task_mode: the env's ``"one_shot"`` or ``"lifelong"``.
        goals_reached: checkpoints visited per agent (possible_agents order).
        throughput: goals reached per step, summed over agents (module docstring).
        params: policy and env parameters (replan mode, time limit, max_cycles ...).
        steps: the step records.
    """

    policy: str
    map_name: str = ""
    scenario: str = ""
    num_agents: int = 0
    selection: str = ""
    seed: int | None = None
    success: bool = False
    sum_of_costs: int = 0
    makespan: int = 0
    num_steps: int = 0
    terminated: bool = False
    truncated: bool = False
    aborted: str = ""
    wall_time_s: float = 0.0
    action_time_s: float = 0.0
    planner_time_s: float = 0.0
    env_step_time_s: float = 0.0
    planner_calls: int = 0
    planner_failures: int = 0
    lower_bound_soc: int = 0
    agent_costs: list[int] = field(default_factory=list)
    task_mode: str = "one_shot"
    goals_reached: list[int] = field(default_factory=list)
    throughput: float = 0.0
    params: dict[str, Any] = field(default_factory=dict)
    steps: list[StepRecord] = field(default_factory=list)

    # -- derived figures (the thesis's terms) -----------------------------------------------------
    def throughput_over_steps(self) -> np.ndarray:
        """Cumulative throughput after each step: goals reached so far / steps so far."""
        reached = np.cumsum([s.goals_reached for s in self.steps], dtype=np.float64)
        return reached / np.arange(1, reached.shape[0] + 1) if reached.size else reached

    def planner_runtimes(self) -> np.ndarray:
        """The planner's runtime (``stats.runtime_s``) of every step that called it."""
        return np.array([s.planner_stats.runtime_s for s in self.steps
                         if s.planner_stats is not None], dtype=np.float64)

    @property
    def max_step_runtime_s(self) -> float:
        """Largest planner runtime of one step (NaN without planner calls)."""
        runtimes = self.planner_runtimes()
        return float(runtimes.max()) if runtimes.size else math.nan

    @property
    def mean_step_runtime_s(self) -> float:
        """Mean planner runtime per planner call (NaN without planner calls)."""
        runtimes = self.planner_runtimes()
        return float(runtimes.mean()) if runtimes.size else math.nan

    @property
    def overhead_time_s(self) -> float:
        """Episode wall time not spent inside planner calls (policy overhead + env steps)."""
        return self.wall_time_s - self.planner_time_s

    @property
    def overhead_fraction(self) -> float:
        """:attr:`overhead_time_s` as a fraction of the wall time (NaN for an empty episode)."""
        return self.overhead_time_s / self.wall_time_s if self.wall_time_s > 0 else math.nan

    @property
    def label(self) -> str:
        """``policy`` plus scenario and agent count, for plot legends."""
        return f"{self.policy} {self.scenario} n={self.num_agents}".strip()

    # -- dict form --------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        data["agent_costs"] = [int(c) for c in self.agent_costs]
        data["goals_reached"] = [int(c) for c in self.goals_reached]
        data["params"] = dict(self.params)
        data["steps"] = [s.to_dict() for s in self.steps]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeRecord:
        values = {f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data}
        values["steps"] = [s if isinstance(s, StepRecord) else StepRecord.from_dict(s)
                           for s in values.get("steps", [])]
        return cls(**values)


# ---------------------------------------------------------------------------------------------
# JSON
# ---------------------------------------------------------------------------------------------
def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store a {type(value).__name__} in a record file")


def write_json(records: list[EpisodeRecord], path: str | Path) -> Path:
    """Write episodes with their steps to one JSON file; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "version": FORMAT_VERSION,
           "episodes": [r.to_dict() for r in records]}
    path.write_text(json.dumps(doc, default=_json_default, indent=1) + "\n", encoding="utf-8")
    return path


def read_json(path: str | Path) -> list[EpisodeRecord]:
    """Read a file written by :func:`write_json`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise MapfEnvError(f"{path}: expected a JSON record file, found invalid JSON ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise MapfEnvError(f"{path}: expected a {FORMAT!r} document, found "
                           f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    return [EpisodeRecord.from_dict(e) for e in doc["episodes"]]


# ---------------------------------------------------------------------------------------------
# CSV: one flat row per episode and per step. Column types come from the dataclass annotations,
# so fields added to PlannerStats later are written and read without changes here.
# ---------------------------------------------------------------------------------------------
_STATS_PREFIX = "stats."


def _encode(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, dict | list | tuple):
        return json.dumps(value, default=_json_default, sort_keys=True)
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)


def _parse_bool(text: str) -> bool:
    if text not in ("true", "false"):
        raise ValueError(f"expected true or false, found {text!r}")
    return text == "true"


def _decoder(annotation: object) -> Callable[[str], Any]:
    kind = str(annotation).replace(" ", "")
    optional = kind.endswith("|None")
    base = kind.removesuffix("|None")
    parse: Callable[[str], Any]
    if base.startswith(("dict", "list")):
        parse = json.loads
    elif base == "bool":
        parse = _parse_bool
    elif base == "int":
        parse = int
    elif base == "float":
        parse = float
    else:
        parse = str

    def decode(text: str) -> Any:
        if optional and text == "":
            return None
        return parse(text)

    return decode


def _columns(cls: type) -> list[tuple[str, Any]]:
    return [(f.name, _decoder(f.type)) for f in dataclasses.fields(cls)]


_EPISODE_COLUMNS = [c for c in _columns(EpisodeRecord) if c[0] != "steps"]
_STEP_COLUMNS = [c for c in _columns(StepRecord) if c[0] != "planner_stats"]
_STATS_COLUMNS = _columns(PlannerStats)


def steps_path_for(path: str | Path) -> Path:
    """The step file written next to an episode CSV: ``runs.csv`` -> ``runs_steps.csv``."""
    path = Path(path)
    return path.with_name(path.stem + "_steps" + (path.suffix or ".csv"))


def write_csv(records: list[EpisodeRecord], path: str | Path, *, append: bool = False) -> Path:
    """Write episodes to ``path`` and their steps to :func:`steps_path_for` (``path``).

    With ``append=True`` rows are added to existing files (the header is written once), with
    episode indices continuing after the ones already there.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    steps_path = steps_path_for(path)
    first_index = 0
    if append and path.exists():
        with path.open(newline="", encoding="utf-8") as fh:
            first_index = sum(1 for _ in csv.DictReader(fh))
    mode = "a" if append and path.exists() else "w"
    episode_header = ["episode"] + [name for name, _ in _EPISODE_COLUMNS]
    step_header = (["episode"] + [name for name, _ in _STEP_COLUMNS]
                   + [_STATS_PREFIX + name for name, _ in _STATS_COLUMNS])
    with path.open(mode, newline="", encoding="utf-8") as ef, \
            steps_path.open(mode if steps_path.exists() else "w", newline="", encoding="utf-8") as sf:
        episodes, steps = csv.writer(ef), csv.writer(sf)
        if mode == "w":
            episodes.writerow(episode_header)
        if mode == "w" or sf.tell() == 0:
            steps.writerow(step_header)
        for k, record in enumerate(records, start=first_index):
            episodes.writerow([k] + [_encode(getattr(record, n)) for n, _ in _EPISODE_COLUMNS])
            for step in record.steps:
                row = [k] + [_encode(getattr(step, n)) for n, _ in _STEP_COLUMNS]
                stats = step.planner_stats
                row += [""] * len(_STATS_COLUMNS) if stats is None else \
                    [_encode(getattr(stats, n)) for n, _ in _STATS_COLUMNS]
                steps.writerow(row)
    return path


def read_csv(path: str | Path) -> list[EpisodeRecord]:
    """Read files written by :func:`write_csv` (the step file is optional)."""
    path = Path(path)
    episodes: list[EpisodeRecord] = []
    with path.open(newline="", encoding="utf-8") as fh:
        for line, row in enumerate(csv.DictReader(fh), start=2):
            try:
                values = {name: decode(row[name]) for name, decode in _EPISODE_COLUMNS}
            except (KeyError, ValueError) as exc:
                raise MapfEnvError(f"{path}, line {line}: expected an episode row, found {exc}") from exc
            episodes.append(EpisodeRecord(**values))
    steps_path = steps_path_for(path)
    if steps_path.exists():
        with steps_path.open(newline="", encoding="utf-8") as fh:
            for line, row in enumerate(csv.DictReader(fh), start=2):
                try:
                    episode = episodes[int(row["episode"])]
                    values = {name: decode(row[name]) for name, decode in _STEP_COLUMNS}
                    if any(row.get(_STATS_PREFIX + name, "") for name, _ in _STATS_COLUMNS):
                        values["planner_stats"] = PlannerStats(**{
                            name: decode(row[_STATS_PREFIX + name])
                            for name, decode in _STATS_COLUMNS if _STATS_PREFIX + name in row})
                except (KeyError, ValueError, IndexError) as exc:
                    raise MapfEnvError(
                        f"{steps_path}, line {line}: expected a step row, found {exc}") from exc
                episode.steps.append(StepRecord(**values))
    return episodes


def save_records(records: list[EpisodeRecord], out_dir: str | Path, stem: str = "episodes",
                 ) -> dict[str, Path]:
    """Write ``<stem>.json``, ``<stem>.csv`` and ``<stem>_steps.csv`` into ``out_dir``."""
    out_dir = Path(out_dir)
    return {"json": write_json(records, out_dir / f"{stem}.json"),
            "csv": write_csv(records, out_dir / f"{stem}.csv"),
            "steps_csv": steps_path_for(out_dir / f"{stem}.csv")}
