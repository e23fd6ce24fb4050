"""The one place where the thesis's messages meet mapf_env's world model.

Coordinates: ``Position.pos_x`` is MovingAI's x, the column, and ``pos_y`` its y, the row (y grows
downwards, as in the ``.map`` file); a cell's flat id is ``pos_y * size_x + pos_x``.
``MapInfo.size_x`` is the map's width and ``size_y`` its height; ``blocked`` lists every
blocked cell in row-major order.

Headings: ``Position.theta`` is the heading of the robot's last move in radians, measured from
+x towards +y (right 0, down pi/2, left pi, up -pi/2; 0 before the first move).
``RobotAction.move_x`` / ``move_y`` is the move of one step (each in -1..1, at most one non-zero;
0, 0 waits) and ``rotate`` the turn from the current heading to the move's heading (0 for a wait).

Robots and goals: ``RobotInfo.robot_id`` is the robot's index in the env's ``possible_agents``
(``agent_<id>``). A robot's goal is its first checkpoint not yet visited; once all are visited,
its last one (it stays there, as classic MAPF's robots do). The env has one goal per robot, so the
simulation node sends one checkpoint, ``visited`` while the robot stands on it.

Every function that reads a message checks it and raises
:class:`~mapf_env.errors.MessageError` saying what was expected and what was found.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.core.paths import strip_trailing_waits
from mapf_env.errors import InstanceError, MessageError
from mapf_env.planners.base import PlannerStats, PlanResult
from mapf_env.ros2 import messages as m
from mapf_env.ros2.cdr import POSITION_DTYPE, positions_array

# action -> (move_x, move_y): 0 wait, 1 up (row-1), 2 down (row+1), 3 left (col-1), 4 right
MOVES = np.array([(0, 0), (0, -1), (0, 1), (-1, 0), (1, 0)], dtype=np.int64)
HEADINGS = np.array([0.0, -math.pi / 2, math.pi / 2, math.pi, 0.0])


# ---------------------------------------------------------------------------------------------
# cells and positions
# ---------------------------------------------------------------------------------------------
def positions_of_cells(width: int, cells: np.ndarray, theta: np.ndarray | float = 0.0,
                       ) -> np.ndarray:
    """Wire positions (:data:`POSITION_DTYPE`) of flat cell ids on a map ``width`` wide."""
    cells = np.asarray(cells, dtype=np.int64)
    out = np.empty(cells.shape[0], dtype=POSITION_DTYPE)
    out["pos_x"] = cells % width
    out["pos_y"] = cells // width
    out["theta"] = theta
    return out


def cells_of_positions(width: int, height: int, positions: object, what: str) -> np.ndarray:
    """Flat cell ids of wire positions, checked to lie on a ``width`` x ``height`` map."""
    arr = positions_array(positions)
    x, y = arr["pos_x"], arr["pos_y"]
    bad = np.flatnonzero((x < 0) | (x >= width) | (y < 0) | (y >= height))
    if bad.size:
        k = int(bad[0])
        raise MessageError(f"expected {what} inside the {width}x{height} map (pos_x < {width}, "
                           f"pos_y < {height}), found pos_x={int(x[k])}, pos_y={int(y[k])}")
    return (y * width + x).astype(np.int64)


def position(width: int, cell: int, theta: float = 0.0) -> m.Position:
    return m.Position(pos_x=int(cell) % width, pos_y=int(cell) // width, theta=float(theta))


def cell_of(width: int, height: int, pos: m.Position, what: str) -> int:
    if not (0 <= pos.pos_x < width and 0 <= pos.pos_y < height):
        raise MessageError(f"expected {what} inside the {width}x{height} map, found "
                           f"pos_x={pos.pos_x}, pos_y={pos.pos_y}")
    return int(pos.pos_y) * width + int(pos.pos_x)


# ---------------------------------------------------------------------------------------------
# maps
# ---------------------------------------------------------------------------------------------
def map_info(grid: GridMap, *, id: int = 0, step: int = 0, number_robots: int = 0) -> m.MapInfo:
    """``MapInfo`` of a grid (``blocked``: every blocked cell, row-major)."""
    blocked = np.flatnonzero(~grid.passable.reshape(-1))
    return m.MapInfo(id=int(id), step=int(step), number_robots=int(number_robots),
                     size_x=grid.width, size_y=grid.height,
                     blocked=positions_of_cells(grid.width, blocked))


_GRIDS: OrderedDict[tuple[int, int, bytes], GridMap] = OrderedDict()
_GRID_CACHE_SIZE = 8


def grid_of_map_info(msg: m.MapInfo, name: str = "") -> GridMap:
    """The grid a ``MapInfo`` describes.

    The same map arrives with every instance, so grids are cached by their content: the distance
    tables a planner builds on a grid are reused by the next call (as in one process).
    """
    w, h = int(msg.size_x), int(msg.size_y)
    if w <= 0 or h <= 0:
        raise MessageError(f"expected a map size_x and size_y > 0, found {w}x{h}")
    if w * h > 1 << 26:
        raise MessageError(f"expected a map of at most {1 << 26} cells, found {w}x{h}")
    blocked = positions_array(msg.blocked)
    if blocked.shape[0] > w * h:
        raise MessageError(f"expected at most size_x * size_y = {w * h} blocked cells, found "
                           f"{blocked.shape[0]}")
    cells = cells_of_positions(w, h, blocked, "every blocked cell")
    key = (w, h, np.sort(cells).tobytes())
    grid = _GRIDS.get(key)
    if grid is not None:
        _GRIDS.move_to_end(key)
        return grid
    passable = np.ones(w * h, dtype=bool)
    passable[cells] = False
    grid = GridMap.from_passable(passable.reshape(h, w), name=name or f"map{w}x{h}")
    _GRIDS[key] = grid
    while len(_GRIDS) > _GRID_CACHE_SIZE:
        _GRIDS.popitem(last=False)
    return grid


# ---------------------------------------------------------------------------------------------
# robots and instances
# ---------------------------------------------------------------------------------------------
def robot_info(width: int, *, id: int, step: int, robot_id: int, cell: int, goal: int,
               bucket: int = 0, optimal_length: float = 0.0, heading: float = 0.0
               ) -> m.RobotInfo:
    """``RobotInfo`` of a robot with one checkpoint, ``visited`` while it stands on it."""
    return m.RobotInfo(id=int(id), step=int(step), robot_id=int(robot_id), bucket=int(bucket),
                       optimal_length=float(optimal_length),
                       position=position(width, cell, heading),
                       checkpoints=[m.CheckpointInfo(visited=bool(cell == goal),
                                                     position=position(width, goal))])


def goal_checkpoint(robot: m.RobotInfo) -> m.CheckpointInfo:
    """The checkpoint that is the robot's goal now: the first not visited, else the last."""
    if not robot.checkpoints:
        raise MessageError(f"expected robot {robot.robot_id} to have at least one checkpoint, "
                           "found none")
    for checkpoint in robot.checkpoints:
        if not checkpoint.visited:
            return checkpoint
    return robot.checkpoints[-1]


@dataclass(frozen=True)
class DecodedInstance:
    """An ``MAPFInstance`` as a planner sees it: the instance, and the robot id of each row."""

    instance: Instance
    robot_ids: np.ndarray
    id: int
    step: int


def instance_of_message(msg: m.MAPFInstance) -> DecodedInstance:
    """The :class:`Instance` of an ``MAPFInstance`` (rows in message order), checked: robots on
    the map and on free cells, distinct robot ids, at least one checkpoint each, distinct
    starts and goals, goals reachable."""
    grid = grid_of_map_info(msg.map)
    w, h = grid.width, grid.height
    robots = list(msg.robots)
    ids = np.array([int(r.robot_id) for r in robots], dtype=np.int64)
    unique, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        raise MessageError(f"expected distinct robot ids, found robot_id {int(unique[counts > 1][0])} "
                           f"{int(counts.max())} times")
    starts = np.empty(len(robots), dtype=np.int64)
    goals = np.empty(len(robots), dtype=np.int64)
    for i, robot in enumerate(robots):
        starts[i] = cell_of(w, h, robot.position, f"robot {robot.robot_id}'s position")
        goals[i] = cell_of(w, h, goal_checkpoint(robot).position,
                           f"robot {robot.robot_id}'s checkpoint")
    free = grid.passable.reshape(-1)
    for label, cells in (("position", starts), ("checkpoint", goals)):
        bad = np.flatnonzero(~free[cells])
        if bad.size:
            k = int(bad[0])
            raise MessageError(f"expected robot {int(ids[k])}'s {label} on a free cell, found the "
                               f"blocked cell pos_x={int(cells[k]) % w}, pos_y={int(cells[k]) // w}")
    try:
        instance = Instance(grid, starts, goals, name=f"ros2 id={msg.id} step={msg.step}")
    except InstanceError as exc:
        raise MessageError(f"expected a valid MAPF instance, found: {exc} (rows in message "
                           f"order, robot ids {ids.tolist()[:8]}...)") from exc
    return DecodedInstance(instance, ids, int(msg.id), int(msg.step))


def instance_message(grid_msg: m.MapInfo, robots: Sequence[m.RobotInfo], *, id: int, step: int,
                     ) -> m.MAPFInstance:
    return m.MAPFInstance(id=int(id), step=int(step), map=grid_msg, robots=list(robots))


# ---------------------------------------------------------------------------------------------
# solutions
# ---------------------------------------------------------------------------------------------
def statistic_info(stats: PlannerStats, step: int) -> m.StatisticInfo:
    return m.StatisticInfo(step=int(step), highlevel_generated_nodes=int(stats.hl_generated),
                           highlevel_expanded_nodes=int(stats.hl_expanded),
                           lowlevel_generated_nodes=int(stats.ll_generated),
                           lowlevel_expanded_nodes=int(stats.ll_expanded),
                           name_algorithm=str(stats.algorithm),
                           sum_of_cost=float(stats.sum_of_costs), runtime=float(stats.runtime_s))


def stats_of_statistic_info(msg: m.StatisticInfo) -> PlannerStats:
    return PlannerStats(algorithm=msg.name_algorithm, runtime_s=float(msg.runtime),
                        sum_of_costs=int(msg.sum_of_cost), hl_generated=int(msg.highlevel_generated_nodes),
                        hl_expanded=int(msg.highlevel_expanded_nodes),
                        ll_generated=int(msg.lowlevel_generated_nodes),
                        ll_expanded=int(msg.lowlevel_expanded_nodes))


def solution_message(result: PlanResult, decoded: DecodedInstance, algorithm: str,
                     ) -> m.MAPFSolution:
    """The ``MAPFSolution`` answering ``decoded``: same id and step, one ``PathInfo`` per robot
    (its planned cells from its position to its goal) when solved, none otherwise."""
    width = decoded.instance.grid.width
    paths = []
    if result.solved and result.paths:
        # one conversion for all cells, then a view per robot (100 small numpy calls cost ms)
        lengths = [len(p) for p in result.paths]
        every = positions_of_cells(width, np.concatenate(result.paths))
        bounds = np.cumsum([0, *lengths])
        step = decoded.step
        paths = [m.PathInfo(step=step, robot_id=int(rid), path=every[bounds[k]:bounds[k + 1]])
                 for k, rid in enumerate(decoded.robot_ids.tolist())]
    return m.MAPFSolution(id=decoded.id, step=decoded.step, name_algorithm=algorithm, paths=paths,
                          statistics=statistic_info(result.stats, decoded.step))


def result_of_solution(msg: m.MAPFSolution, instance: Instance, robot_ids: Sequence[int],
                       ) -> PlanResult:
    """A :class:`PlanResult` from a solution for ``instance`` whose rows are ``robot_ids``.

    The thesis's messages carry no status: a solution with paths is ``"solved"``; one without
    paths is reported as ``"timeout"`` (the planner node logs the real reason).
    """
    stats = stats_of_statistic_info(msg.statistics)
    if not msg.paths:
        stats.extra["wire"] = "empty paths"
        return PlanResult("timeout", [], stats)
    grid = instance.grid
    by_robot = {}
    for info in msg.paths:
        if int(info.robot_id) in by_robot:
            raise MessageError(f"expected one path per robot, found two for robot {info.robot_id}")
        by_robot[int(info.robot_id)] = info
    ordered = []
    for rid in robot_ids:
        found = by_robot.get(int(rid))
        if found is None:
            raise MessageError(f"expected a path for robot {int(rid)}, found paths for "
                               f"{sorted(by_robot)[:8]}")
        ordered.append(positions_array(found.path))
    lengths = [len(p) for p in ordered]
    if min(lengths, default=1) == 0:
        raise MessageError(f"expected a non-empty path for every robot, found an empty one for "
                           f"robot {int(robot_ids[lengths.index(0)])}")
    cells = cells_of_positions(grid.width, grid.height, np.concatenate(ordered),
                               "every path's cells").astype(np.int32)
    paths = np.split(cells, np.cumsum(lengths)[:-1])
    costs = [max(n - 1, 0) for n in lengths]
    stats.makespan = max(costs, default=0)
    return PlanResult("solved", paths, stats)


# ---------------------------------------------------------------------------------------------
# actions
# ---------------------------------------------------------------------------------------------
def action_message(*, id: int, step: int, robot_id: int, action: int, heading: float,
                   path: np.ndarray, width: int) -> m.RobotAction:
    """``RobotAction`` for an env action (0 wait, 1 up, 2 down, 3 left, 4 right) with the
    robot's planned cells from now on."""
    mx, my = MOVES[int(action)]
    rotate = 0.0 if action == 0 else _wrap(HEADINGS[int(action)] - heading)
    return m.RobotAction(id=int(id), step=int(step), robot_id=int(robot_id), move_x=int(mx),
                         move_y=int(my), rotate=float(rotate),
                         path=m.PathInfo(step=int(step), robot_id=int(robot_id),
                                         path=positions_of_cells(width, path)))


def planned_path(current: int, plan_row: np.ndarray | None) -> np.ndarray:
    """A robot's planned cells for ``RobotAction.path``: its current cell, then the plan's cells
    from the next step on, without the waits at the goal that pad the plan."""
    cells = np.array([int(current)], dtype=np.int64)
    if plan_row is None or len(plan_row) == 0:
        return cells
    return np.concatenate([cells, strip_trailing_waits(plan_row).astype(np.int64)])


def action_of_move(move_x: int, move_y: int) -> int:
    """The env action of a move (``MOVES``); anything else raises :class:`MessageError`."""
    hits = np.flatnonzero((MOVES[:, 0] == move_x) & (MOVES[:, 1] == move_y))
    if not hits.size:
        raise MessageError(f"expected move_x, move_y one of (0,0) (0,-1) (0,1) (-1,0) (1,0), "
                           f"found ({move_x},{move_y})")
    return int(hits[0])


def heading_of_action(action: int, previous: float) -> float:
    return previous if action == 0 else float(HEADINGS[int(action)])


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)
