"""Issue 13's low-level changes side by side: the code before (a ``git archive`` of the commit
before the split) and this checkout, each in its own process, interleaved, on the same instances.

Changed between the two: the space-time A* split into ``planners/kernels/`` (kernel code as it
was), SIPP, octile tables and earliest arrivals on the shared ``core/heap.py``, SIPP resumable
under the ``Deadline`` scheme (chunks of 1024 expansions instead of an in-kernel clock). Node
counts and sums of costs must be equal; times are CPU seconds of the solving process
(``time.process_time``: the machine is shared, and other processes' load inflates wall time),
the median of ``--repeats`` solves after a warm-up, the best over ``--rounds``. Prints one table.

    git archive 123744e mapf_env | tar -x -C /tmp/house_old
    python benchmarks/lowlevel_split.py --old /tmp/house_old --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

WORKER = r"""
import json, statistics, sys, time
import numpy as np
from mapf_env.maps import load_map, load_scenario
from mapf_env.maps.octile import octile_lengths
from mapf_env.planners import make_planner
data, cases, repeats = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
grid = load_map(f"{data}/maps/warehouse-10-20-10-2-1.map")
out = []
for planner, scen, n in cases:
    sc = load_scenario(f"{data}/scen-even/warehouse-10-20-10-2-1-{scen}.scen")
    inst = sc.instance(grid, num_agents=n)
    p = make_planner(planner)
    p.solve(sc.instance(grid, num_agents=5), time_limit=60.0)   # compile / load the cache
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        r = p.solve(inst, time_limit=60.0, seed=0)
        times.append(time.process_time() - t0)
    s = r.stats
    out.append([planner, scen, n, r.status, s.sum_of_costs, s.hl_expanded, s.ll_expanded,
                statistics.median(times)])
starts = sc.starts[:, 0] * grid.width + sc.starts[:, 1]
goals = sc.goals[:, 0] * grid.width + sc.goals[:, 1]
octile_lengths(grid, starts[:10], goals[:10])
times = []
for _ in range(repeats):
    t0 = time.process_time()
    lengths = octile_lengths(grid, starts, goals)
    times.append(time.process_time() - t0)
out.append(["octile", scen, len(starts), "ok", round(float(lengths.sum()), 6), 0, 0,
            statistics.median(times)])
print(json.dumps(out))
"""


def run(tree: Path, data: str, cases: list, repeats: int) -> list:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", WORKER, data, json.dumps(cases), str(repeats)],
                         env=env, capture_output=True, text=True, check=True, cwd=str(tree))
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, required=True, help="folder holding the old mapf_env")
    parser.add_argument("--data", default=os.environ.get("MAPF_ENV_DATA",
                                                         str(REPO.parent / "shared" / "movingai")))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=2, help="old/new alternations")
    args = parser.parse_args()
    cases = [["pbs", "even-1", 100], ["pbs", "even-2", 100], ["pp", "even-1", 100],
             ["cbs", "even-1", 30], ["cbs", "even-1", 50]]
    best: dict[str, list] = {}
    for _ in range(args.rounds):
        for label, tree in (("before", args.old), ("after", REPO)):
            rows = run(tree, args.data, cases, args.repeats)
            if label in best:
                for old, new in zip(best[label], rows, strict=True):
                    old[-1] = min(old[-1], new[-1])
            else:
                best[label] = rows
    print(f"{'case':<22} {'status':<8} {'SOC':>10} {'HL exp':>7} {'LL exp':>9} "
          f"{'before cpu s':>12} {'after cpu s':>11} {'after/before':>12}")
    for b, a in zip(best["before"], best["after"], strict=True):
        same = b[3:7] == a[3:7]
        name = f"{a[0]} {a[1]} n={a[2]}"
        print(f"{name:<22} {a[3]:<8} {a[4]:>10} {a[5]:>7} {a[6]:>9} {b[7]:>12.4f} {a[7]:>11.4f} "
              f"{a[7] / b[7]:>11.2f}x" + ("" if same else "  DIFFERENT: " + str(b[3:7])))


if __name__ == "__main__":
    main()
