"""Replay export: an episode as an animated GIF or an MP4, with smooth in-between frames.

>>> record, trajectory = record_episode(env, ExpertPolicy("pbs"), seed=0)   # doctest: +SKIP
>>> save_animation(trajectory, "episode.gif", substeps=10)                  # doctest: +SKIP

Frames: between the states of step ``t`` and ``t + 1`` the animation draws ``substeps`` frames,
robot ``i`` at ``p_t + (p_{t+1} - p_t) * j / substeps`` for ``j = 0 .. substeps - 1`` (the thesis
drew 10 sub-steps per step), then the final state once: ``num_steps * substeps + 1`` frames in all.
While a robot moves its heading tick points along the move; a robot that waits keeps the tick of
its last move.

GIF (Pillow): one palette for the whole file, no dithering, looping. The palette holds the exact
colours of sample frames (the first and last states; for raw frames up to 16 spread over the
sequence) when they number at most 255, else a median cut of them. Pillow's GIF writer merges
consecutive identical frames into one frame with the summed duration, so a file holds fewer
frames than were rendered when every robot stood still for a whole step, or when a tile has fewer
pixels than ``substeps`` (sub-steps then round to the same pixel); the timing is the same. The
last frame is held ``hold_last_s`` seconds.

MP4: raw RGB frames piped into ``ffmpeg`` (libx264, yuv420p; odd sizes padded by one pixel), taken
from ``imageio-ffmpeg`` when installed, else matplotlib's ``animation.ffmpeg_path`` / ``PATH``.
Without either, :func:`save_animation` raises :class:`AnimationDependencyError` naming the fix.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.paths import strip_trailing_waits
from mapf_env.errors import RenderError
from mapf_env.render.scene import (
    SceneRenderer,
    Window,
    heading_history,
    headings_between,
    interpolate,
)
from mapf_env.render.trajectory import Trajectory, as_trajectory

#: Longest side (pixels) the default tile size aims for.
DEFAULT_MAX_SIDE = 960
SUFFIXES = (".gif", ".mp4")


class AnimationDependencyError(RuntimeError):
    """The requested format needs a program or package that is not installed."""


def default_tile_size(grid: GridMap, window: Window | None = None,
                      max_side: int = DEFAULT_MAX_SIDE) -> int:
    """Largest tile size (2..32 px) keeping the longer frame side within ``max_side`` pixels."""
    rows, cols = (grid.height, grid.width) if window is None else (window[2], window[3])
    return int(max(2, min(32, max_side // max(rows, cols, 1))))


def iter_frames(trajectory: Trajectory, *, substeps: int = 10, tile_size: int | None = None,
                window: Window | None = None, paths: bool = False, selected: int | None = None,
                renderer: SceneRenderer | None = None) -> Iterator[np.ndarray]:
    """The animation's frames (``(H, W, 3)`` uint8), ``trajectory.frame_count(substeps)`` of them.

    Args:
        trajectory: what to replay.
        substeps: frames per step (>= 1); 1 gives one frame per state.
        tile_size: pixels per cell; default :func:`default_tile_size`.
        window: only this block of cells ``(row0, col0, rows, cols)`` (a crop).
        paths: draw each step's planned paths, when the trajectory has plans.
        selected: a robot to highlight (its goal and a ring).
        renderer: reuse a renderer (its tile size wins).
    """
    substeps = int(substeps)
    if substeps < 1:
        raise RenderError(f"expected substeps >= 1, found {substeps}")
    grid = trajectory.grid
    if renderer is None:
        renderer = SceneRenderer(grid, tile_size or default_tile_size(grid, window))
    positions = trajectory.positions
    heads = heading_history(grid, positions)
    for t in range(trajectory.num_steps):
        moving = headings_between(grid, positions[t], positions[t + 1], heads[t])
        plan = trajectory.plans[t] if paths and trajectory.plans is not None else None
        for j in range(substeps):
            fraction = j / substeps
            coords = interpolate(grid, positions[t], positions[t + 1], fraction)
            yield renderer.render(coords, trajectory.goals, headings=moving if j else heads[t],
                                  paths=_remaining(plan, coords, fraction), selected=selected,
                                  window=window)
    yield renderer.render(positions[-1], trajectory.goals, headings=heads[-1], selected=selected,
                          window=window)


def _remaining(plan: np.ndarray | None, coords: np.ndarray, fraction: float) -> list | None:
    """Plan polylines from (about) where the robots are now: drop the part already driven."""
    if plan is None:
        return None
    start = 1 if fraction >= 0.5 and plan.shape[1] > 1 else 0
    return [strip_trailing_waits(plan[i, start:]) for i in range(plan.shape[0])]


def _frames_from(source: Any, substeps: int, tile_size: int | None, window: Window | None,
                 paths: bool, selected: int | None, grid: GridMap | None,
                 goals: np.ndarray | None) -> tuple[Iterable[np.ndarray], int, bool, list]:
    """(frames, count, interpolated, palette samples) for any accepted source."""
    trajectory = as_trajectory(source, grid=grid, goals=goals)
    if trajectory is not None:
        renderer = SceneRenderer(trajectory.grid,
                                 tile_size or default_tile_size(trajectory.grid, window))
        frames = iter_frames(trajectory, substeps=substeps, window=window, paths=paths,
                             selected=selected, renderer=renderer)
        samples = [renderer.render(trajectory.positions[t], trajectory.goals, selected=selected,
                                   window=window, headings=np.full(trajectory.num_agents, h))
                   for t, h in ((0, 0), (-1, 1))]
        return frames, trajectory.frame_count(substeps), True, samples
    if isinstance(source, np.ndarray) and source.ndim == 4:
        source = list(source)
    if isinstance(source, Sequence) and source and all(
            isinstance(f, np.ndarray) and f.ndim == 3 for f in source):
        shape = source[0].shape
        for k, f in enumerate(source):
            if f.shape != shape or f.shape[2] != 3:
                raise RenderError(f"expected frames of one (H, W, 3) shape {shape}, found "
                                 f"{f.shape} at frame {k}")
        stills = [np.ascontiguousarray(f, dtype=np.uint8) for f in source]
        picks = np.unique(np.linspace(0, len(stills) - 1, min(len(stills), 16)).astype(int))
        return stills, len(stills), False, [stills[k] for k in picks]
    steps = getattr(source, "steps", None)
    if steps is not None and not isinstance(source, Sequence):
        raise RenderError(
            "expected positions to animate, found an episode record without them; record the "
            "episode with mapf_env.evaluation.record_episode(env, policy) (or pass a TrajectoryLog's "
            "hooks to run_episode) and pass the trajectory")
    raise RenderError("expected a Trajectory, a TrajectoryLog, or a non-empty sequence of "
                     f"(H, W, 3) uint8 frames, found {type(source).__name__}")


def save_animation(source: Any, path: str | os.PathLike, *, substeps: int = 10,
                   fps: float | None = None, tile_size: int | None = None,
                   window: Window | None = None, paths: bool = False, selected: int | None = None,
                   grid: GridMap | None = None, goals: np.ndarray | None = None,
                   hold_last_s: float = 1.0) -> int:
    """Write an episode replay to ``path`` (``.gif`` or ``.mp4``); returns the frames rendered.

    Args:
        source: a :class:`~mapf_env.render.trajectory.Trajectory` (or a
            :class:`~mapf_env.render.trajectory.TrajectoryLog` / an object carrying one, see :func:`~mapf_env.render.trajectory.as_trajectory`) — animated with
            ``substeps`` in-between frames per step — or a sequence of ``(H, W, 3)`` uint8 frames
            (e.g. from ``env.render()``), written as they are.
        path: the output file; the suffix picks the format.
        substeps: frames per step for trajectories (the thesis: 10).
        fps: frames per second; default ``2 * substeps`` for trajectories (two steps a second)
            and 2 for raw frames.
        tile_size, window, paths, selected: see :func:`iter_frames` (trajectories only).
        grid, goals: for records that carry ``positions`` but no map.
        hold_last_s: how long the final frame stays (GIF: extra duration; MP4: repeated frames).

    Raises:
        RenderError: unknown suffix, bad source, bad frames (a MapfEnvError, so a
            ValueError).
        AnimationDependencyError: ``.mp4`` without ffmpeg.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if int(substeps) < 1:
        raise RenderError(f"expected substeps >= 1, found {substeps}")
    if suffix not in SUFFIXES:
        raise RenderError(f"expected an output file ending in {' or '.join(SUFFIXES)}, found "
                         f"{path.name!r}")
    ffmpeg = find_ffmpeg() if suffix == ".mp4" else None  # fail before rendering anything
    frames, count, interpolated, samples = _frames_from(source, substeps, tile_size, window,
                                                        paths, selected, grid, goals)
    if fps is None:
        fps = 2.0 * substeps if interpolated else 2.0
    if not fps > 0:
        raise RenderError(f"expected fps > 0, found {fps}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        _write_gif(frames, samples, path, fps, hold_last_s)
    else:
        assert ffmpeg is not None
        _write_mp4(frames, path, fps, hold_last_s, ffmpeg)
    return count


# -- GIF ------------------------------------------------------------------------------------------
def _write_gif(frames: Iterable[np.ndarray], samples: list[np.ndarray], path: Path, fps: float,
               hold_last_s: float) -> None:
    """Stream frames into Pillow's GIF writer with one shared palette built from ``samples``."""
    from PIL import Image

    palette = _palette(samples)
    images = (Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in frames)
    step_ms = max(20, int(round(1000.0 / fps / 10.0)) * 10)  # GIF counts centiseconds
    hold_ms = step_ms + int(round(max(0.0, hold_last_s) * 1000))

    def timed():
        # Per-frame durations via ``info``: the last frame is only known once the stream ends.
        previous = None
        for image in images:
            if previous is not None:
                previous.info["duration"] = step_ms
                yield previous
            previous = image
        if previous is not None:
            previous.info["duration"] = hold_ms
            yield previous

    stream = timed()
    first = next(stream)
    first.save(path, save_all=True, append_images=stream, loop=0, optimize=False, disposal=1)


def _palette(samples: list[np.ndarray]):
    """A P-mode palette image: the samples' exact colours when there are at most 255, else a
    median cut of them (frames are flat colours plus anti-aliased edges)."""
    from PIL import Image

    pixels = np.concatenate([s.reshape(-1, 3) for s in samples], axis=0)
    colours = np.unique(pixels, axis=0)
    if colours.shape[0] <= 255:
        table = np.zeros((256, 3), np.uint8)
        table[: colours.shape[0]] = colours
        table[colours.shape[0]:] = colours[0]
        palette = Image.new("P", (1, 1))
        palette.putpalette(table.reshape(-1).tolist())
        return palette
    return Image.fromarray(np.concatenate(samples, axis=0)).quantize(
        colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


# -- MP4 ------------------------------------------------------------------------------------------
def find_ffmpeg() -> str:
    """Path of an ffmpeg executable (imageio-ffmpeg, matplotlib's setting, PATH).

    Raises:
        AnimationDependencyError: none is installed (the message says what to install).
    """
    try:
        import imageio_ffmpeg

        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError):
        pass
    candidates = []
    try:
        import matplotlib

        candidates.append(str(matplotlib.rcParams.get("animation.ffmpeg_path", "ffmpeg")))
    except ImportError:  # pragma: no cover - matplotlib is a viz dependency
        pass
    candidates.append("ffmpeg")
    for name in candidates:
        found = shutil.which(name)
        if found:
            return found
    raise AnimationDependencyError(
        "expected ffmpeg for MP4 export, found none: `pip install imageio-ffmpeg` (or install "
        "ffmpeg on PATH), or save as .gif instead")


def _write_mp4(frames: Iterable[np.ndarray], path: Path, fps: float, hold_last_s: float,
               ffmpeg: str) -> None:
    iterator = iter(frames)
    first = next(iterator)
    height, width = first.shape[0] + first.shape[0] % 2, first.shape[1] + first.shape[1] % 2
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264",
           "-pix_fmt", "yuv420p", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None

    def padded(frame: np.ndarray) -> bytes:
        if frame.shape[:2] != (height, width):
            frame = np.pad(frame, ((0, height - frame.shape[0]), (0, width - frame.shape[1]),
                                   (0, 0)), mode="edge")
        return np.ascontiguousarray(frame, dtype=np.uint8).tobytes()

    last = first
    try:
        proc.stdin.write(padded(first))
        for frame in iterator:
            proc.stdin.write(padded(frame))
            last = frame
        for _ in range(int(round(max(0.0, hold_last_s) * fps))):
            proc.stdin.write(padded(last))
        proc.stdin.close()
    except BrokenPipeError:
        pass
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.wait() != 0:
        raise RuntimeError(f"ffmpeg failed writing {path}: {err.strip() or 'no message'}")


__all__ = ["AnimationDependencyError", "default_tile_size", "find_ffmpeg", "iter_frames",
           "save_animation"]
