"""The charts stay readable: identical series both visible, readable titles, no one-point summary."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import needs
from evaluation_fakes import ScriptedPlanner, TinyEnv, straight_paths

from mapf_env.core.grid import GridMap
from mapf_env.evaluation import plots, run_episode
from mapf_env.policies import ExpertPolicy

CORRIDOR = GridMap.from_ascii(".......\n.......\n", name="corridor")
g = CORRIDOR.cell_id


def record(policy: str, num_agents: int = 2):
    env = TinyEnv(CORRIDOR, [g(0, 0), g(1, 6)], [g(0, 4), g(1, 2)])
    rec = run_episode(env, ExpertPolicy(ScriptedPlanner(straight_paths, ["solve"])), seed=1)
    return dataclasses.replace(rec, policy=policy, num_agents=num_agents)


@needs("matplotlib", "viz")
def test_identical_series_differ_in_marker_dash_and_width():
    pbs, cbs = record("pbs"), record("cbs")
    fig = plots.plot_soc_over_steps([cbs, pbs])
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2
    a, b = lines
    assert list(a.get_ydata()) == list(b.get_ydata())            # the same numbers...
    assert a.get_marker() != b.get_marker()                       # ...drawn distinguishably
    assert a.get_linestyle() != b.get_linestyle()
    assert a.get_linewidth() > b.get_linewidth() and a.get_zorder() < b.get_zorder()
    assert b.get_markerfacecolor() == "none"                      # hollow: the one below shows


@needs("matplotlib", "viz")
def test_node_panels_have_readable_titles():
    fig = plots.plot_nodes_over_steps([record("pbs")])
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["High-level nodes generated", "High-level nodes expanded",
                      "Low-level nodes generated", "Low-level nodes expanded"]
    assert all("_" not in ax.get_ylabel() for ax in fig.axes if ax.get_visible())


def test_summary_only_over_several_agent_counts():
    one_size = [record("pbs"), record("cbs")]
    assert not plots.summary_worth_drawing(one_size)
    assert plots.summary_worth_drawing(one_size + [record("pbs", num_agents=4)])
    assert not plots.summary_worth_drawing([])


@needs("matplotlib", "viz")
def test_summary_lines_use_the_same_styles():
    records = [record("pbs"), record("pbs", 4), record("cbs"), record("cbs", 4)]
    fig = plots.plot_summary(records)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 2 and lines[0].get_linestyle() != lines[1].get_linestyle()


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__])


@needs("matplotlib", "viz")
def test_long_series_thin_their_markers_and_interleave():
    import numpy as np

    from mapf_env.evaluation.records import EpisodeRecord

    base = record("pbs")
    step = base.steps[0]
    long = dataclasses.replace(base, steps=[dataclasses.replace(step, step=t) for t in range(120)])
    fig = plots.plot_soc_over_steps([long, dataclasses.replace(long, policy="cbs")])
    a, b = fig.axes[0].get_lines()
    assert isinstance(long, EpisodeRecord)
    (a0, ea), (b0, eb) = a.get_markevery(), b.get_markevery()
    assert ea == eb == 3 and a0 != b0          # 40 markers each, not on the same points
    assert np.array_equal(a.get_ydata(), b.get_ydata())
