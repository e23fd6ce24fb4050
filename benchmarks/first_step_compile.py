"""Compile time of a fresh install's first observed PettingZoo step (the RL path).

``benchmarks/compile_time.py`` measures the demo, which never builds observations. This one
makes ``parallel_env("warehouse-10-20-10-2-1", num_agents=20)``, resets it (observations on)
and takes one step, with a listener on numba's ``numba:compile`` events, and prints the wall
seconds of the reset and of the step, the total compile seconds and the kernels that compiled
longest (each kernel's own time, its callees' compiles subtracted).

Point it at an empty numba cache, or it measures cache loading; compare two trees back to back,
in rotation, on a shared machine::

    NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/first_step_compile.py
    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=/path/to/other/tree python benchmarks/first_step_compile.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from numba.core import event

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compile_time import _Listener, _own  # noqa: E402  (the demo's compile-time listener)


def main() -> None:
    event.register("numba:compile", _Listener())
    import mapf_env

    start = time.perf_counter()
    env = mapf_env.parallel_env("warehouse-10-20-10-2-1", num_agents=20, max_cycles=50)
    env.reset(seed=0)
    reset = time.perf_counter()
    env.step({agent: 1 for agent in env.agents})
    step = time.perf_counter()
    top = sorted(_own.items(), key=lambda kv: -kv[1])[:6]
    print(f"env + reset {reset - start:.1f} s, first step {step - reset:.1f} s; numba compiled "
          f"for {sum(_own.values()):.1f} s; longest: "
          + ", ".join(f"{name} {secs:.2f}" for name, secs in top))


if __name__ == "__main__":
    main()
