"""Chapter 5 of the source thesis, reproduced through the env's step loop.

Setup (THESIS.md): map ``warehouse-10-20-10-2-1``, scenarios ``warehouse-10-20-10-2-1-even-1..5``,
10/30/50/60/70/80/90/100 robots, CBS and PBS as :class:`~mapf_env.policies.ExpertPolicy` with
``replan="every_step"`` (a fresh plan from the current positions at every step, as the thesis's
controller sent one), one minute per planner call. Robots are chosen by bucket as in the thesis
(``protocol="buckets"``, see :func:`mapf_env.evaluation.runner.thesis_buckets`) or as the first N
rows of the file (``protocol="first-n"``, the standard MovingAI protocol, much harder here).

A run that fails a planner call with no plan to fall back on is stopped there
(``max_planner_failures=1``: "fails the one-minute limit" in the thesis's words), and by default a
planner that failed on a scenario is not run on that scenario with more robots.

The table (:func:`thesis_table`) uses the thesis's terms: per robot count and planner, how many
scenarios were solved, the largest and the mean planner runtime per step, the steps until all
robots were on their goals (the thesis's count looks like one less than ours, see THESIS.md), and
the sum of costs (DESIGN.md definition, from the env's trajectory).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any, SupportsInt, cast

import numpy as np

from mapf_env.evaluation import plots
from mapf_env.evaluation.records import EpisodeRecord, save_records
from mapf_env.evaluation.report import fmt_seconds, format_table
from mapf_env.evaluation.runner import NOT_RUN
from mapf_env.evaluation.warmup import warm_up  # noqa: F401 - its old home, kept importable

THESIS_MAP = "warehouse-10-20-10-2-1"
THESIS_SCENARIOS: tuple[str, ...] = tuple(f"{THESIS_MAP}-even-{k}" for k in range(1, 6))
THESIS_AGENT_COUNTS: tuple[int, ...] = (10, 30, 50, 60, 70, 80, 90, 100)
THESIS_PLANNERS: tuple[str, ...] = ("pbs", "cbs")

#: The thesis's results (THESIS.md), per robot count: (CBS, PBS).
THESIS_RESULTS: dict[int, tuple[str, str]] = {
    10: ("< 0.003 s per step; all at goal after 5 steps", "same cost as CBS"),
    30: ("< 0.004 s per step; 15 steps", "same cost"),
    50: ("< 0.1 s per step (chapter text: < 0.003 s); 22 steps", "same cost"),
    60: ("fails the 1 min limit on even-1", "< 0.1 s per step; 30 steps"),
    70: ("~12 s at the first step (even-4), then fast; 33 steps",
         "0.1-0.2 s at the first step, same cost"),
    90: ("fails on all five scenarios", "< 0.2 s per step on all five"),
    100: ("fails", "< 0.3 s per step; 49 steps (even-1)"),
}


def run_thesis(*, map: Any = THESIS_MAP, scenarios: Sequence[Any] = THESIS_SCENARIOS,
               agent_counts: Sequence[int] = THESIS_AGENT_COUNTS,
               planners: Sequence[str] = THESIS_PLANNERS, protocol: str = "buckets",
               time_limit: float = 60.0, replan: str = "every_step", switch: str = "if_better",
               max_cycles: int = 512,
               max_planner_failures: int | None = 1, skip_larger_after_failure: bool = True,
               warmup: bool = True, progress: bool = True, step_progress: bool = False,
               out: str | Path | None = None, workers: int = 0, ray: str | None = None,
               resume: bool = False) -> list[EpisodeRecord]:
    """Run the experiment; returns one record per (scenario, robots, planner).

    The experiment is one sweep (:func:`mapf_env.evaluation.sweep.thesis_config`): ``workers``
    processes (0: this process, the default) or Ray (``ray``) run its cells, and every finished
    run is appended to ``out/sweep.csv`` at once (a long run that is interrupted keeps what it
    has; ``resume=True`` continues it, else the folder's table starts afresh). The records, the
    JSON, the charts and the table are written at the end (:func:`write_outputs`).
    ``step_progress`` is kept for callers; the sweep shows one bar over runs.
    """
    import tempfile

    from mapf_env.evaluation.sweep import TABLE, run_sweep, thesis_config

    config = thesis_config(
        map=map, scenarios=scenarios, agent_counts=agent_counts, planners=planners,
        protocol=protocol, time_limit=time_limit, replan=replan, switch=switch,
        max_cycles=max_cycles, max_planner_failures=max_planner_failures,
        skip_larger_after_failure=skip_larger_after_failure, warmup=warmup)
    with tempfile.TemporaryDirectory(prefix="mapf_env_thesis_") as scratch:
        table_dir = Path(out) if out is not None else Path(scratch)
        if not resume:
            for stale in (TABLE, TABLE.replace(".csv", "_steps.csv"), "sweep.parquet"):
                (table_dir / stale).unlink(missing_ok=True)
        records = run_sweep(config, table_dir, workers=workers, ray=ray, progress=progress)
    for record in records:   # the cell key is the sweep's bookkeeping, not a thesis column
        record.params.pop("cell", None)
    if out is not None:
        write_outputs(records, out, num_scenarios=len(scenarios))
    return records


# ---------------------------------------------------------------------------------------------
# table and charts
# ---------------------------------------------------------------------------------------------
THESIS_HEADERS = ("robots", "planner", "solved", "max s/step", "mean s/step", "steps", "SOC",
                  "overhead")


def _range(values: list[float]) -> str:
    if not values:
        return "-"
    lo, hi, mean = min(values), max(values), float(np.mean(values))
    return f"{mean:.0f}" if lo == hi else f"{mean:.1f} ({lo:.0f}-{hi:.0f})"


def thesis_rows(records: Sequence[EpisodeRecord], num_scenarios: int | None = None,
                ) -> list[list[object]]:
    """Rows of :data:`THESIS_HEADERS`; steps and SOC are means (min-max) over solved scenarios,
    runtimes cover every planner call of every run (failed calls included; for a policy without
    planner calls, such as the learned one, every step's ``act`` time), overhead is the
    median over runs of the share of wall time outside planner calls. Scenarios skipped after a
    failure at fewer robots count as not solved and are marked "not run"."""
    groups: dict[tuple[int, str], list[EpisodeRecord]] = defaultdict(list)
    for r in records:
        groups[(r.num_agents, r.policy)].append(r)
    rows = []
    for (n, policy), rs in sorted(groups.items()):
        total = num_scenarios if num_scenarios is not None else len(rs)
        not_run = sum(r.aborted.startswith(NOT_RUN) for r in rs)
        rs = [r for r in rs if not r.aborted.startswith(NOT_RUN)]
        solved = [r for r in rs if r.success]
        runtimes = np.concatenate([r.planner_runtimes() for r in rs] + [np.zeros(0)])
        if not runtimes.size:  # a policy without planner calls (learned): its act() time
            runtimes = np.array([st.action_time_s for r in rs for st in r.steps])
        overheads = [r.overhead_fraction for r in rs
                     if r.planner_calls and not math.isnan(r.overhead_fraction)]
        rows.append([
            n, policy, f"{len(solved)}/{total}" + (f" ({not_run} not run)" if not_run > 0 else ""),
            fmt_seconds(float(runtimes.max()) if runtimes.size else math.nan),
            fmt_seconds(float(runtimes.mean()) if runtimes.size else math.nan),
            _range([r.num_steps for r in solved]), _range([r.sum_of_costs for r in solved]),
            f"{100 * float(np.median(overheads)):.1f}%" if overheads else "-",
        ])
    return rows


def thesis_table(records: Sequence[EpisodeRecord], *, num_scenarios: int | None = None,
                 markdown: bool = False) -> str:
    """The experiment's summary in the thesis's terms (see :func:`thesis_rows`)."""
    return format_table(THESIS_HEADERS, thesis_rows(records, num_scenarios), markdown=markdown)


def _ours(row: list[object] | None) -> str:
    if row is None:
        return "-"
    return (f"{row[2]} solved; max {row[3]} s, mean {row[4]} s per step; {row[5]} steps; "
            f"SOC {row[6]}")


def comparison_table(records: Sequence[EpisodeRecord], *, num_scenarios: int | None = None,
                     markdown: bool = True) -> str:
    """The thesis's reported results next to ours, one row per robot count."""
    ours: dict[int, dict[str, list[object]]] = defaultdict(dict)
    for row in thesis_rows(records, num_scenarios):
        ours[int(cast(SupportsInt, row[0]))][str(row[1])] = row
    headers = ("robots", "CBS (thesis)", "CBS (ours)", "PBS (thesis)", "PBS (ours)")
    rows = []
    for n in sorted(set(THESIS_RESULTS) | set(ours)):
        cbs_thesis, pbs_thesis = THESIS_RESULTS.get(n, ("-", "-"))
        rows.append([n, cbs_thesis, _ours(ours.get(n, {}).get("cbs")),
                     pbs_thesis, _ours(ours.get(n, {}).get("pbs"))])
    return format_table(headers, rows, markdown=markdown)


def _chart_runs(records: Sequence[EpisodeRecord]) -> dict[int, tuple[str, list[EpisodeRecord]]]:
    """Per robot count, the scenario whose runs to chart: the one where the most policies ran
    (ties: the earliest), and those runs."""
    runs: dict[int, dict[str, list[EpisodeRecord]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        if not r.aborted.startswith(NOT_RUN):
            runs[r.num_agents][r.scenario].append(r)
    chosen = {}
    for n, by_scen in runs.items():
        scen = max(by_scen, key=lambda name: len(by_scen[name]))   # max keeps the first of ties
        chosen[n] = (scen, by_scen[scen])
    return chosen


def write_outputs(records: Sequence[EpisodeRecord], out: str | Path, *,
                  num_scenarios: int | None = None) -> dict[str, Path]:
    """Records (JSON, CSV), the table (``table.txt``, ``table.md``) and the charts: per robot
    count the thesis's runtime and SOC charts on one scenario (one line per planner; the scenario
    where the most planners ran), the summary over robot counts, and node counts at the largest
    robot count."""
    out = Path(out)
    written = dict(save_records(list(records), out, stem="thesis"))
    (out / "table.txt").write_text(thesis_table(records, num_scenarios=num_scenarios) + "\n")
    (out / "table.md").write_text(
        thesis_table(records, num_scenarios=num_scenarios, markdown=True) + "\n\n"
        + comparison_table(records, num_scenarios=num_scenarios) + "\n")
    written["table"] = out / "table.txt"
    if not records:
        return written
    by_n = _chart_runs(records)
    for n, (scen, rs) in sorted(by_n.items()):
        written[f"runtime_n{n}"] = plots.plot_runtime_over_steps(
            rs, out / f"runtime_n{n}.png", title=f"Planner runtime over steps, {scen}, {n} robots")
        written[f"soc_n{n}"] = plots.plot_soc_over_steps(
            rs, out / f"soc_n{n}.png", title=f"Sum of costs over steps, {scen}, {n} robots")
    if by_n:
        n_max = max(by_n)
        scen, rs = by_n[n_max]
        written["nodes"] = plots.plot_nodes_over_steps(
            rs, out / f"nodes_n{n_max}.png", title=f"Search nodes over steps, {scen}, {n_max} robots")
    if plots.summary_worth_drawing(records):   # one robot count: one point per line
        written["summary"] = plots.plot_summary(records, out / "summary.png",
                                                title="Thesis experiment over robot counts")
    return written
