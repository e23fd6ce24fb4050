"""Sweeps: the grid, the table that resumes, failures that lose nothing, the executors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from mapf_env.errors import MapfEnvError
from mapf_env.evaluation.records import read_csv
from mapf_env.evaluation.sweep import (
    SweepConfig,
    cells,
    chains,
    load_config,
    read_table,
    run_sweep,
)

TESTS = Path(__file__).resolve().parent
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

SMALL = dict(maps=("empty-8-8",), scenarios=(None,), agents=(2, 4), policies=("pbs", "random"),
             seeds=(0, 1), max_cycles=24, warmup=False)


def _key_fields(record):
    return (record.map_name, record.num_agents, record.policy, record.seed)


def test_grid_order_and_chains():
    config = SweepConfig(**SMALL)
    grid = cells(config)
    assert len(grid) == 8 and len({c.key for c in grid}) == 8
    assert [(c.agents, c.policy, c.seed) for c in grid[:4]] == [
        (2, "pbs", 0), (2, "pbs", 1), (2, "random", 0), (2, "random", 1)]
    assert all(len(ch) == 1 for ch in chains(config, grid))
    skip = SweepConfig(**{**SMALL, "skip_larger_after_failure": True})
    grouped = chains(skip, cells(skip))
    assert [[(c.agents, c.seed) for c in ch] for ch in grouped] == [
        [(2, 0), (2, 1), (4, 0), (4, 1)]] * 2


def test_in_process_sweep_writes_one_table_and_resumes(tmp_path):
    config = SweepConfig(**{**SMALL, "agents": (2,)})
    first = run_sweep(config, tmp_path, workers=0, progress=False)
    assert len(first) == 4 and all(r.num_steps > 0 for r in first)
    assert all(r.success for r in first if r.policy == "pbs")
    rows = read_csv(tmp_path / "sweep.csv")
    assert len(rows) == 4 and all(json.loads(r.params["cell"]) for r in rows)
    # the grid grows: only the new cells run; the old ones are never recomputed
    grown = SweepConfig(**SMALL)
    new = []
    records = run_sweep(grown, tmp_path, workers=0, progress=False, on_record=new.append)
    assert len(records) == 8 and len(new) == 4 and {r.num_agents for r in new} == {4}
    assert [_key_fields(r) for r in records[:2]] == [_key_fields(r) for r in first[:2]]
    again = []
    run_sweep(grown, tmp_path, workers=0, progress=False, on_record=again.append)
    assert again == [] and len(read_csv(tmp_path / "sweep.csv")) == 8


def test_records_equal_those_of_evaluate(tmp_path):
    from mapf_env.evaluation import evaluate
    from mapf_env.policies import make_policy

    config = SweepConfig(**SMALL)
    ours = run_sweep(config, tmp_path, workers=0, progress=False)
    theirs = evaluate("empty-8-8", [None], agent_counts=[2, 4],
                      policies=[make_policy("pbs"), make_policy("random")], seeds=[0, 1],
                      max_cycles=24, progress=False)
    timing = {"wall_time_s", "action_time_s", "planner_time_s", "env_step_time_s", "steps",
              "params", "scenario"}
    for a, b in zip(ours, theirs, strict=True):
        da, db = a.to_dict(), b.to_dict()
        assert {k: v for k, v in da.items() if k not in timing} == \
               {k: v for k, v in db.items() if k not in timing}
        assert {k: v for k, v in a.params.items() if k != "cell"} == b.params


def test_failures_are_recorded_and_lose_no_other_cell(tmp_path):
    # no time limit here: what is decided does not depend on the machine's load
    config = SweepConfig(maps=("empty-8-8",), scenarios=(None,), agents=(2,),
                         policies=("random", "py:sweep_fakes:crash", "py:sweep_fakes:boom",
                                   "pbs"),
                         seeds=(0, 1), max_cycles=10, cell_time_limit=None, warmup=True)
    records = run_sweep(config, tmp_path, workers=2, progress=False)
    assert len(records) == 8 and len(read_table(tmp_path)) == 8
    for r in records:
        policy = json.loads(r.params["cell"])[3]
        if policy == "py:sweep_fakes:crash":   # each crash kills its worker; the next is fresh
            assert r.aborted == "crashed: worker exited with code 3"
        elif policy == "py:sweep_fakes:boom":
            assert r.aborted == "error: RuntimeError: this policy always fails"
        else:
            assert r.aborted == "" and r.num_steps > 0
    assert sum(r.success for r in records if r.policy == "pbs") == 2
    assert not any(r.success for r in records if r.aborted)
    # a later run retries nothing unless asked to, then only the failed cells
    again = []
    run_sweep(config, tmp_path, workers=0, progress=False, on_record=again.append)
    assert again == []
    retried = []
    run_sweep(config, tmp_path, workers=2, progress=False, on_record=retried.append,
              retry_failed=True)
    assert sorted(json.loads(r.params["cell"])[3] for r in retried) == \
        ["py:sweep_fakes:boom"] * 2 + ["py:sweep_fakes:crash"] * 2


def test_a_cell_over_its_time_limit_is_stopped_and_loses_no_other_cell(tmp_path):
    # the hanging cell sleeps for an hour, so it times out whatever the load; the others are
    # tiny, and under extreme load they too may time out: recorded as such, never lost
    config = SweepConfig(maps=("empty-8-8",), scenarios=(None,), agents=(2,),
                         policies=("py:sweep_fakes:hang", "random", "pbs"), seeds=(0,),
                         max_cycles=10, cell_time_limit=2.0, warmup=True)
    records = run_sweep(config, tmp_path, workers=2, progress=False)
    by_policy = {json.loads(r.params["cell"])[3]: r for r in records}
    assert set(by_policy) == {"py:sweep_fakes:hang", "random", "pbs"}
    assert by_policy["py:sweep_fakes:hang"].aborted == "timeout: cell over 2 s"
    for name in ("random", "pbs"):
        r = by_policy[name]
        assert r.aborted in ("", "timeout: cell over 2 s")
        assert r.num_steps == 10 if name == "random" and not r.aborted else True
    assert len(read_table(tmp_path)) == 3


@pytest.mark.slow
def test_spawned_workers_record_crashes_too(tmp_path):
    # the start method of platforms without fork (macOS, Windows)
    config = SweepConfig(maps=("empty-8-8",), scenarios=(None,), agents=(2,),
                         policies=("py:sweep_fakes:crash", "random"), seeds=(0,),
                         max_cycles=10, cell_time_limit=None, warmup=False)
    records = run_sweep(config, tmp_path, workers=1, progress=False, start_method="spawn")
    assert [r.aborted for r in records] == ["crashed: worker exited with code 3", ""]
    assert records[1].num_steps == 10


def test_skip_larger_after_failure_records_not_run(tmp_path):
    config = SweepConfig(maps=("empty-8-8",), scenarios=(None,), agents=(2, 3, 4),
                         policies=("py:sweep_fakes:boom",), seeds=(0,), warmup=False,
                         skip_larger_after_failure=True)
    records = run_sweep(config, tmp_path, workers=0, progress=False)
    assert [r.aborted.split(":")[0] for r in records] == ["error", "not run", "not run"]
    assert records[1].aborted == "not run: failed with 2 agents"


def test_config_files(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('name = "t"\nmaps = ["empty-8-8"]\nscenarios = ["{map}-x"]\nagents = [2]\n'
                    'policies = ["pbs"]\ncell_time_limit = 5.0\n')
    config = load_config(toml)
    assert config.name == "t" and cells(config)[0].scenario == "empty-8-8-x"
    js = tmp_path / "s.json"
    js.write_text(json.dumps({"maps": "empty-8-8", "scenarios": [None], "agents": [2],
                              "policies": ["pbs"], "seeds": [3]}))
    assert cells(load_config(js))[0].seed == 3
    bad = tmp_path / "bad.toml"
    bad.write_text('maps = ["m"]\nscenarios = ["s"]\nagents = [2]\npolicies = ["pbs"]\n'
                   'workers = 3\n')
    with pytest.raises(MapfEnvError, match="unknown \\['workers'\\]"):
        load_config(bad)
    with pytest.raises(MapfEnvError, match="no such file"):
        load_config(tmp_path / "none.toml")
    with pytest.raises(MapfEnvError, match="agent counts"):
        SweepConfig(maps=("m",), scenarios=(None,), agents=(0,), policies=("pbs",))


def test_parquet_when_pyarrow_is_installed(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    run_sweep(SweepConfig(**{**SMALL, "agents": (2,), "policies": ("random",)}), tmp_path,
              workers=0, progress=False)
    table = pq.read_table(tmp_path / "sweep.parquet")
    assert table.num_rows == 2 and "cell" in table.column_names


def test_cli_bench_sweep(tmp_path, capsys):
    from mapf_env.cli import main

    config = tmp_path / "c.toml"
    config.write_text('name = "cli"\nmaps = ["empty-8-8"]\nscenarios = ["generated"]\n'
                      'agents = [2]\npolicies = ["random"]\nseeds = [0]\nmax_cycles = 5\n'
                      'warmup = false\n')
    assert main(["bench", "sweep", str(config), "--out", str(tmp_path / "o"), "--workers", "0",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "sweep cli: 1 cells, 1 new" in out and "failed" in out


def test_thesis_as_a_sweep_records_what_evaluate_recorded(data_dir, tmp_path):
    from mapf_env.evaluation import evaluate
    from mapf_env.evaluation.thesis import run_thesis
    from mapf_env.policies import make_policy

    scens = [str(data_dir / "scen-even" / f"warehouse-10-20-10-2-1-even-{k}.scen")
             for k in (1, 2)]
    ours = run_thesis(scenarios=scens, agent_counts=[10, 5], planners=["pbs", "pp"],
                      time_limit=float("inf"), max_cycles=128, warmup=False, progress=False,
                      out=tmp_path / "t")
    theirs = evaluate("warehouse-10-20-10-2-1", scens, agent_counts=[5, 10],
                      policies=[make_policy(p, time_limit=float("inf")) for p in ("pbs", "pp")],
                      selection="buckets", max_cycles=128, max_planner_failures=1,
                      skip_larger_after_failure=True, progress=False)
    timing = {"wall_time_s", "action_time_s", "planner_time_s", "env_step_time_s", "steps"}
    assert [{k: v for k, v in r.to_dict().items() if k not in timing} for r in ours] == \
           [{k: v for k, v in r.to_dict().items() if k not in timing} for r in theirs]
    assert {p.name for p in (tmp_path / "t").iterdir()} >= {
        "thesis.csv", "thesis.json", "table.txt", "table.md", "sweep.csv"}


def test_prepare_cell_warms_pibt_based_policies_too(monkeypatch):
    """A PIBT-based policy compiles on its first step, so a sweep's first cell of it warms it up
    untimed, as `mapf-env run` does."""
    from mapf_env.evaluation import sweep_cells, warmup

    seen = []
    monkeypatch.setattr(warmup, "warm_up", lambda policies, *a, **kw: seen.append(kw) or True)
    monkeypatch.setattr(sweep_cells, "_WARM", set())
    config = SweepConfig(maps=("empty-8-8",), scenarios=(None,), agents=(2,),
                         policies=("pibt",), seeds=(0,), max_cycles=8, warmup=True)
    sweep_cells.prepare_cell(config, cells(config)[0])
    assert seen == [{"one_step_policies": True}]
