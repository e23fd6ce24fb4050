"""``cancel_scope``: a planner call ends soon after its cancel event is set (the GUI's Reset)."""

from __future__ import annotations

import math
import threading

import pytest
from conftest import data_file

from mapf_env.planners import make_planner
from mapf_env.planners.base import Deadline, cancel_scope


def test_deadline_expires_when_the_scope_event_is_set():
    event = threading.Event()
    with cancel_scope(event):
        deadline = Deadline(60.0)
        assert not deadline.expired()
        event.set()
        assert deadline.expired()
    assert not Deadline(60.0).expired()  # outside the scope: time only
    other = threading.Event()
    other.set()
    results = []
    worker = threading.Thread(target=lambda: results.append(Deadline(60.0).expired()))
    with cancel_scope(other):  # the scope is per thread
        worker.start()
        worker.join()
    assert results == [False]


@pytest.mark.parametrize("name", ["cbs", "pbs"])
def test_a_long_planner_call_returns_soon_after_cancel(name, warehouse_map):
    scen = data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen")
    from mapf_env.maps import load_scenario

    scenario = load_scenario(scen)
    # compile (or load) the numba kernels first: a fresh CI clone has no cache, and a planner
    # cannot look at its deadline while numba compiles its low level
    make_planner(name).solve(scenario.instance(warehouse_map, num_agents=5), time_limit=60.0)
    instance = scenario.instance(warehouse_map, num_agents=300)
    # no time limit: only the cancel can end this call with "timeout" (a planner that ignored
    # it would run to its own end, "solved" after minutes or never, instead of failing fast)
    event = threading.Event()
    timer = threading.Timer(0.3, event.set)
    with cancel_scope(event):
        timer.start()
        result = make_planner(name).solve(instance, time_limit=math.inf, seed=0)
    timer.cancel()
    if result.status != "timeout" and not event.is_set():
        pytest.skip(f"{name} ended ({result.status}) within the 0.3 s before the cancel")
    assert result.status == "timeout"
