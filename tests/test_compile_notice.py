"""The first-run notice: a line when numba's cache is cold, a heartbeat while a block runs."""

from __future__ import annotations

import io
import threading

from mapf_env.evaluation.compile_notice import FIRST_RUN, cache_is_cold, compiling_notice


def test_cold_cache_is_announced_and_the_heartbeat_keeps_talking():
    out = io.StringIO()
    release = threading.Event()
    with compiling_notice(out, interval=0.05, cold=True):
        # wait until three heartbeat lines have been written (no wall-clock assertion)
        while out.getvalue().count("... compiling kernels") < 3:
            release.wait(0.01)
    lines = out.getvalue().splitlines()
    assert lines[0] == FIRST_RUN + " ..."
    assert lines[-1].startswith("kernels compiled and cached (")
    assert sum("... compiling kernels:" in line for line in lines) >= 3


def test_warm_cache_and_a_short_block_print_nothing():
    out = io.StringIO()
    with compiling_notice(out, interval=60.0, cold=False):
        pass
    assert out.getvalue() == ""
    assert isinstance(cache_is_cold(), bool)


def test_warm_up_solves_the_conflict_patterns_with_every_planner():
    from mapf_env.evaluation import warmup

    solved = []

    class Recorder:
        def solve(self, inst, time_limit):
            solved.append((inst.num_agents, inst.grid.height, time_limit))

    warmup._solve_conflict_patterns(Recorder(), 60.0)
    assert solved == [(2, 3, 10.0), (2, 3, 10.0), (2, 8, 10.0)]
