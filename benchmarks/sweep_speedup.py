"""Sweep speed-up: the same 40-cell sweep in this process, on 1 worker and on 2 worker processes.

The grid: the generated warehouse-10-20-10-2-1, a generated scenario per cell (seeds 0-9), 10,
20, 30 and 40 robots, PBS with a fresh plan every step (``max_cycles`` 256): 40 cells of about
0.3-1 s each on an idle core. Modes:

* ``serial``: ``workers=0``, the cells one after the other in this process, after an untimed
  warm-up (numba's kernels loaded) - the baseline;
* ``1 worker`` / ``2 workers``: ``workers=1`` / ``2`` worker processes started the default way
  (on Linux forked from this process, which has warmed up like the serial baseline), timed
  from the call, so starting the workers is included;
* ``2 spawned``: 2 workers with ``start_method="spawn"`` (fresh interpreters that import the
  package and warm up themselves, the only way before fork became the default on Linux).

Every mode writes a fresh table (nothing resumes). Rounds run the modes in rotating order so a
busy phase of a shared machine hits each; the table shows each mode's median wall time and its
ratio to the serial median, and every run. After each round a control (the same pure-Python
work on 2 processes and on 1) says how much of a second core the machine had to give.

    python benchmarks/sweep_speedup.py              # 2 rounds
    python benchmarks/sweep_speedup.py --rounds 3 --ray   # adds a 2-actor local Ray run
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

from mapf_env.evaluation.sweep import SweepConfig, cells, prepare_cell, run_sweep

CONFIG = SweepConfig(name="speedup", maps=("warehouse-10-20-10-2-1",), scenarios=("generated",),
                     agents=(10, 20, 30, 40), policies=("pbs",), seeds=tuple(range(10)),
                     max_cycles=256, cell_time_limit=300.0)


def _spin(n: int) -> int:
    total = 0
    for i in range(n):
        total += i
    return total


def cpu_control(work: int = 4_000_000) -> float:
    """How much parallel capacity the machine has right now: the time of 4 equal pure-Python
    tasks on 2 processes over their time on 1 (0.5: two free cores; 1.0: none)."""
    import multiprocessing as mp

    times = []
    for n in (1, 2):
        with mp.get_context("spawn").Pool(n) as pool:
            pool.map(_spin, [1000] * n)
            start = time.perf_counter()
            pool.map(_spin, [work] * 4)
            times.append(time.perf_counter() - start)
    return times[1] / times[0]


def run_mode(mode: str) -> float:
    workers = {"serial": 0, "1 worker": 1, "2 workers": 2, "2 spawned": 2, "ray 2": 2}[mode]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        records = run_sweep(CONFIG, out, workers=workers,
                            ray="local" if mode.startswith("ray") else None, progress=False,
                            start_method="spawn" if mode == "2 spawned" else None)
        wall = time.perf_counter() - start
    assert len(records) == 40 and all(r.success for r in records), [r.aborted for r in records]
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--ray", action="store_true", help="also time 2 actors on a local Ray")
    args = ap.parse_args()
    assert len(cells(CONFIG)) == 40
    prepare_cell(CONFIG, cells(CONFIG)[0])   # the serial baseline's warm-up, untimed
    modes = ["serial", "2 workers", "1 worker", "2 spawned"] + (["ray 2"] if args.ray else [])
    times: dict[str, list[float]] = {m: [] for m in modes}
    controls = []
    for r in range(args.rounds):
        order = modes[r % len(modes):] + modes[: r % len(modes)]
        for mode in order:
            times[mode].append(run_mode(mode))
            print(f"round {r + 1} {mode}: {times[mode][-1]:.1f} s", flush=True)
        controls.append(cpu_control())
        print(f"round {r + 1} cpu control (2 procs / 1 proc): {controls[-1]:.2f}", flush=True)
    base = statistics.median(times["serial"])
    print(f"\n40 cells, {os.cpu_count()} CPUs; median of {args.rounds} rounds; cpu control "
          f"(4 pure-Python tasks, 2 processes / 1; 0.50 = two free cores) per round: "
          + ", ".join(f"{c:.2f}" for c in controls))
    print("| mode | median wall s | / serial | runs |")
    print("|---|---|---|---|")
    for mode in modes:
        med = statistics.median(times[mode])
        runs = ", ".join(f"{t:.1f}" for t in times[mode])
        print(f"| {mode} | {med:.1f} | {med / base:.2f}x | {runs} |")


if __name__ == "__main__":
    main()
