"""Replay export: an episode as an animated GIF or an MP4, with smooth in-between frames.

>>> record, trajectory = record_episode(env, ExpertPolicy("pbs"), seed=0)   # doctest: +SKIP
>>> save_animation(trajectory, "episode.gif", substeps=10)                  # doctest: +SKIP

Frames: between the states of step ``t`` and ``t + 1`` the animation draws ``substeps`` frames,
robot ``i`` at ``p_t + (p_{t+1} - p_t) * j / substeps`` for ``j = 0 .. substeps - 1`` (the thesis
drew 10 sub-steps per step), then the final state once: ``num_steps * substeps + 1`` frames in all.
While a robot moves its heading tick points along the move; a robot that waits keeps the tick of
its last move.

Defaults sized for a file someone will open: the tile size keeps robots at about 6 px or more
(:func:`default_tile_size`), long episodes get fewer sub-steps (:func:`default_substeps`), and a
bar below the map counts the steps (``step t/T``, :func:`add_counter`; ``counter=False`` leaves
it out). Trajectories with checkpoints (``Trajectory.tasks``) draw them in every frame.

GIF (Pillow): one palette for the whole file, no dithering, looping. The palette holds the exact
colours of sample frames (the first state with every heading, the last state; for raw frames up to 16 spread over the
sequence) when they number at most 255, else a median cut of them. Each frame after the first
stores only the pixels that changed (the others are the transparent index, and Pillow crops the
frame to the box of its changes), and a frame identical to the previous one is merged into it
with the summed duration: a file holds fewer frames than were rendered when every robot stood
still for a whole step, or when a tile has fewer pixels than ``substeps`` (sub-steps then round
to the same pixel); the timing is the same. The last frame is held ``hold_last_s`` seconds.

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
from mapf_env.render.sprites import Palette, text_mask
from mapf_env.render.trajectory import Trajectory, as_trajectory

#: Longest side (pixels) the default tile size aims for.
DEFAULT_MAX_SIDE = 960
#: Smallest default tile size (pixels per cell) while the frame stays within twice that side.
MIN_TILE = 8
#: Frames an animation aims to stay within when the sub-steps are left to the default.
MAX_FRAMES = 1000
SUFFIXES = (".gif", ".mp4")
#: GIF palette index of "unchanged since the previous frame" (never a colour of the palette).
TRANSPARENT = 255


class AnimationDependencyError(RuntimeError):
    """The requested format needs a program or package that is not installed."""


def default_tile_size(grid: GridMap, window: Window | None = None,
                      max_side: int = DEFAULT_MAX_SIDE) -> int:
    """The largest tile size (2..32 px) keeping the longer frame side within ``max_side``
    pixels, but at least :data:`MIN_TILE` (robots of about 6 px) while the longer side stays
    within ``2 * max_side``: on a 161-column warehouse 8 px (1288 px wide) rather than 5 px
    with 3-pixel robots. Larger maps get smaller tiles; crop them with ``window=``."""
    longest = max(*((grid.height, grid.width) if window is None else (window[2], window[3])), 1)
    tile = max_side // longest
    if tile < MIN_TILE:
        tile = max(tile, min(MIN_TILE, 2 * max_side // longest))
    return int(max(2, min(32, tile)))


def default_substeps(num_steps: int) -> int:
    """Sub-steps per step when none are given: the thesis's 10 up to 100 steps, then fewer
    (at least 2) so that an episode has at most about :data:`MAX_FRAMES` frames."""
    if num_steps <= MAX_FRAMES // 10:
        return 10
    return int(max(2, MAX_FRAMES // max(1, num_steps)))


def iter_frames(trajectory: Trajectory, *, substeps: int = 10, tile_size: int | None = None,
                window: Window | None = None, paths: bool = False, selected: int | None = None,
                renderer: SceneRenderer | None = None, counter: bool = False
                ) -> Iterator[np.ndarray]:
    """The animation's frames (``(H, W, 3)`` uint8), ``trajectory.frame_count(substeps)`` of them.

    Args:
        trajectory: what to replay; with ``trajectory.tasks`` every frame draws the checkpoints
            of the state it starts from (the goals are then the current ones).
        substeps: frames per step (>= 1); 1 gives one frame per state.
        tile_size: pixels per cell; default :func:`default_tile_size`.
        window: only this block of cells ``(row0, col0, rows, cols)`` (a crop).
        paths: draw each step's planned paths, when the trajectory has plans.
        selected: a robot to highlight (its goal and a ring).
        renderer: reuse a renderer (its tile size wins).
        counter: add the step counter bar (:func:`add_counter`) below each frame.
    """
    substeps = int(substeps)
    if substeps < 1:
        raise RenderError(f"expected substeps >= 1, found {substeps}")
    grid = trajectory.grid
    if renderer is None:
        renderer = SceneRenderer(grid, tile_size or default_tile_size(grid, window))
    positions = trajectory.positions
    heads = heading_history(grid, positions)
    total = trajectory.num_steps

    def draw(t: int, coords, headings, plan_paths=None) -> np.ndarray:
        tasks = trajectory.tasks[t] if trajectory.tasks is not None else None
        frame = renderer.render(coords, trajectory.goals if tasks is None else None,
                                headings=headings, paths=plan_paths, selected=selected,
                                window=window, checkpoints=tasks)
        return add_counter(frame, t, total) if counter else frame

    for t in range(total):
        moving = headings_between(grid, positions[t], positions[t + 1], heads[t])
        plan = trajectory.plans[t] if paths and trajectory.plans is not None else None
        for j in range(substeps):
            fraction = j / substeps
            coords = interpolate(grid, positions[t], positions[t + 1], fraction)
            yield draw(t, coords, moving if j else heads[t], _remaining(plan, coords, fraction))
    yield draw(total, positions[-1], heads[-1])


def counter_scale(width: int) -> int:
    """Font scale of the step counter for a frame ``width`` pixels wide (1..4)."""
    return int(min(4, max(1, width // 200)))


def add_counter(frame: np.ndarray, step: int, total: int) -> np.ndarray:
    """``frame`` with a bar below it reading ``step t/T`` (the state on display: ``t`` steps
    done), in the 3x5 font at :func:`counter_scale`. The bar is ``7 * scale`` pixels high."""
    palette = Palette.default()
    scale = counter_scale(frame.shape[1])
    bar = np.empty((7 * scale, frame.shape[1], 3), np.uint8)
    bar[:] = palette.caption
    mask = text_mask(f"step {int(step)}/{int(total)}", scale)[:, : frame.shape[1] - 2 * scale]
    bar[scale:scale + mask.shape[0], 2 * scale:2 * scale + mask.shape[1]][mask] = palette.caption_ink
    return np.concatenate([frame, bar], axis=0)


def _remaining(plan: np.ndarray | None, coords: np.ndarray, fraction: float) -> list | None:
    """Plan polylines from (about) where the robots are now: drop the part already driven."""
    if plan is None:
        return None
    start = 1 if fraction >= 0.5 and plan.shape[1] > 1 else 0
    return [strip_trailing_waits(plan[i, start:]) for i in range(plan.shape[0])]


def _frames_from(source: Any, substeps: int, tile_size: int | None, window: Window | None,
                 paths: bool, selected: int | None, grid: GridMap | None,
                 goals: np.ndarray | None, counter: bool
                 ) -> tuple[Iterable[np.ndarray], int, bool, list]:
    """(frames, count, interpolated, palette samples) for any accepted source."""
    trajectory = as_trajectory(source, grid=grid, goals=goals)
    if trajectory is not None:
        renderer = SceneRenderer(trajectory.grid,
                                 tile_size or default_tile_size(trajectory.grid, window))
        frames = iter_frames(trajectory, substeps=substeps, window=window, paths=paths,
                             selected=selected, renderer=renderer, counter=counter)
        samples = []
        # every heading's tick (anti-aliased edges differ by direction), first and last state
        for t, h in ((0, 0), (0, 1), (0, 2), (0, 3), (0, 4), (-1, 1)):
            tasks = trajectory.tasks[t] if trajectory.tasks is not None else None
            frame = renderer.render(trajectory.positions[t],
                                    trajectory.goals if tasks is None else None,
                                    selected=selected, window=window, checkpoints=tasks,
                                    headings=np.full(trajectory.num_agents, h))
            samples.append(add_counter(frame, 0, 0) if counter else frame)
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


def save_animation(source: Any, path: str | os.PathLike, *, substeps: int | None = None,
                   fps: float | None = None, tile_size: int | None = None,
                   window: Window | None = None, paths: bool = False, selected: int | None = None,
                   grid: GridMap | None = None, goals: np.ndarray | None = None,
                   hold_last_s: float = 1.0, counter: bool = True) -> int:
    """Write an episode replay to ``path`` (``.gif`` or ``.mp4``); returns the frames rendered.

    Args:
        source: a :class:`~mapf_env.render.trajectory.Trajectory` (or a
            :class:`~mapf_env.render.trajectory.TrajectoryLog` / an object carrying one, see :func:`~mapf_env.render.trajectory.as_trajectory`) — animated with
            ``substeps`` in-between frames per step — or a sequence of ``(H, W, 3)`` uint8 frames
            (e.g. from ``env.render()``), written as they are.
        path: the output file; the suffix picks the format.
        substeps: frames per step for trajectories; default :func:`default_substeps` (the
            thesis's 10 up to 100 steps, then fewer).
        fps: frames per second; default ``2 * substeps`` for trajectories (two steps a second)
            and 2 for raw frames.
        tile_size, window, paths, selected: see :func:`iter_frames` (trajectories only).
        grid, goals: for records that carry ``positions`` but no map.
        hold_last_s: how long the final frame stays (GIF: extra duration; MP4: repeated frames).
        counter: for trajectories, a bar below the map reading ``step t/T``
            (:func:`add_counter`).

    Raises:
        RenderError: unknown suffix, bad source, bad frames (a MapfEnvError, so a
            ValueError).
        AnimationDependencyError: ``.mp4`` without ffmpeg.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if substeps is None:
        trajectory = as_trajectory(source, grid=grid, goals=goals)
        substeps = default_substeps(trajectory.num_steps if trajectory is not None else 0)
    if int(substeps) < 1:
        raise RenderError(f"expected substeps >= 1, found {substeps}")
    if suffix not in SUFFIXES:
        raise RenderError(f"expected an output file ending in {' or '.join(SUFFIXES)}, found "
                         f"{path.name!r}")
    ffmpeg = find_ffmpeg() if suffix == ".mp4" else None  # fail before rendering anything
    frames, count, interpolated, samples = _frames_from(source, substeps, tile_size, window,
                                                        paths, selected, grid, goals, counter)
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
    """Stream frames into Pillow's GIF writer with one shared palette built from ``samples``.

    Each frame after the first stores only what changed: pixels equal to the previous frame's
    become the transparent index :data:`TRANSPARENT` (disposal 1 keeps what is shown), so the
    LZW coder sees long runs of one index; Pillow crops each frame to the box of its changes. A
    frame identical to the previous one is not stored: its duration joins the previous frame's.
    """
    from PIL import Image

    palette = _palette(samples)
    step_ms = max(20, int(round(1000.0 / fps / 10.0)) * 10)  # GIF counts centiseconds
    hold_ms = step_ms + int(round(max(0.0, hold_last_s) * 1000))

    def deltas():
        """(indices to store, duration) per distinct frame, the last one held."""
        shown: np.ndarray | None = None
        pending: list | None = None
        for frame in frames:
            index = np.asarray(Image.fromarray(frame).quantize(palette=palette,
                                                              dither=Image.Dither.NONE))
            if shown is not None and np.array_equal(index, shown):
                assert pending is not None
                pending[1] += step_ms
                continue
            if pending is not None:
                yield pending
            stored = index if shown is None else np.where(index == shown, TRANSPARENT, index)
            pending, shown = [stored, step_ms], index
        if pending is not None:
            pending[1] += hold_ms - step_ms
            yield pending

    def images():
        for stored, duration in deltas():
            image = Image.fromarray(stored.astype(np.uint8), mode="P")
            image.putpalette(palette.getpalette())
            image.info["duration"] = duration
            image.info["transparency"] = TRANSPARENT
            yield image

    stream = images()
    first = next(stream)
    first.save(path, save_all=True, append_images=stream, loop=0, optimize=False, disposal=1,
               transparency=TRANSPARENT)


def _palette(samples: list[np.ndarray]):
    """A P-mode palette image: the samples' exact colours when there are at most 255, else a
    median cut of them (frames are flat colours plus anti-aliased edges). Index 255 stays
    unused: it is the delta frames' transparent index."""
    from PIL import Image

    pixels = np.concatenate([s.reshape(-1, 3) for s in samples], axis=0).astype(np.uint32)
    # one uint32 per colour: a 1-D unique is ~100x faster than np.unique(axis=0) on rows
    packed = np.unique((pixels[:, 0] << 16) | (pixels[:, 1] << 8) | pixels[:, 2])
    colours = np.stack([packed >> 16, (packed >> 8) & 255, packed & 255], axis=1).astype(np.uint8)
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
