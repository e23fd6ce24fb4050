"""Rendering: RGB frames (:func:`draw_frame`), text (:func:`render_ansi`), a pygame window,
animated frames (:class:`SceneRenderer`) and replays (:func:`save_animation`, GIF/MP4).

Rendering reads state and never changes it; :func:`draw_frame` works on a GridMap and cell
arrays, without an env. :func:`mapf_env.evaluation.record_episode` runs an episode through the
evaluator and also returns its :class:`Trajectory`, which :func:`save_animation` animates with
in-between frames (rendering never imports the evaluator).
"""

from mapf_env.render.animation import save_animation
from mapf_env.render.ansi import render_ansi
from mapf_env.render.frame import AGENT_COLORS, agent_color, draw_frame
from mapf_env.render.scene import SceneRenderer
from mapf_env.render.trajectory import Trajectory, TrajectoryLog
from mapf_env.render.window import HumanWindow

__all__ = [
    "AGENT_COLORS",
    "HumanWindow",
    "SceneRenderer",
    "Trajectory",
    "TrajectoryLog",
    "agent_color",
    "draw_frame",
    "render_ansi",
    "save_animation",
]
