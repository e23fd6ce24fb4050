"""Charts from episode records (matplotlib, headless: no pyplot, no window).

The thesis's evaluator drew two charts over the steps of a run — planner runtime and sum of costs
— with one line per algorithm and the points marked; :func:`plot_runtime_over_steps` and
:func:`plot_soc_over_steps` are those charts for any number of episode records. The thesis named
plotting the generated / expanded node counts as future work: :func:`plot_nodes_over_steps`.
:func:`plot_summary` aggregates over agent counts (success rate, runtime, SOC per policy);
a run at one agent count has no summary chart (:func:`summary_worth_drawing`). Lines differ in
marker, dash pattern and width as well as colour (:func:`line_style`), so identical series
(PBS and CBS on an easy instance) stay visible. Lifelong runs:
:func:`plot_throughput_over_steps` and :func:`plot_goals_per_agent`.

Every function takes a list of :class:`~mapf_env.evaluation.records.EpisodeRecord` and returns the
written path when ``path`` is given, else the matplotlib ``Figure``. They read records only.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.evaluation.records import EpisodeRecord

NODE_FIELDS: tuple[str, ...] = ("hl_generated", "hl_expanded", "ll_generated", "ll_expanded")
#: Readable names of the PlannerStats node counters (panel titles and axis labels).
NODE_TITLES: dict[str, str] = {
    "hl_generated": "High-level nodes generated",
    "hl_expanded": "High-level nodes expanded",
    "ll_generated": "Low-level nodes generated",
    "ll_expanded": "Low-level nodes expanded",
}
_MARKERS = "osD^v<>pX*"
_DASHES = ("-", "--", ":", "-.")


def line_style(k: int) -> dict[str, Any]:
    """Matplotlib line options of the ``k``-th line of a chart, distinct in every channel but
    colour: marker, dash pattern, width and marker size all change with ``k``, and markers after
    the first line are hollow. Two identical series (PBS and CBS both optimal on an easy
    instance) then still show both: a thick solid line with filled markers under a thinner
    dashed one with hollow markers."""
    return {
        "marker": _MARKERS[k % len(_MARKERS)],
        "linestyle": _DASHES[k % len(_DASHES)],
        "linewidth": max(0.9, 2.4 - 0.6 * k),
        "markersize": max(3.0, 6.5 - 1.5 * k),
        "markerfacecolor": None if k == 0 else "none",
        "zorder": 2 + k,   # later (thinner) lines on top
    }


def _figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (7.0, 4.0)) -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("plots need matplotlib: pip install 'mapf_env[viz]'") from exc
    fig = Figure(figsize=(size[0] * cols, size[1] * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _finish(fig: Any, path: str | Path | None, dpi: int = 100) -> Any:
    if path is None:
        return fig
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def record_labels(records: Sequence[EpisodeRecord]) -> list[str]:
    """Legend labels: the policy name, plus scenario / agent count / seed where they vary."""
    labels = []
    vary = {key: len({getattr(r, key) for r in records}) > 1
            for key in ("scenario", "num_agents", "seed")}
    for r in records:
        parts = [r.policy]
        if vary["scenario"]:
            parts.append(r.scenario)
        if vary["num_agents"]:
            parts.append(f"n={r.num_agents}")
        if vary["seed"]:
            parts.append(f"seed={r.seed}")
        labels.append(" ".join(parts))
    return labels


def _series(record: EpisodeRecord, value: str) -> tuple[np.ndarray, np.ndarray]:
    """(step, value) for the steps with a planner call; ``value`` names a PlannerStats field."""
    xs, ys = [], []
    for s in record.steps:
        if s.planner_stats is None:
            continue
        v = getattr(s.planner_stats, value)
        if value in ("sum_of_costs", "makespan") and v < 0:  # no solution in this call
            continue
        xs.append(s.step)
        ys.append(v)
    return np.asarray(xs, dtype=np.int64), np.asarray(ys, dtype=np.float64)


def _over_steps(ax: Any, records: Sequence[EpisodeRecord], value: str, ylabel: str,
                log_scale: bool) -> int:
    drawn = 0
    positive = False
    for k, (record, label) in enumerate(zip(records, record_labels(records), strict=True)):
        xs, ys = _series(record, value)
        if xs.size == 0:
            continue
        positive |= bool((ys > 0).any())
        style = line_style(k)
        if xs.size > 50:   # long runs: about 40 markers per line, offset so equal lines interleave
            every = xs.size // 40
            style["markevery"] = ((k * max(1, every // 2)) % every, every)
        ax.plot(xs, ys, label=label, **style)
        for step in (s.step for s in record.steps if s.failure):
            # a failed call has no plan: a vertical mark, so the gap is not mistaken for no data
            ax.axvline(step, color="red", alpha=0.25, linestyle=":", linewidth=1)
        drawn += 1
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    if log_scale and positive:   # log axes need a positive value; all-zero counters stay linear
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(fontsize="small")
    else:
        ax.text(0.5, 0.5, "no planner calls recorded", ha="center", va="center",
                transform=ax.transAxes)
    return drawn


def plot_runtime_over_steps(records: Sequence[EpisodeRecord], path: str | Path | None = None, *,
                            title: str | None = None, log_scale: bool = False) -> Any:
    """Planner runtime (``stats.runtime_s``) per step, one line per record (thesis chart 1).

    Steps whose planner call failed are marked with dotted red vertical lines.
    """
    fig, axes = _figure()
    _over_steps(axes[0, 0], records, "runtime_s", "planner runtime per step [s]", log_scale)
    axes[0, 0].set_title(title or "Planner runtime over steps")
    return _finish(fig, path)


def plot_soc_over_steps(records: Sequence[EpisodeRecord], path: str | Path | None = None, *,
                        title: str | None = None) -> Any:
    """Sum of costs of each step's plan (from the current positions), one line per record
    (thesis chart 2). With ``replan="every_step"`` it falls as robots approach their goals."""
    fig, axes = _figure()
    _over_steps(axes[0, 0], records, "sum_of_costs", "sum of costs of the step's plan", False)
    axes[0, 0].set_title(title or "Sum of costs over steps")
    return _finish(fig, path)


def plot_nodes_over_steps(records: Sequence[EpisodeRecord], path: str | Path | None = None, *,
                          fields: Sequence[str] = NODE_FIELDS, log_scale: bool = True,
                          title: str | None = None) -> Any:
    """High- and low-level generated / expanded nodes per step, one panel per counter."""
    cols = 2 if len(fields) > 1 else 1
    rows = math.ceil(len(fields) / cols)
    fig, axes = _figure(rows, cols, size=(5.5, 3.5))
    for k, name in enumerate(fields):
        ax = axes[k // cols, k % cols]
        heading = NODE_TITLES.get(name, name.replace("_", " "))
        _over_steps(ax, records, name, heading.lower() + " per step", log_scale)
        ax.set_title(heading)
    for k in range(len(fields), rows * cols):
        axes[k // cols, k % cols].set_visible(False)
    fig.suptitle(title or "Search nodes over steps")
    return _finish(fig, path)


def summarize(records: Sequence[EpisodeRecord]) -> dict[str, dict[int, dict[str, float]]]:
    """Per policy and agent count: ``episodes``, ``success_rate``, ``max_runtime_s`` (largest
    per-step planner runtime over the episodes), ``mean_runtime_s`` (mean per planner call),
    ``soc`` and ``makespan`` (means over successful episodes; NaN if none)."""
    groups: dict[str, dict[int, list[EpisodeRecord]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        groups[r.policy][r.num_agents].append(r)
    out: dict[str, dict[int, dict[str, float]]] = {}
    for policy, by_n in groups.items():
        out[policy] = {}
        for n, rs in sorted(by_n.items()):
            runtimes = np.concatenate([r.planner_runtimes() for r in rs]) if rs else np.zeros(0)
            solved = [r for r in rs if r.success]
            out[policy][n] = {
                "episodes": float(len(rs)),
                "success_rate": sum(r.success for r in rs) / len(rs),
                "max_runtime_s": float(runtimes.max()) if runtimes.size else math.nan,
                "mean_runtime_s": float(runtimes.mean()) if runtimes.size else math.nan,
                "soc": float(np.mean([r.sum_of_costs for r in solved])) if solved else math.nan,
                "makespan": float(np.mean([r.makespan for r in solved])) if solved else math.nan,
            }
    return out


_SUMMARY_PANELS = (("success_rate", "success rate", False),
                   ("max_runtime_s", "max planner runtime per step [s]", True),
                   ("soc", "sum of costs (solved episodes)", False))


def summary_worth_drawing(records: Sequence[EpisodeRecord]) -> bool:
    """Whether :func:`plot_summary` has a line to draw: some policy ran at two or more agent
    counts. A single-size run would give one point per policy, which the episode table says
    better, so the package's commands and examples skip the chart then."""
    counts: dict[str, set[int]] = defaultdict(set)
    for r in records:
        counts[r.policy].add(r.num_agents)
    return any(len(ns) > 1 for ns in counts.values())


def plot_summary(records: Sequence[EpisodeRecord], path: str | Path | None = None, *,
                 title: str | None = None) -> Any:
    """Success rate, max runtime per step and SOC over agent counts, one line per policy
    (worth drawing when :func:`summary_worth_drawing`)."""
    table = summarize(records)
    fig, axes = _figure(1, len(_SUMMARY_PANELS), size=(4.5, 3.6))
    for k, (key, ylabel, log_scale) in enumerate(_SUMMARY_PANELS):
        ax = axes[0, k]
        for j, (policy, by_n) in enumerate(table.items()):
            ns = sorted(by_n)
            ys = [by_n[n][key] for n in ns]
            ax.plot(ns, ys, label=policy, **line_style(j))
        ax.set_xlabel("agents")
        ax.set_ylabel(ylabel)
        if key == "success_rate":
            ax.set_ylim(-0.05, 1.05)
        if log_scale and any(np.isfinite(v[key]) and v[key] > 0
                             for by_n in table.values() for v in by_n.values()):
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if table:
            ax.legend(fontsize="small")
    fig.suptitle(title or "Over agent counts")
    return _finish(fig, path)


def write_thesis_charts(records: Sequence[EpisodeRecord], out_dir: str | Path,
                        prefix: str = "") -> dict[str, Path]:
    """Write the runtime, SOC and node charts of ``records`` into ``out_dir``."""
    out_dir = Path(out_dir)
    return {
        "runtime": plot_runtime_over_steps(records, out_dir / f"{prefix}runtime_over_steps.png"),
        "soc": plot_soc_over_steps(records, out_dir / f"{prefix}soc_over_steps.png"),
        "nodes": plot_nodes_over_steps(records, out_dir / f"{prefix}nodes_over_steps.png"),
    }


# ---------------------------------------------------------------------------------------------
# lifelong charts: throughput over time, goals reached per agent
# ---------------------------------------------------------------------------------------------
def plot_throughput_over_steps(records: Sequence[EpisodeRecord], path: str | Path | None = None,
                               *, window: int = 16, title: str | None = None) -> Any:
    """Throughput over the steps, one colour per record: the cumulative throughput (goals
    reached so far / steps so far, solid; its last value is the record's ``throughput``) and
    the goals reached per step averaged over the last ``window`` steps (thin, same colour)."""
    fig, axes = _figure()
    ax = axes[0, 0]
    drawn = 0
    for k, (record, label) in enumerate(zip(records, record_labels(records), strict=True)):
        if not record.steps:
            continue
        steps = np.arange(1, len(record.steps) + 1)
        style = line_style(k)
        (line,) = ax.plot(steps, record.throughput_over_steps(), label=label,
                          linestyle=style["linestyle"], linewidth=style["linewidth"],
                          zorder=style["zorder"])
        per_step = np.array([s.goals_reached for s in record.steps], dtype=np.float64)
        w = max(1, min(int(window), per_step.size))
        rolling = np.convolve(per_step, np.ones(w) / w, mode="valid")
        ax.plot(steps[w - 1:], rolling, linewidth=0.7, alpha=0.5, color=line.get_color())
        drawn += 1
    ax.set_xlabel("step")
    ax.set_ylabel("goals reached per step")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(fontsize="small")
    ax.set_title(title or f"Throughput (solid: cumulative; thin: mean of the last {window} "
                          "steps)")
    return _finish(fig, path)


def plot_goals_per_agent(records: Sequence[EpisodeRecord], path: str | Path | None = None, *,
                         title: str | None = None) -> Any:
    """Goals reached per agent, agents sorted from most to fewest, one line per record (a
    flat line: work spread evenly; a steep one: some agents do most of it)."""
    fig, axes = _figure()
    ax = axes[0, 0]
    drawn = 0
    for k, (record, label) in enumerate(zip(records, record_labels(records), strict=True)):
        if not record.goals_reached:
            continue
        goals = np.sort(np.asarray(record.goals_reached))[::-1]
        style = line_style(k)   # identical distributions stay visible, as in the other charts
        ax.step(np.arange(goals.size), goals, where="mid", linestyle=style["linestyle"],
                linewidth=style["linewidth"], zorder=style["zorder"],
                label=f"{label} (mean {goals.mean():.2f})")
        drawn += 1
    ax.set_xlabel("agents, sorted by goals reached")
    ax.set_ylabel("goals reached")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(fontsize="small")
    ax.set_title(title or "Goals reached per agent")
    return _finish(fig, path)


def write_lifelong_charts(records: Sequence[EpisodeRecord], out_dir: str | Path,
                          prefix: str = "") -> dict[str, Path]:
    """Write the throughput and goals-per-agent charts of ``records`` into ``out_dir``."""
    out_dir = Path(out_dir)
    return {
        "throughput": plot_throughput_over_steps(
            records, out_dir / f"{prefix}throughput_over_steps.png"),
        "goals": plot_goals_per_agent(records, out_dir / f"{prefix}goals_per_agent.png"),
    }
