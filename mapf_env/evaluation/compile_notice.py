"""Say what a long warm-up is doing: numba compiles the kernels on the first run after an install.

``with compiling_notice():`` around a warm-up prints ``compiling kernels, first run only ...``
to stderr when numba's on-disk cache of the package's kernels is empty (a fresh install or a new
``NUMBA_CACHE_DIR``), and while the block runs a line every ``interval`` seconds (default 5), so
no command is silent for longer than that: numba holds the GIL only in short stretches, so the
printing thread runs during compilation. A block that ends before the first interval prints only
the first line (nothing at all when the cache is warm).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

FIRST_RUN = "compiling kernels, first run only (numba caches them; later runs start in seconds)"


def _cached(dispatcher: object) -> bool | None:
    """Whether numba has an on-disk cache index for ``dispatcher`` (None: cannot tell)."""
    try:
        index = dispatcher._cache._cache_file._index_path  # type: ignore[attr-defined]
    except AttributeError:
        return None
    return os.path.exists(index)


def cache_is_cold(planners: bool = True) -> bool:
    """True when the step kernel of the env and (with ``planners``) the SIPP search of the
    planners have no cache files yet (both are compiled by every planner warm-up; a PIBT-only
    user never compiles SIPP, so a warm-up of one-step policies asks about the env's kernel
    alone)."""
    from mapf_env.envs import kernels

    states = [_cached(kernels.step_kernel)]
    if planners:
        from mapf_env.planners import sipp

        states.append(_cached(sipp.sipp_search))
    return any(state is False for state in states)


@contextmanager
def compiling_notice(stream: TextIO | None = None, *, interval: float = 5.0,
                     cold: bool | None = None, label: str = "warming up") -> Iterator[None]:
    """Announce a cold cache, then a heartbeat line every ``interval`` s until the block ends."""
    out = sys.stderr if stream is None else stream
    if cold is None:
        cold = cache_is_cold()
    if cold:
        print(FIRST_RUN + " ...", file=out, flush=True)
    done = threading.Event()
    start = time.perf_counter()

    def beat() -> None:
        while not done.wait(interval):
            what = "compiling kernels" if cold else label
            print(f"  ... {what}: {time.perf_counter() - start:.0f} s", file=out, flush=True)

    thread = threading.Thread(target=beat, name="mapf-compile-notice", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        if cold:
            print(f"kernels compiled and cached ({time.perf_counter() - start:.0f} s)", file=out,
                  flush=True)
