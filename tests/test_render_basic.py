"""The basic renderer: draw_frame pixels, ansi text, the headless pygame window, env.render."""

from __future__ import annotations

import numpy as np
import pytest

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.envs import parallel_env
from mapf_env.errors import RenderError
from mapf_env.render import HumanWindow, agent_color, draw_frame, render_ansi
from mapf_env.render import frame as frame_mod

GRID = GridMap.from_ascii("...\n.@.\n...")
TS = 10


def _pixel(img, row, col, dy=TS // 2, dx=TS // 2):
    return tuple(int(v) for v in img[row * TS + dy, col * TS + dx])


def test_draw_frame__cells_agents_goals():
    img = draw_frame(GRID, np.array([0, 5]), np.array([8, 2]), tile_size=TS)
    assert img.shape == (3 * TS, 3 * TS, 3) and img.dtype == np.uint8
    assert _pixel(img, 1, 1) == frame_mod.BLOCKED_COLOR
    assert _pixel(img, 0, 1) == frame_mod.FREE_COLOR
    assert _pixel(img, 0, 0) == agent_color(0) and _pixel(img, 1, 2) == agent_color(1)
    assert agent_color(0) != agent_color(1)
    # goals: an empty red square (red border, free interior)
    assert _pixel(img, 2, 2, dy=1) == frame_mod.GOAL_COLOR
    assert _pixel(img, 2, 2) == frame_mod.FREE_COLOR
    assert _pixel(img, 0, 2, dy=TS // 2, dx=1) == frame_mod.GOAL_COLOR
    # coordinates work as well as flat ids
    np.testing.assert_array_equal(img, draw_frame(GRID, [(0, 0), (1, 2)], [(2, 2), (0, 2)],
                                                  tile_size=TS))


def test_draw_frame__headings_paths_selection():
    plain = draw_frame(GRID, [0], [8], tile_size=TS)
    ticked = draw_frame(GRID, [0], [8], tile_size=TS, headings=[4])
    diff = np.argwhere((plain != ticked).any(axis=2))
    assert diff.size and (diff[:, 1] >= (TS - 1) // 2).all()        # the tick points right
    centre = (TS - 1) / 2                                           # a thin horizontal bar
    assert (np.abs(diff[:, 0] - centre) <= 1).all() and diff[:, 1].max() > centre
    brightness = lambda img: img[diff[:, 0], diff[:, 1]].astype(int).sum(axis=1)  # noqa: E731
    assert (brightness(ticked) < brightness(plain)).all()          # a dark tick
    path = draw_frame(GRID, [0], [8], tile_size=TS, paths=[[0, 3, 6, 7, 8]])
    mid = TS // 2  # paths run through tile centres, blended over the floor in the agent's colour

    def tinted(pixel):
        pixel, agent, free = (np.array(c, float) for c in (pixel, agent_color(0), frame_mod.FREE_COLOR))
        return np.linalg.norm(pixel - agent) < np.linalg.norm(pixel - free)

    assert tinted(_pixel(path, 2, 0, dy=mid, dx=mid))              # through (2, 0)
    assert tinted(_pixel(path, 2, 1, dy=mid, dx=1))
    assert _pixel(path, 0, 2) == frame_mod.FREE_COLOR              # not elsewhere
    sel = draw_frame(GRID, [0], [8], tile_size=TS, selected=0)
    assert (sel == np.array(frame_mod.SELECTED_COLOR, np.uint8)).all(axis=2).sum() > 0
    ids = draw_frame(GRID, [0], [8], tile_size=TS, agent_ids=[3])
    assert _pixel(ids, 0, 0) == agent_color(3)
    with pytest.raises(RenderError):
        draw_frame(GRID, [(5, 5)], None, tile_size=TS)
    with pytest.raises(RenderError):
        draw_frame(GRID, [0], None, tile_size=TS, selected=2)


def test_draw_frame__tiny_tiles_and_caching():
    a = draw_frame(GRID, [0], [8], tile_size=1)
    assert a.shape == (3, 3, 3)
    assert frame_mod.renderer_for(GRID, TS) is frame_mod.renderer_for(GRID, TS)
    first = draw_frame(GRID, [0], [8], tile_size=TS)
    first[:] = 0  # frames are fresh arrays: drawing on one leaves the cached background intact
    assert _pixel(draw_frame(GRID, [0], [8], tile_size=TS), 0, 1) == frame_mod.FREE_COLOR


def test_render_ansi__characters():
    text = render_ansi(GRID, np.array([0, 5]), np.array([0, 2]), header="t=0")
    assert text.splitlines() == ["t=0", "*.x", ".@A", "..."]


def test_window__headless_show_and_close():
    pytest.importorskip("pygame", reason="the viz extra (pygame-ce) is not installed")
    win = HumanWindow("test", fps=None)
    win.show(np.zeros((20, 30, 3), dtype=np.uint8))
    assert win.is_open
    win.show(np.zeros((10, 10, 3), dtype=np.uint8))  # resizes
    win.close()
    assert not win.is_open
    with pytest.raises(RenderError):
        win.show(np.zeros((4, 4), dtype=np.uint8))


@pytest.mark.parametrize("mode", ["rgb_array", "ansi", "human"])
def test_env_render_modes(mode):
    if mode == "human":
        pytest.importorskip("pygame", reason="the viz extra (pygame-ce) is not installed")
    inst = Instance(GRID, np.array([0, 8], np.int32), np.array([2, 6], np.int32))
    env = parallel_env(GRID, None, num_agents=2, render_mode=mode, tile_size=TS)
    env.reset(options={"instance": inst})
    env.step({"agent_0": 4, "agent_1": 3})
    out = env.render()
    if mode == "rgb_array":
        expected = draw_frame(GRID, env.positions, env.goals, tile_size=TS,
                              headings=env.headings)
        np.testing.assert_array_equal(out, expected)
    elif mode == "ansi":
        assert out.splitlines()[1:] == [".Ax", ".@.", "xA."]
        assert out.startswith("step 1/256")
    else:
        assert out is None
    env.close()


def test_env_render_without_mode_warns():
    env = parallel_env(GRID, None, num_agents=1)
    env.reset(seed=0)
    with pytest.warns(UserWarning):
        assert env.render() is None
