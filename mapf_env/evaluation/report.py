"""Text tables of episode records (plain, aligned columns, or Markdown for docs)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from mapf_env.evaluation.records import EpisodeRecord


def fmt_seconds(value: float) -> str:
    """Seconds with three significant digits (``"-"`` for NaN)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if value == 0:
        return "0"
    if value >= 100:
        return f"{value:.0f}"
    return f"{value:.3g}"


def format_table(headers: Sequence[str], rows: Sequence[Sequence[object]], *,
                 markdown: bool = False) -> str:
    """Rows of cells as an aligned text table, or a Markdown table."""
    cells = [[str(c) for c in row] for row in rows]
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in cells]
        return "\n".join(lines)
    widths = [max([len(h)] + [len(r[k]) for r in cells]) for k, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.rjust(w) if k else c.ljust(w)
                        for k, (c, w) in enumerate(zip(row, widths, strict=True))) for row in cells]
    return "\n".join(lines)


EPISODE_HEADERS = ("policy", "scenario", "agents", "success", "steps", "SOC", "lower bound",
                   "goals", "throughput", "max s/step", "mean s/step", "calls", "failed", "wall s", "overhead")


def episode_rows(records: Sequence[EpisodeRecord]) -> list[list[object]]:
    rows = []
    for r in records:
        rows.append([
            r.policy, r.scenario, r.num_agents, "yes" if r.success else ("aborted" if r.aborted else "no"),
            r.num_steps, r.sum_of_costs, r.lower_bound_soc, sum(r.goals_reached),
            f"{r.throughput:.3f}", fmt_seconds(r.max_step_runtime_s),
            fmt_seconds(r.mean_step_runtime_s), r.planner_calls, r.planner_failures,
            fmt_seconds(r.wall_time_s), _overhead_cell(r),
        ])
    return rows


def _overhead_cell(record: EpisodeRecord) -> str:
    """The overhead share, or ``"-"`` when it does not apply: without planner calls (a random
    or learned policy) everything is "outside planner calls", and 100% would say nothing."""
    if record.planner_calls == 0 or math.isnan(record.overhead_fraction):
        return "-"
    return f"{100 * record.overhead_fraction:.1f}%"


def episode_table(records: Sequence[EpisodeRecord], *, markdown: bool = False) -> str:
    """One row per episode: success, steps, SOC, per-step planner runtime, overhead share.

    ``overhead`` is the share of the episode's wall time spent outside planner calls (building
    instances, turning paths into actions, env steps); ``-`` for a policy that made no planner
    call.
    """
    return format_table(EPISODE_HEADERS, episode_rows(records), markdown=markdown)
