"""Sweep speed-up: the same 40-cell sweep in this process, on 1 worker and on 2 worker processes.

The grid: the generated warehouse-10-20-10-2-1, a generated scenario per cell (seeds 0-9), 10,
20, 30 and 40 robots, PBS with a fresh plan every step (``max_cycles`` 256): 40 cells of about
0.3-1 s each on an idle core. Modes:

* ``serial``: ``workers=0``, the cells one after the other in this process, after an untimed
  warm-up (numba's kernels loaded) - the baseline;
* ``1 worker`` / ``2 workers``: ``workers=1`` / ``2`` spawned worker processes, timed from the
  call, so worker start-up (imports, warm-up) is included.

Every mode writes a fresh table (nothing resumes). Rounds run the modes in rotating order so a
busy phase of a shared machine hits each; the table shows each mode's median wall time and its
ratio to the serial median, and every run.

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


def run_mode(mode: str) -> float:
    workers = {"serial": 0, "1 worker": 1, "2 workers": 2, "ray 2": 2}[mode]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        records = run_sweep(CONFIG, out, workers=workers,
                            ray="local" if mode.startswith("ray") else None, progress=False)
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
    modes = ["serial", "2 workers", "1 worker"] + (["ray 2"] if args.ray else [])
    times: dict[str, list[float]] = {m: [] for m in modes}
    for r in range(args.rounds):
        order = modes[r % len(modes):] + modes[: r % len(modes)]
        for mode in order:
            times[mode].append(run_mode(mode))
            print(f"round {r + 1} {mode}: {times[mode][-1]:.1f} s", flush=True)
    base = statistics.median(times["serial"])
    print(f"\n40 cells, {os.cpu_count()} CPUs; median of {args.rounds} rounds")
    print("| mode | median wall s | / serial | runs |")
    print("|---|---|---|---|")
    for mode in modes:
        med = statistics.median(times[mode])
        runs = ", ".join(f"{t:.1f}" for t in times[mode])
        print(f"| {mode} | {med:.1f} | {med / base:.2f}x | {runs} |")


if __name__ == "__main__":
    main()
