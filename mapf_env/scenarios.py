"""Moved to :mod:`mapf_env.maps.scenarios` (also ``mapf_env.maps.generate_scenario`` /
``generate_instance``); this alias goes once no code in the repository imports it."""

from mapf_env.maps.scenarios import (  # noqa: F401
    BUCKET_SIZE,
    KINDS,
    generate,
    generate_instance,
    largest_component_cells,
)
