"""Scenario generation following the MovingAI MAPF benchmark's rules.

Both kinds draw every agent inside the largest 4-connected component of free cells (with no
corner cutting, the 8-connected octile graph has the same components), so every goal is reachable
from every start. Starts are pairwise distinct and goals are pairwise distinct; one agent's start
may be another's goal, and an agent may start on its own goal, as in the benchmark files.

* ``kind="random"``: starts drawn uniformly without replacement, goals drawn uniformly without
  replacement, independently of the starts.
* ``kind="even"``: (start, goal) pairs drawn uniformly and kept while their bucket has fewer than
  ``bucket_size`` (10) agents and the start and goal are still unused; rows keep acceptance order,
  so "the first k rows" mixes buckets like the benchmark files do.

For both, ``optimal_lengths`` is the octile distance (8-connected, diagonal ``sqrt(2)``, no
corner cutting; see :mod:`mapf_env.maps.octile`) rounded to the 8 decimals a ``.scen`` file
prints, and ``buckets = floor(length / 4)``: bucket ``b`` holds lengths in ``[4b, 4b + 4)``.
Everything random comes from ``numpy.random.default_rng(seed)``, so a seed fixes the scenario.
Generated scenarios are written with :func:`mapf_env.maps.write_scenario`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mapf_env.core.grid import GridMap
from mapf_env.core.instance import Instance
from mapf_env.core.scenario import Scenario
from mapf_env.errors import ScenarioError
from mapf_env.maps.octile import (
    OCTILE_COSTS,
    AStarBuffers,
    astar_one,
    octile_lengths,
    octile_neighbors,
)

KINDS = ("random", "even")

#: Agents per bucket in the benchmark's "even" scenarios.
BUCKET_SIZE = 10


def generate(grid: GridMap, num_agents: int, kind: str = "random",
             seed: int | np.random.Generator | None = None, *, bucket_size: int = BUCKET_SIZE,
             max_attempts: int | None = None, name: str | None = None) -> Scenario:
    """A generated scenario of ``num_agents`` agents on ``grid``.

    Args:
        grid: the map.
        num_agents: number of agent rows (>= 1).
        kind: ``"random"`` or ``"even"`` (see the module docstring).
        seed: seed (or Generator) for ``numpy.random.default_rng``; None draws fresh entropy.
        bucket_size: agents per bucket for ``"even"``.
        max_attempts: ``"even"`` only: how many (start, goal) pairs to draw before giving up;
            default ``max(200_000, 2_000 * num_agents)``.
        name: the scenario's name; default ``<map>-<kind>[-s<seed>]``.

    Returns:
        A :class:`Scenario` whose ``map_name`` is ``grid.name + ".map"``.

    Raises:
        ScenarioError: unknown kind, a bad count, more agents than the component's cells, or
            (even) buckets that cannot be filled within ``max_attempts`` draws.
    """
    if kind not in KINDS:
        raise ScenarioError(f"expected a scenario kind in {KINDS}, found {kind!r}")
    num_agents = _check_count("num_agents", num_agents)
    cells = largest_component_cells(grid)
    if num_agents > cells.size:
        raise ScenarioError(
            f"expected at most {cells.size} agents (the free cells of the largest connected "
            f"component of {grid.name or 'the map'}), found a request for {num_agents}")
    rng = np.random.default_rng(seed)
    if kind == "random":
        starts, goals = _random_pairs(cells, num_agents, rng)
        lengths = octile_lengths(grid, starts, goals)
    else:
        bucket_size = _check_count("bucket_size", bucket_size)
        attempts = (max(200_000, 2_000 * num_agents) if max_attempts is None
                    else _check_count("max_attempts", max_attempts))
        starts, goals, lengths = _even_pairs(grid, cells, num_agents, bucket_size, attempts, rng)
    buckets = np.floor(lengths / 4.0).astype(np.int32)
    map_stem = grid.name or "map"
    if name is None:
        name = f"{map_stem}-{kind}" + ("" if seed is None or isinstance(seed, np.random.Generator)
                                       else f"-s{seed}")
    return Scenario(
        buckets=buckets,
        starts=grid.coords(starts),
        goals=grid.coords(goals),
        optimal_lengths=np.round(lengths, 8),
        map_name=map_stem + ".map",
        width=grid.width,
        height=grid.height,
        name=name,
    )


def generate_instance(grid: GridMap, num_agents: int, kind: str = "random",
                      seed: int | np.random.Generator | None = None) -> Instance:
    """The instance of ``generate(grid, num_agents, kind, seed).instance(grid)``, faster.

    The same draws from the same RNG, so the same starts and goals (and the RNG ends in the same
    state); for ``kind="random"`` the octile lengths, which only the scenario's bucket column
    needs, are not computed. This is what the env calls on every reset with ``scen=None``.
    """
    if kind != "random":
        return generate(grid, num_agents, kind, seed).instance(grid)
    num_agents = _check_count("num_agents", num_agents)
    cells = largest_component_cells(grid)
    if num_agents > cells.size:
        return generate(grid, num_agents, kind, seed).instance(grid)  # raises the usual error
    starts, goals = _random_pairs(cells, num_agents, np.random.default_rng(seed))
    name = f"{grid.name or 'map'}-{kind}" + ("" if seed is None or isinstance(
        seed, np.random.Generator) else f"-s{seed}")
    return Instance(grid, starts.astype(np.int32), goals.astype(np.int32),
                    name=f"{name}[n={num_agents}]")


def _random_pairs(cells: np.ndarray, num_agents: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    starts = rng.choice(cells, size=num_agents, replace=False).astype(np.int64)
    goals = rng.choice(cells, size=num_agents, replace=False).astype(np.int64)
    return starts, goals


def largest_component_cells(grid: GridMap) -> np.ndarray:
    """Flat ids (ascending, int64) of the largest 4-connected free component (ties: lowest label).

    Raises:
        ScenarioError: the map has no free cell.
    """
    labels = grid.components()
    free = labels >= 0
    if not free.any():
        raise ScenarioError(f"expected a map with free cells, found none in {grid.name or 'the map'}")
    largest = int(np.argmax(np.bincount(labels[free])))
    return np.flatnonzero(labels == largest).astype(np.int64)


def _check_count(label: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ScenarioError(f"expected an integer {label}, found {value!r}")
    if value < 1:
        raise ScenarioError(f"expected {label} >= 1, found {value}")
    return int(value)


def _even_pairs(grid: GridMap, cells: np.ndarray, num_agents: int, bucket_size: int,
                attempts: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    neighbors8 = octile_neighbors(grid)
    buf = AStarBuffers(grid.num_cells)
    used_start = np.zeros(grid.num_cells, np.bool_)
    used_goal = np.zeros(grid.num_cells, np.bool_)
    # No path on the component is longer than sqrt(2) per cell, which bounds the bucket index.
    counts = np.zeros(int(np.sqrt(2.0) * cells.size / 4.0) + 2, np.int64)
    out = np.empty((3, num_agents), np.float64)
    accepted = 0
    drawn = 0
    chunk = max(1024, 4 * num_agents)
    while accepted < num_agents and drawn < attempts:
        size = min(chunk, attempts - drawn)
        cand_s = cells[rng.integers(0, cells.size, size=size)]
        cand_g = cells[rng.integers(0, cells.size, size=size)]
        accepted = _accept_even(neighbors8, OCTILE_COSTS, grid.width, cand_s, cand_g, used_start,
                                used_goal, counts, bucket_size, out, accepted, drawn, buf.g,
                                buf.tag, buf.keys, buf.items)
        drawn += size
    if accepted < num_agents:
        filled = int((counts >= bucket_size).sum())
        raise ScenarioError(
            f"expected {num_agents} agents in buckets of {bucket_size} on {grid.name or 'the map'}, "
            f"found only {accepted} after {drawn} random (start, goal) draws ({filled} buckets "
            f"full); the map's path lengths allow few buckets, so ask for fewer agents, raise "
            f"max_attempts, or use kind='random'")
    return out[0].astype(np.int64), out[1].astype(np.int64), out[2].copy()


@nb.njit(cache=True, nogil=True)
def _accept_even(neighbors8: np.ndarray, costs: np.ndarray, width: int, cand_s: np.ndarray,
                 cand_g: np.ndarray, used_start: np.ndarray, used_goal: np.ndarray,
                 counts: np.ndarray, bucket_size: int, out: np.ndarray, accepted: int,
                 query_base: int, g: np.ndarray, tag: np.ndarray, keys: np.ndarray,
                 items: np.ndarray) -> int:
    """Accept candidate pairs in order into non-full buckets; returns the new accepted count."""
    target = out.shape[1]
    for k in range(cand_s.shape[0]):
        if accepted == target:
            break
        s = cand_s[k]
        t = cand_g[k]
        if used_start[s] or used_goal[t]:
            continue
        length = astar_one(neighbors8, costs, width, s, t, query_base + k, g, tag, keys, items)
        bucket = int(np.floor(length / 4.0))
        if counts[bucket] >= bucket_size:
            continue
        counts[bucket] += 1
        used_start[s] = True
        used_goal[t] = True
        out[0, accepted] = s
        out[1, accepted] = t
        out[2, accepted] = length
        accepted += 1
    return accepted


__all__ = ["BUCKET_SIZE", "KINDS", "generate", "generate_instance", "largest_component_cells"]
