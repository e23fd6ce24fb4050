"""The examples run (small arguments) and write what they promise."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from conftest import data_file

from mapf_env.evaluation import read_json

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load_example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_examples__run_expert(tmp_path, capsys):
    data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen")
    load_example("run_expert").main(["--agents", "10", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "expert overhead" in out
    (record,) = read_json(tmp_path / "episodes.json")
    assert record.success and record.policy == "pbs" and record.num_agents == 10
    assert (tmp_path / "runtime_over_steps.png").stat().st_size > 0
    assert (tmp_path / "soc_over_steps.png").stat().st_size > 0


def test_examples__compare_planners(tmp_path, capsys):
    data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen")
    load_example("compare_planners").main(["--agents", "10", "--scenarios", "1",
                                           "--time-limit", "10", "--out", str(tmp_path)])
    assert "max s/step" in capsys.readouterr().out
    records = read_json(tmp_path / "compare.json")
    assert sorted(r.policy for r in records) == ["cbs", "pbs"]
    for name in ("runtime_over_steps.png", "soc_over_steps.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert not (tmp_path / "summary.png").exists()   # one agent count: no summary chart


@pytest.mark.parametrize("name", ["run_expert", "compare_planners", "random_env", "train_ppo",
                                  "imitate_pbs", "compare_learned_vs_experts"])
def test_examples__have_docstring_usage(name):
    if name in ("train_ppo", "imitate_pbs", "compare_learned_vs_experts"):
        pytest.importorskip("torch")   # the rl extra
    module = load_example(name)
    assert "python examples/" in module.__doc__


def test_examples__train_ppo_then_compare_learned_vs_experts(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    data_file("scen-random", "random-32-32-10-random-1.scen")
    model = tmp_path / "ppo.zip"
    load_example("train_ppo").main(["--envs", "1", "--agents", "2", "--steps", "128",
                                    "--out", str(model)])
    assert model.stat().st_size > 0 and f"model saved to {model}" in capsys.readouterr().out
    out = tmp_path / "compare"
    load_example("compare_learned_vs_experts").main([
        "--model", str(model), "--agents", "3", "--scenarios", "random-32-32-10-random-1",
        "--seeds", "0", "--planners", "pbs", "--max-cycles", "64", "--time-limit", "5",
        "--out", str(out)])
    table = (out / "table.md").read_text()
    assert "| learned | 3 |" in table and "| pbs | 3 | 1 | 100% |" in table
    records = read_json(out / "compare.json")
    assert sorted(r.policy for r in records) == ["learned", "pbs"]
    pbs = next(r for r in records if r.policy == "pbs")
    assert pbs.success and pbs.planner_calls == pbs.num_steps   # every_step, the default
    for name in ("runtime_over_steps.png", "summary.png"):
        assert (out / name).stat().st_size > 0


def test_examples__imitate_pbs(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    model, demos = tmp_path / "bc.zip", tmp_path / "demos.npz"
    load_example("imitate_pbs").main(["--agents", "3", "--demo-steps", "300", "--bc-epochs", "1",
                                      "--dagger-rounds", "0", "--test-instances", "2",
                                      "--dataset", str(demos), "--out", str(model)])
    out = capsys.readouterr().out
    assert "demonstrations:" in out and "epoch 0: loss" in out and "learned: success" in out
    assert model.stat().st_size > 0 and demos.stat().st_size > 0
