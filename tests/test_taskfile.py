"""Task files: strict loader, writer round trip, generator, and the env's tasks= argument."""

from __future__ import annotations

import numpy as np
import pytest

import mapf_env
from mapf_env import GridMap
from mapf_env.envs.tasks import generate_tasks
from mapf_env.errors import TaskFileError
from mapf_env.maps import TaskSet, format_tasks, load_tasks, parse_tasks, write_tasks

GRID = GridMap.from_ascii("....\n.@..\n....", name="tiny")
GOOD = """mapf-tasks 1
map tiny.map
height 3
width 4
agents 2
# start : checkpoints
0 0 : 0 3, 2 0

2 3 : 1 0
"""


def test_parse__values():
    tasks = parse_tasks(GOOD)
    assert tasks.map_name == "tiny.map" and (tasks.height, tasks.width) == (3, 4)
    assert tasks.start_coords() == [(0, 0), (2, 3)]
    assert tasks.goal_coords() == [[(0, 3), (2, 0)], [(1, 0)]]


def test_round_trip(tmp_path):
    tasks = parse_tasks(GOOD)
    path = write_tasks(tasks, tmp_path / "t.tasks")
    again = load_tasks(path)
    assert again == tasks and again.name == "t"
    assert format_tasks(again) == format_tasks(tasks)


@pytest.mark.parametrize("text, line, match", [
    ("mapf-tasks 2\n", 1, "version 1"),
    ("tasks 1\n", 1, "header"),
    ("mapf-tasks 1\nmap m\nwidth 4\n", 3, "height"),
    ("mapf-tasks 1\nmap m\nheight x\n", 3, "integer height"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 0\n", 5, "positive agents"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 2\n0 0 : 1 1\n", 6, "2 agent lines"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 1\n0 0 1 1\n", 6, "row col :"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 1\n0 0 :\n", 6, "checkpoint 0"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 1\n0 0 : 1 1, 5 0\n", 6, "inside"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 1\n0 a : 1 1\n", 6, "integers"),
    ("mapf-tasks 1\nmap m\nheight 3\nwidth 4\nagents 1\n0 0 : 1 1\n1 1 : 0 0\n", 7,
     "1 agent lines"),
])
def test_parse__bad_input_names_file_and_line(tmp_path, text, line, match):
    path = tmp_path / "bad.tasks"
    path.write_text(text)
    with pytest.raises(TaskFileError, match=match) as info:
        load_tasks(path)
    assert info.value.line == line and info.value.path == str(path)
    assert f"bad.tasks, line {line}:" in str(info.value)


def test_load__missing_and_binary(tmp_path):
    with pytest.raises(TaskFileError, match="existing file"):
        load_tasks(tmp_path / "none.tasks")
    (tmp_path / "b.tasks").write_bytes(b"mapf-tasks 1\n\xff\n")
    with pytest.raises(TaskFileError, match="line 2"):
        load_tasks(tmp_path / "b.tasks")


def test_check_fits__map_mismatch_and_blocked(tmp_path):
    path = tmp_path / "t.tasks"
    write_tasks(parse_tasks(GOOD.replace("2 0\n", "1 1\n")), path)
    with pytest.raises(TaskFileError, match="blocked"):
        mapf_env.parallel_env(GRID, None, tasks=path)
    other = GridMap.from_ascii(".....\n.....")
    with pytest.raises(TaskFileError, match="3x4"):
        mapf_env.parallel_env(other, None, tasks=parse_tasks(GOOD))


def test_env_runs_a_task_file(tmp_path):
    path = write_tasks(parse_tasks(GOOD), tmp_path / "t.tasks")
    env = mapf_env.parallel_env(GRID, None, tasks=str(path))
    env.reset(seed=0)
    state = env.unwrapped.task_state()
    assert state.offsets.tolist() == [0, 2, 3]
    assert state.cells.tolist() == [3, 8, 4]
    assert env.unwrapped.positions.tolist() == [0, 11]


def test_generate__matches_the_env_generator():
    grid = mapf_env.maps.warehouse("2-2-3-1-1")
    tasks = generate_tasks(grid, 5, 4, source="warehouse", seed=11)
    assert isinstance(tasks, TaskSet) and all(s.shape == (4, 2) for s in tasks.sequences)
    env = mapf_env.parallel_env(grid, None, num_agents=5, goals="warehouse", num_checkpoints=4)
    env.reset(seed=11)
    state = env.unwrapped.task_state()
    assert env.unwrapped.positions.tolist() == grid.cell_ids(tasks.starts).tolist()
    expected = np.concatenate([grid.cell_ids(s) for s in tasks.sequences])
    assert state.cells.tolist() == expected.tolist()
    assert parse_tasks(format_tasks(tasks)) == tasks
