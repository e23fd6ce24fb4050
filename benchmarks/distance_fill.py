"""Filling distance rows: the table-driven BFS on one thread (the old kernel) against the grid
kernel on one thread and on :func:`~mapf_env.core.distance.fill_threads` threads.

Fills one uint16 row per goal of ``--agents`` agents on ``--map`` (default: 4,000 agents on
warehouse-20-40-10-2-2, the first step of the lifelong scale row), each variant in a fresh
Python process started ``--gap`` seconds after the previous one ended, twice in that process:
``cold`` (fresh memory: what a first step pays on this VM) and ``warm`` (the same rows again).
Prints wall, user and system seconds of each fill.

    python benchmarks/distance_fill.py
    python benchmarks/distance_fill.py --agents 1203 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import mapf_env  # noqa: E402
from mapf_env.core import distance  # noqa: E402

VARIANTS = ("table, 1 thread", "grid, 1 thread", "grid, threads")


def _times() -> tuple[float, float, float]:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return time.perf_counter(), r.ru_utime, r.ru_stime


def run_variant(variant: str, map_name: str, agents: int) -> dict:
    env = mapf_env.parallel_env(map_name, None, num_agents=agents, goals="warehouse",
                                task_mode="lifelong", max_cycles=2, observations=False)
    env.reset(seed=0)
    inst = env.unwrapped.instance()
    goals = np.asarray(inst.goals, dtype=np.int32)
    neighbors = inst.grid.neighbors
    threads = distance.fill_threads() if variant == "grid, threads" else 1
    distance.fill_threads = lambda: threads  # type: ignore[assignment]
    warm = distance.DistanceRows(neighbors, 2)           # compile / load the kernels
    if variant.startswith("table"):
        warm._grid = None
    warm.assign(goals[:2])
    rows = distance.DistanceRows(neighbors, agents)
    if variant.startswith("table"):
        rows._grid = None
    out = {"variant": variant, "threads": threads, "rows": agents, "cells": inst.grid.num_cells,
           "mib": rows.nbytes / 2**20, "load": os.getloadavg()[0]}
    for label in ("cold", "warm"):
        rows.sources[:] = -1
        w0, u0, s0 = _times()
        rows.assign(goals)
        w1, u1, s1 = _times()
        out[label] = (w1 - w0, u1 - u0, s1 - s0)
    return out


def main(argv: list[str] | None = None) -> int:
    if argv is None and len(sys.argv) == 5 and sys.argv[1] == "--one":
        print(json.dumps(run_variant(sys.argv[2], sys.argv[3], int(sys.argv[4]))))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", default="warehouse-20-40-10-2-2")
    parser.add_argument("--agents", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--gap", type=float, default=8.0)
    args = parser.parse_args(argv)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| variant | threads | rows | MiB | cold wall s | cold user s | cold sys s "
          "| warm wall s | warm user s | warm sys s | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for _ in range(args.repeats):
        for variant in VARIANTS:
            time.sleep(args.gap)
            cmd = [sys.executable, __file__, "--one", variant, args.map, str(args.agents)]
            r = json.loads(subprocess.run(cmd, check=True, capture_output=True,
                                          text=True).stdout.strip().splitlines()[-1])
            cold, warm = r["cold"], r["warm"]
            print(f"| {r['variant']} | {r['threads']} | {r['rows']} | {r['mib']:.0f} | "
                  f"{cold[0]:.3f} | {cold[1]:.3f} | {cold[2]:.3f} | {warm[0]:.3f} | "
                  f"{warm[1]:.3f} | {warm[2]:.3f} | {r['load']:.2f} |", flush=True)
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
