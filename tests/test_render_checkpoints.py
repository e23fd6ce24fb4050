"""Checkpoints in the one frame builder: pending, visited, current and selected squares.

The task state is a duck-typed stand-in for ``env.unwrapped.task_state()`` (``cells``,
``offsets``, ``cursor``, ``mode``), so these tests pin the drawing independently of the env.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from mapf_env.core.grid import GridMap
from mapf_env.errors import RenderError
from mapf_env.render.checkpoints import Checkpoints
from mapf_env.render.colors import FREE_COLOR, GOAL_COLOR, SELECTED_COLOR
from mapf_env.render.frame import draw_frame
from mapf_env.render.scene import SceneRenderer

TS = 16
MAP = "\n".join(["........"] * 4)


@pytest.fixture
def grid():
    return GridMap.from_ascii(MAP, "open")


def state(grid, mode="one_shot"):
    """Robot 0: A (0,1) visited, B (0,3) current, C (0,5) pending; robot 1: D (3,1) and E (3,3),
    both visited (E is its last checkpoint, so also its current goal)."""
    cells = grid.cell_ids(np.array([[0, 1], [0, 3], [0, 5], [3, 1], [3, 3]]))
    return SimpleNamespace(cells=cells.astype(np.int32), offsets=np.array([0, 3, 5], np.int32),
                           cursor=np.array([1, 2], np.int32), mode=mode)


def centre(frame, r, c):
    return tuple(frame[r * TS + TS // 2, c * TS + TS // 2])


def edge(frame, r, c):
    return tuple(frame[r * TS + 1, c * TS + TS // 2])   # on the square's border (inset 1)


POSITIONS = np.array([[2, 0], [2, 7]])   # robots away from every checkpoint


def test_pending_visited_and_current_squares(grid):
    frame = SceneRenderer(grid, TS).render(grid.cell_ids(POSITIONS), None,
                                           checkpoints=state(grid))
    # C pending and B current: empty red squares.
    for cell in ((0, 5), (0, 3)):
        assert edge(frame, *cell) == GOAL_COLOR and centre(frame, *cell) == FREE_COLOR
    # A visited: a red centre dot in a faded square.
    assert centre(frame, 0, 1) == GOAL_COLOR
    faded = np.array(edge(frame, 0, 1), float)
    assert np.all(faded >= np.array(GOAL_COLOR) - 1) and faded.sum() > sum(GOAL_COLOR) + 60
    # D visited; E all done: the goal square with the visited dot.
    assert centre(frame, 3, 1) == GOAL_COLOR
    assert edge(frame, 3, 3) == GOAL_COLOR and centre(frame, 3, 3) == GOAL_COLOR
    # Nothing where no checkpoint is.
    assert centre(frame, 1, 4) == FREE_COLOR


def test_goals_default_to_the_current_checkpoints(grid):
    renderer = SceneRenderer(grid, TS)
    cp = state(grid)
    implicit = renderer.render(grid.cell_ids(POSITIONS), None, checkpoints=cp)
    explicit = renderer.render(grid.cell_ids(POSITIONS), Checkpoints.of(cp).current(),
                               checkpoints=cp)
    assert np.array_equal(implicit, explicit)
    assert Checkpoints.of(cp).current().tolist() == grid.cell_ids(np.array([[0, 3], [3, 3]])).tolist()


def test_selected_robots_checkpoints_are_highlighted(grid):
    frame = SceneRenderer(grid, TS).render(grid.cell_ids(POSITIONS), None,
                                           checkpoints=state(grid), selected=0)
    assert edge(frame, 0, 5) == SELECTED_COLOR and centre(frame, 0, 5) == FREE_COLOR  # pending
    assert centre(frame, 0, 1) == SELECTED_COLOR                                      # visited
    assert edge(frame, 0, 3) == SELECTED_COLOR and centre(frame, 0, 3) != FREE_COLOR  # current
    assert centre(frame, 3, 1) == GOAL_COLOR   # the other robot's stay red


def test_lifelong_draws_only_the_selected_robots_visited(grid):
    renderer = SceneRenderer(grid, TS)
    plain = renderer.render(grid.cell_ids(POSITIONS), None, checkpoints=state(grid, "lifelong"))
    assert centre(plain, 0, 1) == FREE_COLOR and centre(plain, 3, 1) == FREE_COLOR
    assert edge(plain, 0, 5) == GOAL_COLOR                 # pending ones still show
    chosen = renderer.render(grid.cell_ids(POSITIONS), None, checkpoints=state(grid, "lifelong"),
                             selected=0)
    assert centre(chosen, 0, 1) == SELECTED_COLOR and centre(chosen, 3, 1) == FREE_COLOR


def test_window_crop_matches_the_full_frame(grid):
    renderer = SceneRenderer(grid, TS)
    full = renderer.render(grid.cell_ids(POSITIONS), None, checkpoints=state(grid), selected=1)
    part = renderer.render(grid.cell_ids(POSITIONS), None, checkpoints=state(grid), selected=1,
                           window=(0, 2, 4, 4))
    assert np.array_equal(part, full[:, 2 * TS:6 * TS])


def test_env_frames_subset_the_checkpoints_to_the_drawn_agents(grid):
    """``draw_frame`` (the env's rgb_array) with only robot 1 live, as on_goal="remove" draws."""
    cp = state(grid)
    frame = draw_frame(grid, grid.cell_ids(POSITIONS[1:]), None, tile_size=TS, agent_ids=[1],
                       checkpoints=cp)
    assert centre(frame, 3, 1) == GOAL_COLOR   # robot 1's visited D
    assert centre(frame, 0, 5) == FREE_COLOR and edge(frame, 0, 5) == FREE_COLOR   # robot 0's C


def test_bad_task_states_are_refused(grid):
    cp = state(grid)
    with pytest.raises(RenderError, match="cells, offsets and cursor"):
        Checkpoints.of(object())
    with pytest.raises(RenderError, match="offsets"):
        Checkpoints.of(SimpleNamespace(cells=cp.cells, offsets=[0, 3, 4], cursor=cp.cursor))
    with pytest.raises(RenderError, match="cursor\\[1\\]"):
        Checkpoints.of(SimpleNamespace(cells=cp.cells, offsets=cp.offsets, cursor=[0, 3]))
    with pytest.raises(RenderError, match="of 3 robots"):
        SceneRenderer(grid, TS).render(grid.cell_ids(np.array([[1, 1]] * 3)), None, checkpoints=cp)


def test_layers_and_subset_follow_the_contract(grid):
    cp = Checkpoints.of(state(grid))
    assert cp.visited().tolist() == [True, False, False, True, True]
    assert cp.of_agent(0)[1] == 1 and cp.of_agent(1)[0].tolist() == cp.cells[3:].tolist()
    one = cp.subset([1])
    assert one.offsets.tolist() == [0, 2] and one.cursor.tolist() == [2]
    layers = cp.layers(selected=None)
    assert layers["pending"].tolist() == [int(cp.cells[2])]
    assert sorted(layers["visited"].tolist()) == sorted(cp.cells[[0, 3, 4]].tolist())


def test_replay_frames_draw_each_states_checkpoints(grid):
    from mapf_env.render.animation import iter_frames
    from mapf_env.render.trajectory import Trajectory

    # One robot walks (1,0) -> (1,1) -> (0,1): it visits A = (1,1), then B = (0,1).
    path = grid.cell_ids(np.array([[1, 0], [1, 1], [0, 1]]))
    cells = grid.cell_ids(np.array([[1, 1], [0, 1]])).astype(np.int32)
    tasks = tuple(Checkpoints(cells, np.array([0, 2]), np.array([k])) for k in (0, 1, 2))
    traj = Trajectory(grid, path[:, None], cells[-1:], tasks=tasks)
    frames = list(iter_frames(traj, substeps=1, tile_size=TS))
    assert centre(frames[0], 0, 1) == FREE_COLOR and edge(frames[0], 0, 1) == GOAL_COLOR
    assert centre(frames[2], 1, 1) == GOAL_COLOR   # A visited: the dot, the robot gone on
    with pytest.raises(RenderError, match="task entry per state"):
        Trajectory(grid, path[:, None], cells[-1:], tasks=tasks[:2])


def test_env_rgb_array_draws_its_checkpoints(grid):
    """The env's own frames: explicit checkpoints (0,2) then (3,2); visiting the first marks it."""
    mapf_env = pytest.importorskip("mapf_env")
    from mapf_env.types import Action

    env = mapf_env.parallel_env(grid, None, starts=[(0, 0)], goals=[[(0, 2), (3, 2)]],
                                render_mode="rgb_array", tile_size=TS)
    env.reset(seed=0)
    agent = env.agents[0]
    frame = env.render()
    assert edge(frame, 0, 2) == GOAL_COLOR and edge(frame, 3, 2) == GOAL_COLOR
    assert centre(frame, 0, 2) == FREE_COLOR and centre(frame, 3, 2) == FREE_COLOR
    for action in (Action.RIGHT, Action.RIGHT, Action.DOWN):
        env.step({agent: int(action)})
    frame = env.render()
    assert env.unwrapped.task_state().cursor.tolist() == [1]
    assert centre(frame, 0, 2) == GOAL_COLOR       # visited: the dot
    assert edge(frame, 3, 2) == GOAL_COLOR and centre(frame, 3, 2) == FREE_COLOR   # current
    env.close()
