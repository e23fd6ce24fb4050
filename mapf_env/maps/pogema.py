"""POGEMA's map notation and its start / goal draws, to run POGEMA's protocols in mapf_env.

POGEMA (Skrynnik et al., ICLR 2025) marks in its map text which cells may hold a start or a goal:

======  =====================================
symbol  cell
======  =====================================
``#``   blocked
``.``   free; may be a start and a goal
``@``   free; start only
``$``   free; goal only
``!``   free; neither
======  =====================================

:func:`parse_pogema_map` reads that text into a :class:`~mapf_env.core.grid.GridMap` and the two
candidate lists, each in row-major order (the order POGEMA's ``GridConfig.str_map_to_list``
builds them in, which its draws depend on).

:func:`pogema_instance` reproduces POGEMA 1.4.0's draws for one seed, so that an episode here
starts from exactly the cells and gets exactly the goals POGEMA's env would give it
(``tests/test_pogema_instances.py`` pins golden values taken from POGEMA 1.4.0 itself):

* **Starts and first goals** (``generate_from_possible_positions``): ``rng =
  numpy.random.default_rng(seed)`` shuffles the start candidates, then the goal candidates; agent
  ``i`` starts at shuffled start ``i`` and first heads for shuffled goal ``i`` (no two agents
  share a start or a first goal).
* **Next goals** (``PogemaLifeLong``, ``on_target="restart"``): ``default_rng(seed)`` draws one
  generator seed per agent (``integers(2**31 - 1, size=n)``); agent ``i``'s generator draws each
  next goal uniformly from the goal candidates (``choice``), indexing the list in its shuffled
  order (POGEMA shuffled its own list in place). POGEMA redraws when the drawn cell
  equals the agent's current cell, but compares the drawn cell (map coordinates) with the
  agent's cell in its padded grid (shifted by ``obs_radius`` rows and columns): in effect it
  redraws the cell ``obs_radius`` down and right of the reached goal and may give the reached
  goal itself again. Reproduced as is.
* **Sequence length** (``get_lifelong_targets_xy``): goals are drawn until the Manhattan lengths
  of start -> goal 0 -> goal 1 ... add up to at least ``max_episode_steps``. Every step moves an
  agent by at most one Manhattan unit, so no agent can run out of goals within the episode.

Where the published warehouse results came from: POGEMA-benchmark's experiment config
(``algorithms/experiments/03-warehouse/maps.yaml``, unchanged since July 2024) marks corridors
``!``, the station blocks beside the side walls ``@`` (starts; 192 cells, the protocol's largest
agent count) and the cells beside the shelves ``$`` (goals). The copy of the map under
``raw_data_*/03-warehouse/maps.yaml`` since May 2025 marks the same obstacles with corridors
``.``, stations ``$`` and shelf sides ``@``, which swaps the roles and opens the corridors;
:func:`experiment_layout` turns that copy into the experiment's marking (docs/lifelong.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.errors import MapFormatError

__all__ = ["PogemaMap", "experiment_layout", "parse_pogema_map", "pogema_instance",
           "pogema_one_shot"]

_START = frozenset(".@")
_GOAL = frozenset(".$")
_SYMBOLS = frozenset("#.@$!")


@dataclass(frozen=True)
class PogemaMap:
    """A POGEMA map: the grid and the start / goal candidates as ``(row, col)``, row-major."""

    grid: GridMap
    start_cells: tuple[tuple[int, int], ...]
    goal_cells: tuple[tuple[int, int], ...]


def parse_pogema_map(text: str, *, name: str = "pogema", source: str = "<string>") -> PogemaMap:
    """Read POGEMA's map text (module docstring); blank lines and surrounding spaces are ignored.

    Raises:
        MapFormatError: a symbol outside ``# . @ $ !``, rows of different widths, or no
            start or no goal candidate; the message names ``source`` and the line.
    """
    rows: list[str] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        bad = sorted(set(line) - _SYMBOLS)
        if bad:
            raise MapFormatError(f"{source}:{number}: expected only '#.@$!' in a POGEMA map, "
                                 f"found {bad[0]!r}")
        if rows and len(line) != len(rows[0]):
            raise MapFormatError(f"{source}:{number}: expected {len(rows[0])} columns like the "
                                 f"first row, found {len(line)}")
        rows.append(line)
    if not rows:
        raise MapFormatError(f"{source}: expected a POGEMA map, found no rows")
    passable = np.array([[ch != "#" for ch in row] for row in rows], dtype=bool)
    starts = tuple((r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch in _START)
    goals = tuple((r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch in _GOAL)
    if not starts or not goals:
        raise MapFormatError(f"{source}: expected at least one start ('.' or '@') and one goal "
                             f"('.' or '$') cell, found {len(starts)} and {len(goals)}")
    return PogemaMap(GridMap.from_passable(passable, name=name), starts, goals)


def experiment_layout(text: str) -> str:
    """The raw-data copy of ``wfi_warehouse`` marked as POGEMA-benchmark's experiment marks it.

    ``.`` -> ``!`` (corridors: neither), ``@`` -> ``$`` (shelf sides: goals), ``$`` -> ``@``
    (stations: starts); ``#`` stays (module docstring).
    """
    return text.translate(str.maketrans(".@$", "!$@"))


def pogema_instance(pmap: PogemaMap, num_agents: int, seed: int, *, max_episode_steps: int = 256,
                    obs_radius: int = 5, lifelong: bool = True
                    ) -> tuple[list[tuple[int, int]], list[list[tuple[int, int]]]]:
    """POGEMA 1.4.0's starts and goal sequences for ``seed`` (module docstring).

    Returns:
        ``(starts, goal_sequences)``: agent ``i`` starts at ``starts[i]`` and visits
        ``goal_sequences[i]`` in order; with ``lifelong=False`` each sequence holds only the one
        goal of the one-shot protocol.

    Raises:
        MapFormatError: fewer start or goal candidates than agents (POGEMA refuses too).
    """
    n = int(num_agents)
    if not 1 <= n <= min(len(pmap.start_cells), len(pmap.goal_cells)):
        raise MapFormatError(f"{pmap.grid.name}: expected 1..{len(pmap.start_cells)} agents "
                             f"({len(pmap.start_cells)} start and {len(pmap.goal_cells)} goal "
                             f"cells), found {num_agents}")
    rng = np.random.default_rng(seed)
    start_order = np.arange(len(pmap.start_cells))
    goal_order = np.arange(len(pmap.goal_cells))
    rng.shuffle(start_order)   # the same swaps POGEMA's shuffle of its candidate list makes
    rng.shuffle(goal_order)
    starts = [pmap.start_cells[k] for k in start_order[:n].tolist()]
    firsts = [pmap.goal_cells[k] for k in goal_order[:n].tolist()]
    if not lifelong:
        return starts, [[g] for g in firsts]
    agent_seeds = np.random.default_rng(seed).integers(np.iinfo(np.int32).max, size=n)
    goals = [pmap.goal_cells[k] for k in goal_order.tolist()]   # POGEMA shuffles in place
    sequences = []
    for i in range(n):
        gen = np.random.default_rng(agent_seeds[i])
        cur = firsts[i]
        seq = [cur]
        total = abs(starts[i][0] - cur[0]) + abs(starts[i][1] - cur[1])
        while total < max_episode_steps:
            shifted = (cur[0] + obs_radius, cur[1] + obs_radius)   # POGEMA's padded-cell check
            new = goals[int(gen.choice(len(goals), 1)[0])]
            while new == shifted:
                new = goals[int(gen.choice(len(goals), 1)[0])]
            total += abs(cur[0] - new[0]) + abs(cur[1] - new[1])
            seq.append(new)
            cur = new
        sequences.append(seq)
    return starts, sequences


def pogema_one_shot(pmap: PogemaMap, num_agents: int, seed: int, *, name: str | None = None
                    ) -> Instance:
    """POGEMA 1.4.0's one-shot draw for ``seed`` as an :class:`Instance` (each agent's one goal
    of :func:`pogema_instance` with ``lifelong=False``); named ``pogema-{seed}`` unless given."""
    starts, seqs = pogema_instance(pmap, num_agents, seed, lifelong=False)
    grid = pmap.grid
    return Instance(grid, grid.cell_ids(np.array(starts)),
                    grid.cell_ids(np.array([q[0] for q in seqs])),
                    name=f"pogema-{seed}" if name is None else name)
