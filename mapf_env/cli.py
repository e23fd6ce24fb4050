"""The ``mapf-env`` command.

::

    mapf-env demo                       generated warehouse + scenario, PBS and CBS through the env
    mapf-env run --map M --scen S ...   one episode of one policy; summary, records, charts
    mapf-env bench thesis ...           chapter 5 of the source thesis, reproduced
    mapf-env download NAME...           fetch and verify MovingAI benchmark files
    mapf-env train ...                  train a learned policy (with the rl extra; mapf_env.rl.cli)
    mapf-env gui [--map M --scen S ...] the desktop simulation GUI (with the gui extra; mapf_env.gui)
    mapf-env ros2 planner|sim|controller the thesis's ROS 2 nodes over DDS (ros2 extra; mapf_env.ros2)

Every command has ``--help``. Tables go to stdout, progress bars (tqdm when installed) and
errors to stderr. Exit codes: 0 success, 1 a run finished but failed (e.g. download refused),
2 bad arguments or input files, or an optional dependency that the command needs is missing
(the message names the extra to install).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mapf_env.cli_options import add_planning_options as _add_planning_options
from mapf_env.datasets import add_subparser as add_datasets_subparser
from mapf_env.errors import MapfEnvError
from mapf_env.rl import loading as rl_loading  # torch-free: torch loads when a model does
from mapf_env.rl.cli import add_train_subparser  # torch loads when the command runs

PROG = "mapf-env"

# top-level modules of the optional extras (pyproject.toml), for "install the X extra" messages
OPTIONAL_MODULES = {
    "torch": "rl", "stable_baselines3": "rl", "sb3_contrib": "rl", "tqdm": "rl", "rich": "rl",
    "matplotlib": "viz", "pygame": "viz", "PIL": "viz", "PySide6": "gui",
    "tensorboard": "tensorboard", "cyclonedds": "ros2", "rosbags": "ros2",
}


# ---------------------------------------------------------------------------------------------
# argument helpers
# ---------------------------------------------------------------------------------------------
def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers such as 10,30,50, found {text!r}") from exc
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, found {text!r}")
    return values


def _name_list(text: str) -> list[str]:
    values = [v for v in text.replace(" ", "").split(",") if v]
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, found {text!r}")
    return values


def _write_charts(records: list, out: Path) -> list[Path]:
    from mapf_env.evaluation import plots

    written = plots.write_thesis_charts(records, out)
    charts = list(written.values())
    if any(r.task_mode == "lifelong" or any(c > 1 for c in r.goals_reached) for r in records):
        charts += list(plots.write_lifelong_charts(records, out).values())
    return charts


# ---------------------------------------------------------------------------------------------
# demo
# ---------------------------------------------------------------------------------------------
def _configure_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("mapf_env_demo"),
                   help="folder for records, charts, the map and the scenario "
                        "(default: ./mapf_env_demo)")
    p.add_argument("--agents", type=int, default=20, help="number of robots (default: 20)")
    p.add_argument("--warehouse", default="10-20-10-2-1",
                   help="warehouse layout C-R-L-D-A: shelf columns, shelf rows, shelf length, "
                        "shelf depth, aisle width (default: 10-20-10-2-1)")
    p.add_argument("--kind", choices=("even", "random"), default="even",
                   help="generated scenario kind (default: even)")
    p.add_argument("--seed", type=int, default=0, help="scenario seed (default: 0)")
    p.add_argument("--planners", type=_name_list, default=["pbs", "cbs"],
                   help="comma-separated planners to compare, each optionally with options "
                        "name:key=value:... (default: pbs,cbs)")
    p.add_argument("--max-cycles", type=int, default=256, help="episode limit (default: 256)")
    _add_planning_options(p, time_limit=10.0)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def cmd_demo(args: argparse.Namespace) -> int:
    import mapf_env
    from mapf_env.evaluation import run_episode, save_records
    from mapf_env.evaluation.compile_notice import compiling_notice
    from mapf_env.evaluation.progress import progress_bar
    from mapf_env.evaluation.report import episode_table
    from mapf_env.evaluation.warmup import warm_up
    from mapf_env.maps import write_map, write_scenario
    from mapf_env.maps.generators import warehouse
    from mapf_env.maps.scenarios import generate
    from mapf_env.policies import make_policy

    # a fresh install compiles here (the scenario generator's kernels, then the planners'): say
    # so, and keep saying it
    with compiling_notice():
        grid = warehouse(args.warehouse)
        scen = generate(grid, args.agents, kind=args.kind, seed=args.seed)
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        write_map(grid, out / f"{grid.name}.map")
        write_scenario(scen, out / f"{scen.name}.scen")
        print(f"map {grid.name} ({grid.height}x{grid.width}, {grid.num_free_cells} free cells), "
              f"scenario {scen.name} ({args.agents} robots, {args.kind}, seed {args.seed})",
              flush=True)
        warm_up(args.planners, grid, scen)   # compilation / cache loading stays out of timings
    env = mapf_env.parallel_env(grid, scen, num_agents=args.agents, max_cycles=args.max_cycles)
    records = []
    try:
        for name in args.planners:
            policy = make_policy(name, replan=args.replan, time_limit=args.time_limit,
                                 switch=args.switch)
            with progress_bar(args.max_cycles, f"{policy.name}", enabled=not args.no_progress,
                              leave=False) as bar:
                records.append(run_episode(env, policy, seed=None, scenario=scen.name,
                                           selection="first-n", progress=bar))
    finally:
        env.close()
    print(episode_table(records), flush=True)
    print("writing records and charts ...", flush=True)
    with compiling_notice(cold=False, label="writing charts"):   # matplotlib: seconds
        save_records(records, out, stem="episodes")
        charts = _write_charts(records, out)
        charts += _summary_chart(records, out)
    print(f"records and charts written to {out.resolve()}: "
          + ", ".join(p.name for p in charts))
    return 0


def _summary_chart(records: list, out: Path) -> list[Path]:
    """The over-agent-counts chart, when the records span more than one count."""
    from mapf_env.evaluation import plots

    if not plots.summary_worth_drawing(records):
        return []
    return [plots.plot_summary(records, out / "summary.png")]


# ---------------------------------------------------------------------------------------------
# run
# ---------------------------------------------------------------------------------------------
#: Specs with options that ``run --help`` shows (tests/test_cli.py builds each one).
POLICY_EXAMPLES = ("cbs:heuristic=wdg:reasoning=target+corridor", "pibt:guide=true",
                   "pibt:fill_budget=all", "pibt:lanes=2", "rhcr:window=10:restarts=0",
                   "learned:shield=lacam")


def _configure_run(p: argparse.ArgumentParser) -> None:
    from mapf_env.policies import policy_choices

    p.add_argument("--map", required=True,
                   help="a .map file, a benchmark name in the data folder, or a built-in map name")
    p.add_argument("--scen", default=None,
                   help="a .scen file or benchmark scenario name; without it the env generates "
                        "a scenario (needs --agents)")
    p.add_argument("--agents", type=int, default=None,
                   help="number of robots (after --buckets: the first N of those rows)")
    p.add_argument("--buckets", default=None,
                   help="scenario buckets to use, e.g. 0-9 or 0-2,5 (the thesis's selection)")
    p.add_argument("--tasks", default=None,
                   help="a task file (starts + checkpoint sequences, docs/lifelong.md) instead "
                        "of --scen")
    p.add_argument("--goals", choices=("random", "warehouse"), default=None,
                   help="generated goals (seeded by --seed) instead of the scenario's")
    p.add_argument("--checkpoints", type=int, default=1,
                   help="generated goals per robot at reset, with --goals (default: 1)")
    p.add_argument("--task-mode", choices=("one_shot", "lifelong"), default="one_shot",
                   help="one_shot: done when every checkpoint is visited; lifelong: new goals "
                        "until --max-cycles (default: one_shot)")
    p.add_argument("--policy", default="pbs",
                   help=f"one of {', '.join(policy_choices())}, with options after colons "
                        f"({', '.join(POLICY_EXAMPLES)}; mapf_env.policies.make_policy lists "
                        "them), or a trained model file (*.zip, needs the rl extra) "
                        "(default: pbs)")
    _add_planning_options(p, time_limit=60.0)
    p.add_argument("--seed", type=int, default=None,
                   help="env.reset seed (default: the scenario file's own instance)")
    p.add_argument("--max-cycles", type=int, default=256, help="episode limit (default: 256)")
    p.add_argument("--on-goal", choices=("stay", "remove"), default="stay",
                   help="what robots do at their goals (default: stay)")
    p.add_argument("--out", type=Path, default=Path("mapf_env_run"),
                   help="folder for records and charts (default: ./mapf_env_run)")
    p.add_argument("--render", choices=("gif", "mp4"), default=None,
                   help="also write an animation of the episode (needs the render module)")
    p.add_argument("--no-warmup", action="store_true",
                   help="skip the untimed warm-up of a planner or PIBT-based policy (numba "
                        "compilation or cache loading would then count in the first step's "
                        "runtime)")
    p.add_argument("--rosbag", type=Path, default=None, metavar="FOLDER",
                   help="also write the episode as a rosbag2 (MCAP storage) with the thesis's "
                        "ROS 2 topics into this new folder (needs the ros2 extra)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _animation_writer(kind: str) -> Any:
    # matplotlib and pygame load on use: a missing viz extra is reported by save_animation
    from mapf_env.render import save_animation
    from mapf_env.render.animation import AnimationDependencyError, find_ffmpeg

    if kind == "mp4":   # before the episode, not after it
        try:
            find_ffmpeg()
        except AnimationDependencyError as exc:
            raise MapfEnvError(f"--render mp4: {exc}") from exc
    return save_animation


def cmd_run(args: argparse.Namespace) -> int:
    import mapf_env
    from mapf_env.evaluation import run_episode, save_records
    from mapf_env.evaluation.compile_notice import cache_is_cold, compiling_notice
    from mapf_env.evaluation.progress import progress_bar
    from mapf_env.evaluation.report import episode_table
    from mapf_env.evaluation.warmup import own_one_step_policy, warm_up
    from mapf_env.policies import ExpertPolicy, make_policy

    save_animation = _animation_writer(args.render) if args.render else None
    policy = make_policy(args.policy, replan=args.replan, time_limit=args.time_limit,
                         switch=args.switch, seed=args.seed)
    expert = isinstance(policy, ExpertPolicy)
    if (expert or own_one_step_policy(policy)) and not args.no_warmup:
        # numba compilation / cache loading stays out of the recorded runtimes (as in demo);
        # PIBT, guide paths and the learned shield compile kernels too (a fresh install's
        # pibt:guide=true run was otherwise silent for 10 s at its first step)
        with compiling_notice(cold=cache_is_cold(planners=expert)):
            # generated goal streams as in the run (the env's goal-stream kernels)
            tasks = {} if args.goals is None else {
                "goals": args.goals, "num_checkpoints": args.checkpoints,
                "task_mode": args.task_mode}
            warm_up([args.policy], args.map, args.scen, env_options=tasks,
                    one_step_policies=True)
    env = mapf_env.parallel_env(args.map, args.scen, num_agents=args.agents, buckets=args.buckets,
                                max_cycles=args.max_cycles, on_goal=args.on_goal,
                                # a learned policy sees windows of the radius it was trained on
                                obs_radius=getattr(policy, "obs_radius", 5),
                                tasks=args.tasks, goals=args.goals,
                                num_checkpoints=args.checkpoints, task_mode=args.task_mode)
    hooks: dict[str, Any] = {}
    trajectory_log = None
    if args.render:
        # positions per step (and the expert's plans), animated with in-between frames
        from mapf_env.render import TrajectoryLog

        trajectory_log = TrajectoryLog(policy)
        hooks = {"on_reset": trajectory_log.on_reset, "on_step": trajectory_log.on_step}
    scenario = (Path(args.scen).stem if args.scen else Path(args.tasks).stem if args.tasks
                else "generated")
    selection = f"buckets {args.buckets}" if args.buckets else "first-n"
    bag = None
    if args.rosbag is not None:   # mapf_env.ros2.bag: hooks and a wrapped policy
        from mapf_env.ros2.bag import recording

        policy, hooks, bag = recording(args.rosbag, policy, hooks, labels={
            "policy": policy.name, "map": args.map, "scenario": scenario, "selection": selection})
    try:
        with progress_bar(args.max_cycles, policy.name, enabled=not args.no_progress,
                          leave=False) as bar:
            record = run_episode(env, policy, seed=args.seed, scenario=scenario,
                                 selection=selection, progress=bar, **hooks)
    finally:
        env.close()
        if bag is not None:
            bag.close()
    print(episode_table([record]))
    out: Path = args.out
    save_records([record], out, stem="episode")
    charts = _write_charts([record], out)
    if save_animation is not None:
        animation = out / f"episode.{args.render}"
        # a long episode takes a while to encode (about 25 ms a frame): say so first
        print(f"writing {animation.name} ({record.num_steps} steps)...", flush=True)
        save_animation(trajectory_log, animation)
        charts.append(animation)
    print(f"records and charts written to {out.resolve()}: " + ", ".join(p.name for p in charts))
    return 0


# ---------------------------------------------------------------------------------------------
# bench thesis
# ---------------------------------------------------------------------------------------------
def _configure_bench_thesis(p: argparse.ArgumentParser) -> None:
    from mapf_env.evaluation.thesis import (
        THESIS_AGENT_COUNTS,
        THESIS_MAP,
        THESIS_PLANNERS,
        THESIS_SCENARIOS,
    )

    p.add_argument("--map", default=THESIS_MAP, help=f"map (default: {THESIS_MAP})")
    p.add_argument("--scen", type=_name_list, default=list(THESIS_SCENARIOS),
                   help="comma-separated scenario files or names; a short name such as even-1 "
                        "or random-3 is taken as MAP-even-1 (default: "
                        "warehouse-10-20-10-2-1-even-1..5)")
    p.add_argument("--protocol", choices=("buckets", "first-n"), default="buckets",
                   help="robot selection: the thesis's buckets (default) or the first N rows")
    p.add_argument("--agents", type=_int_list, default=list(THESIS_AGENT_COUNTS),
                   help="comma-separated robot counts (default: "
                        + ",".join(map(str, THESIS_AGENT_COUNTS)) + ")")
    p.add_argument("--planners", type=_name_list, default=list(THESIS_PLANNERS),
                   help="comma-separated planners, each optionally with options, e.g. "
                        "pbs,cbs:heuristic=wdg:reasoning=all (default: pbs,cbs)")
    _add_planning_options(p, time_limit=60.0)
    p.add_argument("--max-cycles", type=int, default=512, help="episode limit (default: 512)")
    p.add_argument("--keep-going", action="store_true",
                   help="run larger robot counts after a planner failed on a scenario, and do "
                        "not stop an episode at its first failed planner call")
    p.add_argument("--no-warmup", action="store_true",
                   help="skip the untimed warm-up run (numba compilation)")
    p.add_argument("--out", type=Path, default=Path("mapf_env_thesis"),
                   help="folder for records, tables and charts (default: ./mapf_env_thesis)")
    p.add_argument("--workers", type=int, default=0,
                   help="worker processes for the runs (default 0: this process; a sweep, "
                        "see `bench sweep`)")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS|local",
                   help="run the runs on Ray (see `bench sweep --help`)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in --out (its sweep.csv)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _scenario_names(map_name: str, names: list[str]) -> list[str]:
    """``even-1`` -> ``MAP-even-1`` (MovingAI's scenario names); files and full names unchanged."""
    short = re.compile(r"(even|random)-\d+")
    plain_map = "/" not in map_name and not map_name.endswith(".map")
    return [f"{map_name}-{n}" if plain_map and short.fullmatch(n) else n for n in names]


def cmd_bench_thesis(args: argparse.Namespace) -> int:
    from mapf_env.evaluation.thesis import comparison_table, run_thesis, thesis_table

    start = time.perf_counter()
    args.scen = _scenario_names(args.map, args.scen)
    records = run_thesis(map=args.map, scenarios=args.scen, agent_counts=args.agents,
                         planners=args.planners, protocol=args.protocol,
                         time_limit=args.time_limit, replan=args.replan, switch=args.switch,
                         max_cycles=args.max_cycles,
                         max_planner_failures=None if args.keep_going else 1,
                         skip_larger_after_failure=not args.keep_going,
                         warmup=not args.no_warmup, progress=not args.no_progress,
                         step_progress=not args.no_progress, out=args.out,
                         workers=args.workers, ray=args.ray, resume=args.resume)
    print(f"thesis experiment: {args.map}, {len(args.scen)} scenario(s), protocol "
          f"{args.protocol}, replan {args.replan}, switch {args.switch}, "
          f"{args.time_limit:g} s per call "
          f"({time.perf_counter() - start:.0f} s)")
    print(thesis_table(records, num_scenarios=len(args.scen)))
    print()
    print(comparison_table(records, num_scenarios=len(args.scen), markdown=False))
    print(f"records, tables and charts written to {args.out.resolve()}")
    return 0


# ---------------------------------------------------------------------------------------------
# parser and entry point
# ---------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Multi-agent path finding for warehouse robots: a PettingZoo env "
                               "with CBS and PBS experts, an evaluator and the thesis benchmark.")
    from mapf_env import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    demo = sub.add_parser("demo", help="PBS and CBS on a generated warehouse (embedded default)",
                          description="Generate a warehouse map and a scenario, run PBS and CBS "
                                      "experts through the env, print a table and write records "
                                      "and charts.")
    _configure_demo(demo)
    demo.set_defaults(func=cmd_demo)

    run = sub.add_parser("run", help="one episode of one policy on a map and scenario",
                         description="Run one episode of a policy through the env; print the "
                                     "summary and write records and charts.")
    _configure_run(run)
    run.set_defaults(func=cmd_run)

    bench = sub.add_parser("bench", help="benchmarks", description="Benchmarks.")
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCHMARK", required=True)
    thesis = bench_sub.add_parser(
        "thesis", help="reproduce chapter 5 of the source thesis",
        description="CBS and PBS through the env with a fresh plan every step on "
                    "warehouse-10-20-10-2-1 even-1..5 at 10..100 robots; prints the thesis's "
                    "table next to ours and writes the charts.")
    _configure_bench_thesis(thesis)
    thesis.set_defaults(func=cmd_bench_thesis)
    from mapf_env.evaluation.sweep_cli import add_subparser as add_sweep_subparser

    add_sweep_subparser(bench_sub)

    add_datasets_subparser(sub)
    add_train_subparser(sub)
    from mapf_env.gui.app import add_subparser as add_gui_subparser  # PySide6 loads on use

    add_gui_subparser(sub)
    from mapf_env.ros2.cli import add_subparser as add_ros2_subparser  # cyclonedds loads on use

    add_ros2_subparser(sub)
    return parser


def _missing_dependency(exc: ImportError) -> str | None:
    """A message for an optional dependency that is not installed, else None (a real bug)."""
    root = (getattr(exc, "name", None) or "").partition(".")[0]
    if root in OPTIONAL_MODULES:
        extra = OPTIONAL_MODULES[root]
        return (f"this command needs {root!r}, which is not installed; it comes with the "
                f"{extra} extra: pip install 'mapf_env[{extra}]'")
    if "pip install" in str(exc):   # our own modules say what to install (e.g. the plots)
        return str(exc)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mapf-env``; returns the exit code."""
    rl_loading.register()  # --policy model.zip
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MapfEnvError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        message = _missing_dependency(exc)
        if message is None:
            raise
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover - interactive
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
