"""Maps and scenarios: MovingAI I/O, map and scenario generators, and name resolution.

``load_map`` / ``load_scenario`` accept a path, or a bare benchmark name (``"warehouse-10-20-10-2-1"``,
``"warehouse-10-20-10-2-1-even-1"``) that is looked up in the data folder (``MAPF_ENV_DATA``, else
the user cache of :mod:`mapf_env.datasets`); map names of the built-in generators work without any
file.
"""

from mapf_env.maps.generators import WarehouseSpec, builtin_map, empty, random_map, warehouse
from mapf_env.maps.movingai import (
    format_map,
    format_scenario,
    parse_map,
    parse_scenario,
    write_map,
    write_scenario,
)
from mapf_env.maps.octile import octile_distances, octile_lengths
from mapf_env.maps.resolve import load_map, load_scenario, resolve_map, resolve_scenario
from mapf_env.maps.scenarios import generate as generate_scenario
from mapf_env.maps.scenarios import generate_instance, largest_component_cells
from mapf_env.maps.taskfile import TaskSet, format_tasks, load_tasks, parse_tasks, write_tasks

__all__ = [
    "TaskSet",
    "WarehouseSpec",
    "builtin_map",
    "empty",
    "format_map",
    "format_scenario",
    "format_tasks",
    "generate_instance",
    "generate_scenario",
    "largest_component_cells",
    "load_map",
    "load_scenario",
    "load_tasks",
    "octile_distances",
    "octile_lengths",
    "parse_map",
    "parse_scenario",
    "parse_tasks",
    "random_map",
    "resolve_map",
    "resolve_scenario",
    "warehouse",
    "write_map",
    "write_scenario",
    "write_tasks",
]
