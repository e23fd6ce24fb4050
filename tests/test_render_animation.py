"""The animated frame builder (render/scene.py), trajectories and GIF/MP4 export."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import numpy as np
import pytest

from mapf_env.core.grid import GridMap
from mapf_env.errors import MapfEnvError, RenderError
from mapf_env.render import frame as basic
from mapf_env.render import scene
from mapf_env.render.animation import (
    MIN_TILE,
    AnimationDependencyError,
    default_substeps,
    default_tile_size,
    iter_frames,
    save_animation,
)
from mapf_env.render.scene import SceneRenderer, heading_history, headings_between, interpolate
from mapf_env.render.trajectory import Trajectory, TrajectoryLog, as_trajectory
from mapf_env.types import Action

Image = pytest.importorskip("PIL.Image")

MAP = """
.....
.@@..
.....
"""
TS = 20


@pytest.fixture
def grid() -> GridMap:
    return GridMap.from_ascii(MAP, "tiny")


def centre(row: float, col: float, ts: int = TS) -> tuple[int, int]:
    return int(row * ts + ts // 2), int(col * ts + ts // 2)


def test_frame_shape_dtype_and_fresh_array(grid):
    renderer = SceneRenderer(grid, TS)
    frame = renderer.render(np.array([0]), np.array([4]))
    assert frame.shape == (3 * TS, 5 * TS, 3)
    assert frame.dtype == np.uint8
    frame[:] = 0  # a fresh array: the cached background must not change
    again = renderer.render(np.array([0]), np.array([4]))
    assert tuple(again[centre(2, 2)]) == basic.FREE_COLOR


def test_colours_at_obstacle_free_robot_goal_and_tick(grid):
    renderer = SceneRenderer(grid, TS)
    robot, goal = grid.cell_id(2, 0), grid.cell_id(0, 4)
    frame = renderer.render(np.array([robot]), np.array([goal]), headings=[Action.RIGHT])
    assert tuple(frame[centre(1, 1)]) == basic.BLOCKED_COLOR
    assert tuple(frame[centre(2, 3)]) == basic.FREE_COLOR
    # Robot 0's colour just left of the centre (the tick runs to the right of the centre).
    y, x = centre(2, 0)
    assert tuple(frame[y, x - 4]) == basic.AGENT_COLORS[0]
    assert tuple(frame[y, int(2 * TS * 0 + TS * 0.85)]) == basic.HEADING_COLOR
    # Goal: an empty red square (border one pixel inside the cell, free inside).
    assert tuple(frame[0 * TS + 1, 4 * TS + TS // 2]) == basic.GOAL_COLOR
    assert tuple(frame[centre(0, 4)]) == basic.FREE_COLOR


def test_same_colours_as_basic_frame_builder(grid):
    """Integer states: the animated view and draw_frame agree on every marked pixel tested."""
    positions = np.array([grid.cell_id(0, 0), grid.cell_id(2, 3)])
    goals = np.array([grid.cell_id(2, 4), grid.cell_id(0, 3)])
    ours = SceneRenderer(grid, TS).render(positions, goals)
    theirs = basic.draw_frame(grid, positions, goals, tile_size=TS)
    for k, cell in enumerate(positions):
        y, x = centre(*grid.coord(int(cell)))
        x -= 5  # left of the robot number
        assert tuple(ours[y, x]) == tuple(theirs[y, x]) == basic.agent_color(k)
    y, x = centre(1, 2)
    assert tuple(ours[y, x]) == tuple(theirs[y, x]) == basic.BLOCKED_COLOR
    r, c = grid.coord(int(goals[0]))
    assert tuple(ours[r * TS + 1, c * TS + TS // 2]) == tuple(theirs[r * TS + 1, c * TS + TS // 2])


def test_selected_goal_is_highlighted_and_ringed(grid):
    renderer = SceneRenderer(grid, TS)
    positions = np.array([grid.cell_id(0, 0), grid.cell_id(2, 0)])
    goals = np.array([grid.cell_id(0, 4), grid.cell_id(2, 4)])
    frame = renderer.render(positions, goals, selected=1)
    assert tuple(frame[2 * TS + 1, 4 * TS + TS // 2]) == basic.SELECTED_COLOR   # robot 1's goal
    assert tuple(frame[0 * TS + 1, 4 * TS + TS // 2]) == basic.GOAL_COLOR       # robot 0's goal
    inside = frame[centre(2, 4)].astype(int)
    assert tuple(inside) != basic.FREE_COLOR  # filled, not empty
    ring_y, ring_x = 2 * TS + TS // 2, 0 * TS + 1  # left edge of robot 1's tile: the ring
    assert tuple(frame[ring_y, ring_x]) == basic.SELECTED_COLOR
    assert tuple(frame[0 * TS + TS // 2, 0 * TS + 1]) != basic.SELECTED_COLOR


def test_fractional_position_draws_between_cells(grid):
    renderer = SceneRenderer(grid, TS)
    frame = renderer.render(np.array([[0.0, 0.5]]), None, numbers=False)
    assert tuple(frame[TS // 2, TS]) == basic.AGENT_COLORS[0]          # between (0,0) and (0,1)
    assert tuple(frame[TS // 2, TS // 2 - 9]) == basic.FREE_COLOR       # cell (0,0)'s left part


def test_path_polyline_in_robot_colour(grid):
    renderer = SceneRenderer(grid, TS)
    path = grid.cell_ids(np.array([[2, 0], [2, 1], [2, 2], [2, 3]]))
    frame = renderer.render(np.array([path[0]]), None, paths=[path])
    free = np.array(basic.FREE_COLOR, float)
    colour = np.array(basic.AGENT_COLORS[0], float)
    expected = np.clip(free * 0.25 + colour * 0.75 + 0.5, 0, 255).astype(np.uint8)
    y = 2 * TS + TS // 2
    for x in (int(1.5 * TS), int(2.5 * TS)):  # the segment (2,1)-(2,2) and (2,2)-(2,3)
        assert np.array_equal(frame[y, x], expected)
    assert tuple(frame[int(1.2 * TS), int(1.5 * TS)]) == basic.BLOCKED_COLOR  # not drawn off-path


def test_robot_numbers_only_on_large_tiles(grid):
    def ink_pixels(ts: int) -> int:
        renderer = SceneRenderer(grid, ts)
        frame = renderer.render(np.array([grid.cell_id(0, 0)]), None)
        tile = frame[:ts, :ts].reshape(-1, 3)
        return int(np.all(tile == 255, axis=1).sum())  # robot 0 is dark blue: white digits

    assert ink_pixels(12) == 0
    assert ink_pixels(scene.NUMBERS_MIN_TILE) == int(scene.text_mask("0").sum())


def test_window_equals_crop_of_full_frame(grid):
    renderer = SceneRenderer(grid, TS)
    positions = np.array([[0.0, 1.3], [2.0, 4.0]])
    goals = np.array([grid.cell_id(2, 0), grid.cell_id(0, 4)])
    full = renderer.render(positions, goals, headings=[4, 1], selected=0)
    part = renderer.render(positions, goals, headings=[4, 1], selected=0, window=(1, 1, 2, 3))
    assert np.array_equal(part, full[TS:3 * TS, TS:4 * TS])


def test_cell_at_maps_pixels_to_cells(grid):
    renderer = SceneRenderer(grid, TS)
    assert renderer.cell_at(TS * 2 + 3, TS * 1 + 19) == (1, 2)
    assert renderer.cell_at(TS * 2 + 3, TS * 1 + 19, window=(1, 1, 2, 3)) == (2, 3)
    assert renderer.cell_at(-1, 0) is None
    assert renderer.cell_at(5 * TS, 0) is None


def test_text_mask_digits():
    mask = scene.text_mask("10", 2)
    assert mask.shape == (10, 14)
    assert mask[:, 6:8].sum() == 0  # the gap between the glyphs
    with pytest.raises(RenderError, match="digits"):
        scene.text_mask("a")


def test_headings_and_interpolation_golden(grid):
    w = grid.width
    before = np.array([0, 7, 12, 3])
    after = np.array([1, 2, 12, 3 + w])  # right, up, stays, down
    heads = headings_between(grid, before, after, previous=np.array([0, 0, Action.LEFT, 0]))
    assert heads.tolist() == [Action.RIGHT, Action.UP, Action.LEFT, Action.DOWN]
    history = np.array([[0, 10], [1, 10], [1, 5]])
    assert heading_history(grid, history).tolist() == [[0, 0], [4, 0], [4, 1]]
    mid = interpolate(grid, np.array([0, 10]), np.array([1, 5]), 0.3)
    assert np.allclose(mid, [[0.0, 0.3], [1.7, 0.0]])


# -- trajectories and export ------------------------------------------------------------------
def line_trajectory(grid: GridMap) -> Trajectory:
    """Two robots crossing the map in opposite rows, one cell per step (4 steps)."""
    cells = [grid.cell_ids(np.array([[0, c], [2, 4 - c]])) for c in range(5)]
    return Trajectory(grid, np.array(cells), cells[-1])


def test_trajectory_validation(grid):
    with pytest.raises(RenderError, match="one goal per robot"):
        Trajectory(grid, np.zeros((2, 3), np.int32), np.zeros(2, np.int32))
    with pytest.raises(RenderError, match="cells in"):
        Trajectory(grid, np.full((2, 1), 99), np.zeros(1))
    traj = line_trajectory(grid)
    assert traj.num_steps == 4 and traj.num_agents == 2 and traj.frame_count(10) == 41


def test_iter_frames_interpolates_and_ends_on_final_state(grid):
    traj = line_trajectory(grid)
    ts = 12  # below NUMBERS_MIN_TILE: no digits over the robots' centres
    frames = list(iter_frames(traj, substeps=4, tile_size=ts))
    assert len(frames) == traj.frame_count(4) == 17
    # Frame 2 of step 0: robot 0 half-way between (0,0) and (0,1).
    assert tuple(frames[2][ts // 2, ts]) == basic.AGENT_COLORS[0]
    renderer = SceneRenderer(grid, ts)
    final = renderer.render(traj.positions[-1], traj.goals, headings=[4, 3])
    assert np.array_equal(frames[-1], final)


def gif_frames(path: Path) -> tuple[int, list[int]]:
    with Image.open(path) as im:
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(int(im.info["duration"]))
        return im.n_frames, durations


def test_gif_has_substeps_times_steps_plus_one_frames(grid, tmp_path):
    traj = line_trajectory(grid)
    out = tmp_path / "line.gif"
    # 20 px per cell, 10 sub-steps: every sub-step moves the robots by 2 px, no frame repeats.
    count = save_animation(traj, out, substeps=10, fps=20, tile_size=20, hold_last_s=0.5)
    assert count == 4 * 10 + 1
    n_frames, durations = gif_frames(out)
    assert n_frames == count
    assert durations[:-1] == [50] * (count - 1) and durations[-1] == 550


def test_gif_first_frame_shows_the_start_state(grid, tmp_path):
    traj = line_trajectory(grid)
    out = tmp_path / "first.gif"
    save_animation(traj, out, substeps=2, tile_size=12)
    with Image.open(out) as im:
        first = np.asarray(im.convert("RGB"))
    assert tuple(first[centre(0, 0, 12)]) == basic.AGENT_COLORS[0]
    assert tuple(first[centre(2, 4, 12)]) == basic.AGENT_COLORS[1]
    assert tuple(first[centre(1, 1, 12)]) == basic.BLOCKED_COLOR


def test_gif_merges_a_standstill_step_but_keeps_the_timing(grid, tmp_path):
    cells = [grid.cell_ids(np.array([[0, c]])) for c in (0, 1, 1, 2)]  # step 1: a wait
    traj = Trajectory(grid, np.array(cells), cells[-1])
    out = tmp_path / "wait.gif"
    count = save_animation(traj, out, substeps=5, fps=10, tile_size=10, hold_last_s=0.0,
                           counter=False)  # the counter would tell step 1 from step 2
    assert count == 16
    n_frames, durations = gif_frames(out)
    assert n_frames == count - 5  # the standstill's 5 identical frames join frame 5
    assert sum(durations) == count * 100


def test_raw_frames_are_written_as_given(tmp_path):
    frames = [np.full((6, 8, 3), v, np.uint8) for v in (0, 80, 160, 240)]
    out = tmp_path / "raw.gif"
    assert save_animation(frames, out) == 4
    n_frames, durations = gif_frames(out)
    assert n_frames == 4 and durations[0] == 500  # default 2 fps for raw frames
    with pytest.raises(RenderError, match="one \\(H, W, 3\\) shape"):
        save_animation(frames + [np.zeros((5, 8, 3), np.uint8)], tmp_path / "bad.gif")


def test_bad_sources_and_suffixes(grid, tmp_path):
    class Record:  # an EpisodeRecord carries statistics, not positions
        steps = [1, 2]

    with pytest.raises(RenderError, match="record_episode"):
        save_animation(Record(), tmp_path / "r.gif")
    with pytest.raises(RenderError, match=".gif or .mp4"):
        save_animation(line_trajectory(grid), tmp_path / "x.avi")
    with pytest.raises(RenderError, match="substeps"):
        save_animation(line_trajectory(grid), tmp_path / "x.gif", substeps=0)
    # typed like every other input error of the package (and still a ValueError)
    assert issubclass(RenderError, MapfEnvError) and issubclass(RenderError, ValueError)


def test_objects_with_positions_become_trajectories(grid):
    class Carrier:
        positions = np.array([[0, 1], [1, 2]])

    traj = as_trajectory(Carrier(), grid=grid, goals=np.array([1, 2]))
    assert traj is not None and traj.num_steps == 1
    with pytest.raises(RenderError, match="grid= and goals="):
        as_trajectory(Carrier())


def test_mp4_without_ffmpeg_names_the_fix(grid, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    monkeypatch.setenv("PATH", str(tmp_path))
    import matplotlib

    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", "ffmpeg")
    with pytest.raises(AnimationDependencyError, match="imageio-ffmpeg"):
        save_animation(line_trajectory(grid), tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()


@pytest.mark.skipif(os.name != "posix", reason="uses a shell script as a stand-in ffmpeg")
def test_mp4_pipes_even_sized_raw_frames_to_ffmpeg(grid, tmp_path, monkeypatch):
    """A stand-in ffmpeg records its arguments and the bytes it receives."""
    fake = tmp_path / "ffmpeg"
    fake.write_text("#!/bin/sh\necho \"$@\" > \"$0.args\"\n/bin/cat > \"$0.bytes\"\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    monkeypatch.setenv("PATH", str(tmp_path))
    traj = line_trajectory(grid)
    count = save_animation(traj, tmp_path / "x.mp4", substeps=3, fps=12, tile_size=5,
                           hold_last_s=0.5, counter=False)
    height, width = 3 * 5 + 1, 5 * 5 + 1  # padded to even sizes
    received = (tmp_path / "ffmpeg.bytes").stat().st_size
    assert received == (count + 6) * height * width * 3  # + 0.5 s hold at 12 fps
    args = (tmp_path / "ffmpeg.args").read_text().split()
    assert f"{width}x{height}" in args and "libx264" in args


def test_default_tile_size_fits_the_longest_side(grid):
    assert default_tile_size(grid) == 32
    big = GridMap.from_passable(np.ones((63, 161), bool))
    assert default_tile_size(big) == MIN_TILE == 8   # not 960 // 161 = 5: 3-pixel robots
    huge = GridMap.from_passable(np.ones((40, 500), bool))
    assert default_tile_size(huge) == 1920 // 500     # within twice the side: smaller tiles


def test_default_substeps_bound_the_frames():
    assert default_substeps(50) == default_substeps(100) == 10   # the thesis's 10
    assert default_substeps(194) == 5 and default_substeps(10_000) == 2


def composited(path: Path) -> list[np.ndarray]:
    """Every frame of a GIF as a viewer shows it (delta frames laid over the previous ones)."""
    out = []
    with Image.open(path) as im:
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")))
    return out


def test_gif_delta_frames_show_exactly_the_rendered_frames(grid, tmp_path):
    traj = line_trajectory(grid)
    out = tmp_path / "delta.gif"
    save_animation(traj, out, substeps=3, fps=10, tile_size=12)
    with Image.open(out) as im:   # frame 0 is a plain palette image: the file's palette
        palette = Image.new("P", (1, 1))
        palette.putpalette(im.getpalette())

    def quantized(frame):
        return np.asarray(Image.fromarray(frame).quantize(palette=palette, dither=0).convert("RGB"))

    rendered = list(iter_frames(traj, substeps=3, tile_size=12, counter=True))
    shown = composited(out)
    assert len(shown) == len(rendered)   # every frame differs from the one before
    for k, (a, b) in enumerate(zip(shown, rendered, strict=True)):
        assert np.array_equal(a, quantized(b)), f"frame {k} differs"
    assert np.array_equal(shown[0], rendered[0])   # the sampled states' colours are exact
    # Later frames store only their changes: each graphic control extension (21 F9 04 flags
    # delay delay index 00) names index 255 as transparent.
    data = out.read_bytes()
    controls = [data[k + 3:k + 8] for k in range(len(data) - 8)
                if data[k:k + 3] == b"\x21\xf9\x04"]
    assert len(controls) == len(shown)
    assert all(c[0] & 1 and c[3] == 255 for c in controls[1:])


def test_step_counter_reads_the_state_on_display(grid):
    traj = line_trajectory(grid)
    frames = list(iter_frames(traj, substeps=2, tile_size=20, counter=True))
    plain = list(iter_frames(traj, substeps=2, tile_size=20))
    scale = 1  # a 100-px frame
    assert frames[0].shape[0] == plain[0].shape[0] + 7 * scale
    assert np.array_equal(frames[0][: plain[0].shape[0]], plain[0])   # the map is untouched
    bar = frames[-1][plain[0].shape[0]:]
    text = scene.text_mask(f"step {traj.num_steps}/{traj.num_steps}", scale)
    ink = np.all(bar[scale:scale + 5, 2 * scale:2 * scale + text.shape[1]] == (40, 40, 44), axis=2)
    assert np.array_equal(ink, text)
    assert not np.array_equal(frames[2][plain[0].shape[0]:], frames[0][plain[0].shape[0]:])


# -- an episode through the evaluator ---------------------------------------------------------
def test_record_episode_logs_positions_and_plans(tmp_path):
    mapf_env = pytest.importorskip("mapf_env")
    from mapf_env.core.scenario import Scenario
    from mapf_env.evaluation import record_episode
    from mapf_env.policies import ExpertPolicy

    grid = GridMap.from_ascii(MAP, "tiny")
    scen = Scenario(buckets=[0, 0], starts=[[0, 0], [2, 4]], goals=[[2, 4], [0, 0]],
                    optimal_lengths=[6, 6], map_name="tiny.map", width=5, height=3)
    env = mapf_env.parallel_env(grid, scen, max_cycles=32)
    record, traj = record_episode(env, ExpertPolicy("pbs", time_limit=float("inf")))
    env.close()
    assert record.success
    assert traj.positions[0].tolist() == [grid.cell_id(0, 0), grid.cell_id(2, 4)]
    assert traj.positions[-1].tolist() == traj.goals.tolist()
    assert traj.num_steps == record.num_steps
    assert traj.plans is not None and all(p is not None for p in traj.plans)
    for t, plan in enumerate(traj.plans):  # column 0 of each plan is the state it starts from
        assert plan[:, 0].tolist() == traj.positions[t].tolist()
    moves = np.abs(np.diff(grid.coords(traj.positions.reshape(-1)).reshape(
        traj.positions.shape + (2,)), axis=0)).sum(axis=2)
    assert moves.max() <= 1
    out = tmp_path / "episode.gif"
    assert save_animation(traj, out, substeps=4) == traj.frame_count(4)


def test_trajectory_log_requires_reset():
    log = TrajectoryLog()
    with pytest.raises(RuntimeError, match="on_reset"):
        log.trajectory()
