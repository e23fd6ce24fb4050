"""``mapf-env gui`` / ``python -m mapf_env.gui``: start the simulation window."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

DESCRIPTION = ("Open the simulation window: load a MovingAI map and scenario, pick buckets, a "
               "planner or a trained model, and watch the robots move; step back and forth, "
               "select robots, follow the runtime and sum-of-costs charts.")


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``mapf-env gui`` (all optional: the window's fields can set them too)."""
    parser.add_argument("--map", help="a .map file (or benchmark name) to open at start")
    parser.add_argument("--scen", help="a .scen file (or benchmark name) to open at start")
    parser.add_argument("--buckets", default=None, help="bucket selection, e.g. 0-9")
    parser.add_argument("--agents", type=int, default=None, help="Max. Number Agents (0 = all)")
    parser.add_argument("--policy", default=None, help="pbs, cbs, pp, random, or a model file")
    parser.add_argument("--replan", default=None, choices=("every_step", "on_deviation", "once"))
    parser.add_argument("--time-limit", type=float, default=None, help="seconds per planner call")
    parser.add_argument("--goals", choices=("random", "warehouse"), default=None,
                        help="generated checkpoints instead of the scenario's goals")
    parser.add_argument("--checkpoints", type=int, default=1,
                        help="generated checkpoints per robot at reset, with --goals (default: 1)")
    parser.add_argument("--task-mode", choices=("one_shot", "lifelong"), default="one_shot",
                        help="lifelong: new goals until Max. steps, with --goals")
    return parser


def build_parser() -> argparse.ArgumentParser:
    return add_arguments(argparse.ArgumentParser(prog="mapf-env gui", description=DESCRIPTION))


def add_subparser(subparsers) -> argparse.ArgumentParser:
    """Register ``gui`` on the ``mapf-env`` command's subparsers (as the datasets module does)."""
    parser = subparsers.add_parser("gui", help="the desktop simulation GUI (PySide6)",
                                   description=DESCRIPTION)
    add_arguments(parser)
    parser.set_defaults(func=run_from_args)
    return parser


def run_from_args(args: argparse.Namespace) -> int:
    """``mapf-env gui`` with parsed arguments."""
    return _run(args)


def _resolve(spec: str, suffix: str) -> str:
    """A path for a file name or a benchmark name (the data folder), as the loaders resolve it."""
    from pathlib import Path

    if Path(spec).is_file():
        return spec
    try:
        from mapf_env.datasets import find_file
    except ImportError:  # pragma: no cover
        return spec
    found = find_file(spec if spec.endswith(suffix) else spec + suffix)
    return str(found) if found is not None else spec


def configure(window, args: argparse.Namespace) -> None:
    """Apply command-line choices through the window's own methods (as the buttons would)."""
    if args.map:
        window.open_map(_resolve(args.map, ".map"))
    if args.scen:
        window.open_scenario(_resolve(args.scen, ".scen"))
    if args.buckets is not None:
        window.set_buckets(args.buckets)
    if args.agents is not None:
        window.set_max_agents(args.agents)
    if args.policy is not None:
        window.set_policy(args.policy)
    if args.replan is not None:
        window.set_replan(args.replan)
    if args.time_limit is not None:
        window.set_time_limit(args.time_limit)
    if args.goals is not None or args.task_mode != "one_shot" or args.checkpoints != 1:
        window.set_task_options(args.task_mode, args.goals, args.checkpoints)


def main(argv: Sequence[str] | None = None) -> int:
    """Open the window and run the Qt event loop; returns the exit code."""
    return _run(build_parser().parse_args(argv))


def _run(args: argparse.Namespace) -> int:
    try:
        from PySide6.QtWidgets import QApplication
    except ImportError as exc:  # pragma: no cover - depends on the install
        from mapf_env.errors import MapfEnvError

        raise MapfEnvError("the GUI needs PySide6: pip install 'mapf_env[gui]'") from exc

    from mapf_env.gui.window import MainWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("mapf_env")
    window = MainWindow()
    configure(window, args)
    window.show()
    return int(app.exec())


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
