"""``mapf-env gui`` / ``python -m mapf_env.gui``: start the simulation window."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Mapping, Sequence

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
    from mapf_env.datasets import find_file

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
    """Open the window and run the Qt event loop; returns the exit code (2, with a one-line
    message on stderr, when the GUI cannot start)."""
    from mapf_env.errors import MapfEnvError

    try:
        return _run(build_parser().parse_args(argv))
    except MapfEnvError as exc:
        print(f"mapf-env gui: error: {exc}", file=sys.stderr)
        return 2


def _x11_connects(display: str) -> bool | None:
    """Whether libxcb can open ``display`` (None: libxcb itself is not loadable)."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("xcb")
    if name is None:
        return None
    try:
        xcb = ctypes.CDLL(name)
    except OSError:
        return None
    xcb.xcb_connect.restype = ctypes.c_void_p
    xcb.xcb_connect.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    xcb.xcb_connection_has_error.argtypes = [ctypes.c_void_p]
    xcb.xcb_disconnect.argtypes = [ctypes.c_void_p]
    conn = xcb.xcb_connect(display.encode(), None)
    try:
        return xcb.xcb_connection_has_error(conn) == 0
    finally:
        xcb.xcb_disconnect(conn)


def display_problem(environ: Mapping[str, str] | None = None, platform: str | None = None,
                    find_library: Callable[[str], str | None] | None = None,
                    x11_connects: Callable[[str], bool | None] = _x11_connects) -> str | None:
    """Why Qt would abort at start on this machine, or None.

    Qt does not raise when it cannot open a display or load its platform plugin: it prints a
    few lines and aborts the process (SIGABRT). On Linux two causes are common enough to check
    first: no display at all (``DISPLAY`` and ``WAYLAND_DISPLAY`` unset, as over plain ssh or in
    CI) or an X display that does not answer (tried with libxcb, as Qt would), and Qt 6's X11
    plugin without ``libxcb-cursor0``. A platform chosen with
    ``QT_QPA_PLATFORM`` other than xcb / wayland (``offscreen``, ``vnc``...) needs neither.
    """
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if find_library is None:
        import ctypes.util

        find_library = ctypes.util.find_library
    chosen = environ.get("QT_QPA_PLATFORM", "").split(":")[0].strip().lower()
    if not platform.startswith("linux") or chosen not in ("", "xcb", "wayland"):
        return None
    x11, wayland = bool(environ.get("DISPLAY")), bool(environ.get("WAYLAND_DISPLAY"))
    headless = ("no display (DISPLAY and WAYLAND_DISPLAY are unset): run it on a desktop or "
                "over ssh -X, or headless with QT_QPA_PLATFORM=offscreen")
    if (chosen == "" and not (x11 or wayland)) or (chosen == "xcb" and not x11) or (
            chosen == "wayland" and not wayland):
        return headless
    if chosen == "xcb" or (chosen == "" and not wayland):
        if find_library("xcb-cursor") is None:
            return ("Qt's X11 plugin needs libxcb-cursor0, which is not installed "
                    "(Debian/Ubuntu: sudo apt install libxcb-cursor0)")
        if x11_connects(environ["DISPLAY"]) is False:
            return (f"cannot connect to the X display {environ['DISPLAY']!r}: check DISPLAY (and "
                    "xauth over ssh), or run headless with QT_QPA_PLATFORM=offscreen")
    return None


def _run(args: argparse.Namespace) -> int:
    from mapf_env.errors import MapfEnvError

    try:
        from PySide6.QtWidgets import QApplication
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise MapfEnvError("the GUI needs PySide6: pip install 'mapf_env[gui]'") from exc

    from mapf_env.gui.window import MainWindow

    if QApplication.instance() is None:
        problem = display_problem()
        if problem is not None:
            raise MapfEnvError(f"the GUI cannot start: {problem}")
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("mapf_env")
    window = MainWindow()
    configure(window, args)
    window.show()
    return int(app.exec())


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
