"""Argument types and option groups shared by the ``mapf-env`` commands (:mod:`mapf_env.cli`
and the command modules it registers, such as :mod:`mapf_env.ros2.cli`), so that those modules
need not import the CLI that imports them."""

from __future__ import annotations

import argparse

__all__ = ["add_planning_options", "positive_float"]


def positive_float(text: str) -> float:
    """An argparse type: a positive number of seconds."""
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, found {text!r}") from exc
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, found {text!r}")
    return value


def add_planning_options(parser: argparse.ArgumentParser, time_limit: float) -> None:
    """``--replan``, ``--time-limit`` and ``--switch`` of the expert policy."""
    from mapf_env.policies import REPLAN_MODES

    parser.add_argument("--replan", choices=REPLAN_MODES, default="every_step",
                        help="when experts call the planner (default: every_step, as the thesis)")
    parser.add_argument("--time-limit", type=positive_float, default=time_limit,
                        help=f"seconds per planner call (default: {time_limit:g})")
    parser.add_argument("--switch", choices=("if_better", "always"), default="if_better",
                        help="adopt a fresh plan only if it is cheaper than the rest of the "
                             "current one (default), or always (the thesis's controller "
                             "literally; can livelock suboptimal planners)")
