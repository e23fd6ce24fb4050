"""`mapf-env`: every command runs on a small instance; --help everywhere; clear errors."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest
from conftest import data_file, needs

from mapf_env.cli import POLICY_EXAMPLES, build_parser, main
from mapf_env.evaluation import read_csv, read_json

#: `run`, `demo` and `bench` write charts (matplotlib)
VIZ = needs("matplotlib", "viz")

HELP_COMMANDS = [[], ["demo"], ["run"], ["bench"], ["bench", "thesis"], ["download"], ["gui"],
                 pytest.param(["train"], marks=pytest.mark.skipif(
                     importlib.util.find_spec("torch") is None, reason="needs the rl extra"))]


@pytest.fixture
def no_charts(monkeypatch):
    """`run` without its PNG charts (about 0.6 s of matplotlib a run) for the tests that check
    records, not charts; test_cli__run_expert_episode and the demo test check the charts."""
    import mapf_env.cli

    monkeypatch.setattr(mapf_env.cli, "_write_charts", lambda records, out: [])


@pytest.mark.parametrize("command", HELP_COMMANDS, ids=["top", "demo", "run", "bench",
                                                   "bench thesis", "download", "gui", "train"])
def test_cli__help_everywhere(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*command, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: mapf-env")


@pytest.mark.parametrize("spec", POLICY_EXAMPLES)
def test_cli__run_help_policy_examples_are_policies(spec, capsys):
    """Every spec that `run --help` shows builds a policy and is named in the help text."""
    from mapf_env.policies import make_policy

    assert make_policy(spec) is not None
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert spec in " ".join(capsys.readouterr().out.split())


def test_cli__parser_lists_all_commands():
    text = build_parser().format_help()
    for name in ("demo", "run", "bench", "download", "gui"):
        assert name in text


@VIZ
def test_cli__demo_runs_and_writes_outputs(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "pbs" in text and "cbs" in text and str(out.resolve()) in text
    records = read_json(out / "episodes.json")
    assert [r.policy for r in records] == ["pbs", "cbs"]
    assert all(r.success and r.num_agents == 20 for r in records)
    assert all(r.lower_bound_soc <= r.sum_of_costs for r in records)
    assert read_csv(out / "episodes.csv") == records
    for name in ("runtime_over_steps.png", "soc_over_steps.png", "nodes_over_steps.png"):
        assert (out / name).stat().st_size > 2000
    assert not (out / "summary.png").exists()   # 20 robots only: one point per line is noise
    assert list(out.glob("*.map")) and list(out.glob("*.scen"))


def _scen():
    return str(data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen"))


def _map():
    return str(data_file("maps", "warehouse-10-20-10-2-1.map"))


@VIZ
@pytest.mark.parametrize("policy", ["pbs", "cbs", "pp"])
def test_cli__run_expert_episode(policy, tmp_path, capsys):
    out = tmp_path / policy
    code = main(["run", "--map", _map(), "--scen", _scen(), "--agents", "10", "--buckets", "0",
                 "--policy", policy, "--time-limit", "10", "--out", str(out), "--no-progress"])
    assert code == 0
    (record,) = read_json(out / "episode.json")
    assert record.success and record.num_agents == 10 and record.selection == "buckets 0"
    assert record.planner_calls == record.num_steps
    text = capsys.readouterr().out
    assert policy in text
    assert _table_cell(text, "overhead") == f"{100 * record.overhead_fraction:.1f}%"
    assert (out / "runtime_over_steps.png").exists()


def _table_cell(text: str, column: str) -> str:
    """The cell of ``column`` in the first data row of a printed episode table."""
    lines = [line for line in text.splitlines() if line.strip()]
    header = next(k for k, line in enumerate(lines) if line.startswith("policy"))
    names = lines[header].split()
    names[names.index("lower"):names.index("bound") + 1] = ["lower bound"]
    for label in ("max", "mean", "wall"):
        k = names.index(label)
        names[k:k + 2] = [" ".join(names[k:k + 2])]
    return lines[header + 2].split()[names.index(column)]


@VIZ
def test_cli__run_random_with_replan_option(no_charts, tmp_path, capsys):
    out = tmp_path / "random"
    assert main(["run", "--map", _map(), "--scen", _scen(), "--agents", "5", "--policy", "random",
                 "--seed", "3", "--max-cycles", "12", "--out", str(out), "--no-progress"]) == 0
    (record,) = read_json(out / "episode.json")
    assert record.policy == "random" and record.num_steps == 12 and record.seed == 3
    # no planner calls: there is no planner overhead to report (not "100.0%")
    assert record.planner_calls == 0
    assert _table_cell(capsys.readouterr().out, "overhead") == "-"



@VIZ
def test_cli__run_lifelong_rhcr_warms_up_on_goal_streams(no_charts, tmp_path, monkeypatch):
    """The README's lifelong run: goals keep coming until --max-cycles; the warm-up runs on the
    same generated goal streams (so their kernels compile outside the timed run)."""
    import mapf_env.evaluation.warmup as warmup

    seen, warm = [], warmup.warm_up

    def recording(*args, **kwargs):
        seen.append(kwargs.get("env_options"))
        return warm(*args, **kwargs)

    monkeypatch.setattr(warmup, "warm_up", recording)
    out = tmp_path / "lifelong"
    assert main(["run", "--map", "empty-8-8", "--agents", "4", "--goals", "random",
                 "--task-mode", "lifelong", "--policy", "rhcr", "--max-cycles", "40",
                 "--seed", "0", "--out", str(out), "--no-progress"]) == 0
    (record,) = read_json(out / "episode.json")
    assert record.num_steps == 40 and record.planner_calls > 0 and record.throughput > 0
    assert seen == [{"goals": "random", "num_checkpoints": 1, "task_mode": "lifelong"}]

@VIZ
def test_cli__run_on_deviation(no_charts, tmp_path):
    out = tmp_path / "dev"
    assert main(["run", "--map", _map(), "--scen", _scen(), "--agents", "10", "--policy", "pbs",
                 "--replan", "on_deviation", "--out", str(out), "--no-progress"]) == 0
    (record,) = read_json(out / "episode.json")
    assert record.success and record.planner_calls == 1
    assert record.params["replan"] == "on_deviation"


def test_cli__bad_inputs_give_clear_errors(tmp_path, capsys):
    assert main(["run", "--map", str(tmp_path / "nope.map"), "--agents", "3"]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["run", "--map", _map(), "--scen", _scen(), "--agents", "3",
                 "--policy", "astar-dreams"]) == 2
    assert "expected a policy" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "thesis", "--agents", "ten"])


def test_cli__model_policy_without_rl_module_is_a_clear_error(monkeypatch, tmp_path, capsys):
    model = tmp_path / "model.zip"
    model.write_bytes(b"PK\x05\x06" + b"\x00" * 18)
    args = ["run", "--map", _map(), "--scen", _scen(), "--agents", "3",
            "--policy", str(model), "--out", str(tmp_path / "o"), "--no-progress"]
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "mapf_env.rl", None)   # as in an install without the rl extra
        patch.setitem(sys.modules, "mapf_env.rl.policy", None)
        code = main(args)
    assert code == 2 and "rl extra" in capsys.readouterr().err
    if importlib.util.find_spec("torch") is not None:   # with it, an empty zip is still no model
        assert main(args) != 0


def test_cli__missing_optional_dependency_names_the_extra(monkeypatch, tmp_path, capsys):
    pytest.importorskip("mapf_env.rl.cli")   # the train command exists (its parser needs no torch)
    monkeypatch.setitem(sys.modules, "torch", None)   # as in an install without the rl extra
    code = main(["train", "--algo", "ppo", "--steps", "8", "--out", str(tmp_path / "m.zip"),
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert "'torch'" in err and "pip install 'mapf_env[rl]'" in err
    monkeypatch.setitem(sys.modules, "matplotlib", None)   # without the viz extra: no charts
    code = main(["run", "--map", _map(), "--scen", _scen(), "--agents", "3", "--policy", "random",
                 "--max-cycles", "2", "--out", str(tmp_path / "r"), "--no-progress"])
    assert code == 2 and "pip install 'mapf_env[viz]'" in capsys.readouterr().err


def test_cli__unrelated_import_errors_are_not_hidden(monkeypatch):
    import mapf_env.cli as cli

    def broken(args):
        raise ModuleNotFoundError("No module named 'mapf_env.nowhere'", name="mapf_env.nowhere")

    monkeypatch.setattr(cli, "cmd_demo", broken)
    with pytest.raises(ModuleNotFoundError):
        cli.main(["demo"])


@VIZ
def test_cli__render_gif(tmp_path, capsys):
    out = tmp_path / "gif"
    code = main(["run", "--map", _map(), "--scen", _scen(), "--agents", "5", "--buckets", "0",
                 "--policy", "pbs", "--render", "gif", "--out", str(out), "--no-progress"])
    assert code == 0 and (out / "episode.gif").stat().st_size > 0
    from PIL import Image

    steps = read_json(out / "episode.json")[0].num_steps
    with Image.open(out / "episode.gif") as gif:
        frames = gif.n_frames
    # in-between frames: several per env step, not one frame per step
    assert steps >= 1 and frames > 2 * steps + 1


def test_cli__render_mp4_without_ffmpeg_fails_before_the_episode(monkeypatch, tmp_path, capsys):
    from mapf_env.render import animation

    def no_ffmpeg():
        raise animation.AnimationDependencyError("expected ffmpeg for MP4 export, found none")

    monkeypatch.setattr(animation, "find_ffmpeg", no_ffmpeg)
    out = tmp_path / "mp4"
    code = main(["run", "--map", "empty-8-8", "--agents", "2", "--render", "mp4",
                 "--out", str(out), "--no-progress"])
    assert code == 2 and "--render mp4: expected ffmpeg" in capsys.readouterr().err
    assert not out.exists()   # refused up front, not after running the episode


@VIZ
def test_cli__run_warms_up_planner_policies_only(no_charts, monkeypatch, tmp_path):
    from mapf_env.evaluation import warmup

    calls = []
    monkeypatch.setattr(warmup, "warm_up", lambda *args, **kw: calls.append(args))
    base = ["run", "--map", "empty-8-8", "--agents", "2", "--max-cycles", "20", "--no-progress"]
    assert main([*base, "--policy", "cbs:heuristic=wdg", "--out", str(tmp_path / "a")]) == 0
    assert calls == [(["cbs:heuristic=wdg"], "empty-8-8", None)]
    assert main([*base, "--policy", "pbs", "--no-warmup", "--out", str(tmp_path / "b")]) == 0
    assert main([*base, "--policy", "random", "--out", str(tmp_path / "c")]) == 0
    assert len(calls) == 1


@VIZ
def test_cli__bench_thesis_small(tmp_path, capsys):
    out = tmp_path / "thesis"
    code = main(["bench", "thesis", "--scen", "warehouse-10-20-10-2-1-even-1", "--agents", "10",
                 "--planners", "pbs,cbs", "--time-limit", "10", "--out", str(out),
                 "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "max s/step" in text and "CBS (thesis)" in text
    records = read_csv(out / "thesis.csv")
    assert sorted(r.policy for r in records) == ["cbs", "pbs"]
    assert all(r.success and r.selection == "buckets 0" for r in records)
    assert read_json(out / "thesis.json") == records
    assert (out / "runtime_n10.png").exists() and not (out / "summary.png").exists()  # one size
    assert "| robots |" in (out / "table.md").read_text()


def test_cli__download_reports_unreachable_server(tmp_path, capsys):
    code = main(["download", "warehouse-10-20-10-2-1", "--dest", str(tmp_path),
                 "--base-url", "http://127.0.0.1:9", "--timeout", "2", "--kind", "even"])
    assert code == 1
    assert "error" in capsys.readouterr().err
    assert not any(p.is_file() and p.suffix in (".map", ".scen") for p in tmp_path.rglob("*"))


def test_cli__records_are_valid_json(no_charts, tmp_path):
    out = tmp_path / "r"
    main(["run", "--map", _map(), "--scen", _scen(), "--agents", "3", "--policy", "pbs",
          "--out", str(out), "--no-progress"])
    doc = json.loads((out / "episode.json").read_text())
    assert doc["format"] == "mapf_env.records" and len(doc["episodes"]) == 1


@VIZ
def test_cli__planner_spec_switch_and_first_n_protocol(no_charts, tmp_path):
    out = tmp_path / "spec"
    assert main(["run", "--map", _map(), "--scen", _scen(), "--agents", "5",
                 "--policy", "cbs:heuristic=wdg", "--switch", "always", "--out", str(out),
                 "--no-progress"]) == 0
    (record,) = read_json(out / "episode.json")
    assert record.policy == "cbs:heuristic=wdg" and record.params["switch"] == "always"
    assert record.success and record.lower_bound_soc <= record.sum_of_costs

    bench = tmp_path / "bench"
    assert main(["bench", "thesis", "--scen", "warehouse-10-20-10-2-1-even-1", "--agents", "5",
                 "--planners", "pbs", "--protocol", "first-n", "--no-warmup", "--out", str(bench),
                 "--no-progress"]) == 0
    (record,) = read_json(bench / "thesis.json")
    assert record.selection == "first-n" and record.num_agents == 5 and record.success


def test_cli__train_summary_is_strict_json_without_nan():
    pytest.importorskip("mapf_env.rl.cli")
    from mapf_env.rl.cli import _json_safe

    summary = {"held_out": {"success_rate": 0.0, "mean_soc_solved": float("nan")},
               "dagger": [{"loss": float("inf")}, {"loss": 1.5}], "timesteps": 8}
    text = json.dumps(_json_safe(summary))

    def refuse(name):
        raise ValueError(name)

    decoded = json.loads(text, parse_constant=refuse)  # NaN / Infinity would be refused
    assert decoded == {"held_out": {"success_rate": 0.0, "mean_soc_solved": None},
                       "dagger": [{"loss": None}, {"loss": 1.5}], "timesteps": 8}


def test_cli__bench_thesis_short_scenario_names():
    from mapf_env.cli import _scenario_names

    assert _scenario_names("warehouse-10-20-10-2-1", ["even-1", "random-12", "x.scen"]) == [
        "warehouse-10-20-10-2-1-even-1", "warehouse-10-20-10-2-1-random-12", "x.scen"]
    assert _scenario_names("maps/w.map", ["even-1"]) == ["even-1"]
    assert _scenario_names("w", ["w-even-1", "even-1x"]) == ["w-even-1", "even-1x"]
