"""numba kernels of the low-level searches: one module per data structure (see :mod:`mapf_env.planners.astar`)."""
