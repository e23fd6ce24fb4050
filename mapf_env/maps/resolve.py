"""Turn a map / scenario *spec* (object, path, or name) into a GridMap / Scenario.

Order for a string spec: an existing file path; a file of that name in the data folders
(:func:`mapf_env.datasets.find_file`); for maps, a built-in generator name
(:func:`mapf_env.maps.generators.builtin_map`). A spec that names nothing raises
:class:`~mapf_env.errors.MapNotFoundError` / :class:`~mapf_env.errors.ScenarioNotFoundError`
(both also ``FileNotFoundError``).
"""

from __future__ import annotations

import os
from pathlib import Path

from mapf_env.core.grid import GridMap
from mapf_env.core.scenario import Scenario
from mapf_env.errors import MapNotFoundError, ScenarioNotFoundError
from mapf_env.maps import movingai


def _find_data_file(name: str, suffix: str) -> Path | None:
    from mapf_env.datasets import find_file

    return find_file(name if name.endswith(suffix) else name + suffix)


def _builtin_map(name: str) -> GridMap | None:
    from mapf_env.maps.generators import builtin_map

    return builtin_map(name)


def load_map(spec: str | os.PathLike) -> GridMap:
    """Read a ``.map`` file, or resolve a benchmark / built-in map name."""
    path = Path(spec)
    if path.is_file():
        return movingai.load_map(path)
    name = str(spec)
    found = _find_data_file(name, ".map")
    if found is not None:
        return movingai.load_map(found)
    grid = _builtin_map(name.removesuffix(".map"))
    if grid is not None:
        return grid
    raise MapNotFoundError(
        "no such file: expected an existing .map file, a map in the data folder (MAPF_ENV_DATA; `mapf-env "
        "download NAME` fetches the benchmark), or a built-in map name such as "
        "'warehouse-10-20-10-2-1' or 'empty-32-32', found none", path=name)


def load_scenario(spec: str | os.PathLike) -> Scenario:
    """Read a ``.scen`` file, or resolve a benchmark scenario name from the data folder."""
    path = Path(spec)
    if path.is_file():
        return movingai.load_scenario(path)
    found = _find_data_file(str(spec), ".scen")
    if found is not None:
        return movingai.load_scenario(found)
    raise ScenarioNotFoundError(
        "no such file: expected an existing .scen file or a scenario in the data folder (MAPF_ENV_DATA; "
        "`mapf-env download NAME` fetches the benchmark), found none", path=str(spec))


def resolve_map(spec: GridMap | str | os.PathLike) -> GridMap:
    """A GridMap from a GridMap, a path or a name."""
    return spec if isinstance(spec, GridMap) else load_map(spec)


def resolve_scenario(spec: Scenario | str | os.PathLike | None) -> Scenario | None:
    """A Scenario from a Scenario, a path or a name; None stays None."""
    if spec is None or isinstance(spec, Scenario):
        return spec
    return load_scenario(spec)
