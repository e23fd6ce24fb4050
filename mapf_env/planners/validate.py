"""An independent check of MAPF solutions, kept apart from every planner.

Nothing here uses the neighbour table, the distance tables or any numba kernel: moves are checked
with ``abs(d_row) + abs(d_col) <= 1`` on coordinates computed from flat ids, and cells with the
grid's ``passable`` array. A bug in the search code therefore cannot hide behind the same bug here.

Semantics checked (DESIGN.md, classic MAPF):

* one path per agent, a non-empty sequence of flat cell ids inside the map;
* ``path[0]`` is the agent's start and ``path[-1]`` its goal;
* every cell on the path is passable; consecutive cells are equal (wait) or 4-adjacent (move);
* after its last step an agent waits at its goal forever, so paths of different lengths are
  compared as if the shorter ones were padded with their goal cell;
* no vertex conflict (two agents in one cell at the same time step), no swap conflict (two agents
  exchanging cells between ``t`` and ``t + 1``). Following an agent into the cell it is leaving,
  and rotations of three or more agents, are allowed.

Trailing waits at the goal are accepted (they change nothing); the cost definition ignores them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mapf_env.core.instance import Instance

__all__ = ["agent_cost", "sum_of_costs", "makespan", "validate_solution"]


def agent_cost(path: Sequence[int]) -> int:
    """The time step at which the agent reaches its goal (``path[-1]``) for the last time.

    Trailing waits are not counted; an agent whose path is only its goal costs 0. (Written
    here again rather than taken from :mod:`mapf_env.core.paths`: the validator checks what the
    planners report, so it shares no code with them.)
    """
    cells = [int(c) for c in path]
    if not cells:
        raise ValueError("expected a non-empty path, found an empty one")
    last = len(cells) - 1
    while last > 0 and cells[last - 1] == cells[-1]:
        last -= 1
    return last


def sum_of_costs(paths: Sequence[Sequence[int]]) -> int:
    """Sum over agents of :func:`agent_cost` (the package's SOC definition)."""
    return sum(agent_cost(p) for p in paths)


def makespan(paths: Sequence[Sequence[int]]) -> int:
    """The largest :func:`agent_cost` (0 for no agents)."""
    return max((agent_cost(p) for p in paths), default=0)


def validate_solution(instance: Instance, paths: Sequence[Sequence[int]], *,
                      max_errors: int = 50, window: int | None = None) -> list[str]:
    """Check ``paths`` against ``instance``; return the violations found (empty list = valid).

    Args:
        instance: the MAPF instance the paths claim to solve.
        paths: one sequence of flat cell ids per agent, in agent order.
        max_errors: stop collecting after this many messages (a last line then says that the
            list was cut); conflicts are reported per (pair of agents, time step).
        window: None (everything), or ``w``: conflicts are checked only at steps ``t <= w``
            (vertex conflicts at ``t <= w``, swaps between ``t`` and ``t + 1 <= w``), the
            guarantee of a windowed planner (RHCR); paths are checked in full.

    Returns:
        Human-readable messages, e.g. ``"vertex conflict: agents 2 and 5 at (3, 4) at t=7"``.
        Coordinates are ``(row, col)``.
    """
    errors: list[str] = []
    num_agents = instance.num_agents
    if len(paths) != num_agents:
        return [f"expected {num_agents} paths (one per agent), found {len(paths)}"]

    height, width = instance.grid.height, instance.grid.width
    passable = np.asarray(instance.grid.passable)
    cells_per_agent: list[list[int]] = []
    for agent, path in enumerate(paths):
        cells, problems = _check_single_path(agent, path, instance, height, width, passable)
        errors.extend(problems)
        cells_per_agent.append(cells)
    if errors:  # conflicts are meaningless on malformed paths
        return _truncate(errors, max_errors)

    errors.extend(_conflicts(cells_per_agent, width, max_errors + 1, window))
    return _truncate(errors, max_errors)


def _coord(cell: int, width: int) -> tuple[int, int]:
    return cell // width, cell % width


def _check_single_path(agent: int, path: Sequence[int], instance: Instance, height: int,
                       width: int, passable: np.ndarray) -> tuple[list[int], list[str]]:
    problems: list[str] = []
    try:
        arr = np.asarray(path)
    except (TypeError, ValueError):
        return [], [f"agent {agent}: expected a sequence of integer cell ids, found {path!r}"]
    if arr.ndim != 1:
        return [], [f"agent {agent}: expected a 1-D sequence of cell ids, found shape {arr.shape}"]
    if arr.size == 0:
        return [], [f"agent {agent}: expected a non-empty path, found an empty one"]
    if arr.dtype.kind not in "iu":
        return [], [f"agent {agent}: expected integer cell ids, found dtype {arr.dtype}"]
    cells = [int(c) for c in arr.tolist()]

    num_cells = height * width
    outside = [t for t, c in enumerate(cells) if not 0 <= c < num_cells]
    if outside:
        t = outside[0]
        return [], [f"agent {agent}: expected cell ids in 0..{num_cells - 1}, "
                    f"found {cells[t]} at t={t}"]

    start, goal = int(instance.starts[agent]), int(instance.goals[agent])
    if cells[0] != start:
        problems.append(f"agent {agent}: expected to start at {_coord(start, width)}, "
                        f"found {_coord(cells[0], width)} at t=0")
    if cells[-1] != goal:
        problems.append(f"agent {agent}: expected to end at its goal {_coord(goal, width)}, "
                        f"found {_coord(cells[-1], width)} at t={len(cells) - 1}")
    for t, cell in enumerate(cells):
        row, col = _coord(cell, width)
        if not passable[row, col]:
            problems.append(f"agent {agent}: on blocked cell {(row, col)} at t={t}")
    for t in range(len(cells) - 1):
        r0, c0 = _coord(cells[t], width)
        r1, c1 = _coord(cells[t + 1], width)
        if abs(r1 - r0) + abs(c1 - c0) > 1:
            problems.append(f"agent {agent}: illegal move {(r0, c0)} -> {(r1, c1)} "
                            f"between t={t} and t={t + 1}")
    return cells, problems


def _conflicts(cells_per_agent: list[list[int]], width: int, limit: int,
               window: int | None = None) -> list[str]:
    """Vertex and swap conflicts, agents waiting at their goals after their last step (only
    up to step ``window`` when given)."""
    found: list[str] = []
    horizon = max((len(c) for c in cells_per_agent), default=0)
    if window is not None:
        horizon = min(horizon, int(window))

    def at(agent: int, t: int) -> int:
        cells = cells_per_agent[agent]
        return cells[t] if t < len(cells) else cells[-1]

    num_agents = len(cells_per_agent)
    # Past the horizon every agent rests on its goal; goals are distinct in a valid instance,
    # but check the rest state once too (t = horizon) in case they are not.
    for t in range(horizon + 1):
        occupant: dict[int, int] = {}
        for agent in range(num_agents):
            cell = at(agent, t)
            other = occupant.setdefault(cell, agent)
            if other != agent:
                found.append(f"vertex conflict: agents {other} and {agent} at "
                             f"{_coord(cell, width)} at t={t}")
                if len(found) >= limit:
                    return found
        if t + 1 > horizon:
            break
        moves: dict[tuple[int, int], int] = {}
        for agent in range(num_agents):
            here, there = at(agent, t), at(agent, t + 1)
            if here != there:
                moves[(here, there)] = agent
        for (here, there), agent in moves.items():
            back = moves.get((there, here))
            if back is not None and back < agent:
                found.append(f"swap conflict: agents {back} and {agent} exchange "
                             f"{_coord(there, width)} and {_coord(here, width)} "
                             f"between t={t} and t={t + 1}")
                if len(found) >= limit:
                    return found
    return found


def _truncate(errors: list[str], max_errors: int) -> list[str]:
    if len(errors) <= max_errors:
        return errors
    return errors[:max_errors] + [f"... and more violations (showing the first {max_errors})"]
