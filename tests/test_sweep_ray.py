"""Sweeps on a local Ray cluster (``ray.init(num_cpus=2)``); skipped when ray is not installed.

Run: ``/work/venvs/clients-rllib/bin/python -m pytest tests/test_sweep_ray.py`` (any venv with
``ray``; see docs/rl-clients.md, "Testing the clients").
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from mapf_env.evaluation.records import read_csv
from mapf_env.evaluation.sweep import SweepConfig, run_sweep

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.clients

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def local_cluster():
    import os

    # the workers import the package and the test fakes from these folders
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(TESTS.parent), str(TESTS), os.environ.get("PYTHONPATH", "")])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.environ["PYTHONPATH"]}})
    yield
    ray.shutdown()


def test_sweep_on_local_ray_records_every_cell_and_resumes(local_cluster, tmp_path):
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    config = SweepConfig(maps=("empty-8-8",), scenarios=("generated",), agents=(2, 3),
                         policies=("pbs", "random", "py:sweep_fakes:hang",
                                   "py:sweep_fakes:crash"),
                         seeds=(0,), max_cycles=12, cell_time_limit=10.0, warmup=False)
    records = run_sweep(config, tmp_path, ray="auto", progress=False)
    assert len(records) == 8
    by = {(json.loads(r.params["cell"])[3], r.num_agents): r for r in records}
    for n in (2, 3):
        assert by[("pbs", n)].success and by[("random", n)].num_steps > 0
        assert by[("py:sweep_fakes:hang", n)].aborted.startswith("timeout")
        assert by[("py:sweep_fakes:crash", n)].aborted.startswith("crashed")
    assert len(read_csv(tmp_path / "sweep.csv")) == 8
    again = []
    run_sweep(config, tmp_path, ray="auto", progress=False, on_record=again.append)
    assert again == []
