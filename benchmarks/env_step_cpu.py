"""CPU time per ``env.step`` of two checkouts side by side (regression check on a busy machine).

Wall-clock throughput (``benchmarks/env_throughput.py``) swings by 2x on a shared machine; the
process CPU time of a step (``time.process_time``) is far less disturbed by other processes.
For each checkout (this one, and ``--baseline`` folders) and each N this runs a subprocess that
steps the PettingZoo env on warehouse-10-20-10-2-1 with the first N agents of even-1 (random
actions drawn before timing, 50 untimed warm-up steps, observations on), ``--batches`` batches
of 200 steps, and reports the smallest and the median batch's CPU microseconds per step.
Checkouts alternate ``--rounds`` times; the table shows the minimum over rounds of each figure.

    python benchmarks/env_step_cpu.py --baseline /tmp/base_checkout --agents 10 100 400
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
import numpy as np
import mapf_env
n, batches = int(sys.argv[1]), int(sys.argv[2])
env = mapf_env.parallel_env("warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1",
                            num_agents=n, max_cycles=10**7)
env.reset(seed=0)
rng = np.random.default_rng(0)
acts = [dict(zip(env.agents, rng.integers(0, 5, n).tolist())) for _ in range(200)]
for a in acts[:50]:
    env.step(a)
ts = []
for _ in range(batches):
    t = time.process_time()
    for a in acts:
        env.step(a)
    ts.append((time.process_time() - t) / len(acts) * 1e6)
ts.sort()
print(json.dumps({"min": ts[0], "median": ts[len(ts) // 2]}))
"""


def measure(checkout: Path, n: int, batches: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    out = subprocess.run([sys.executable, "-c", CHILD, str(n), str(batches)], env=env,
                         cwd=str(checkout), capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", action="append", default=[], help="another checkout")
    parser.add_argument("--agents", type=int, nargs="+", default=[10, 100, 400])
    parser.add_argument("--batches", type=int, default=15)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args(argv)
    checkouts = [Path(b).resolve() for b in args.baseline] + [REPO]
    best: dict = {}
    for _ in range(args.rounds):
        for n in args.agents:
            for c in checkouts:
                r = measure(c, n, args.batches)
                cur = best.setdefault((str(c), n), {"min": r["min"], "median": r["median"]})
                cur["min"] = min(cur["min"], r["min"])
                cur["median"] = min(cur["median"], r["median"])
    print("CPU us per env.step (PettingZoo, observations on), min over rounds of "
          "[smallest batch / median batch]\n")
    print("| N | " + " | ".join(str(c) for c in checkouts) + " |")
    print("|---|" + "---|" * len(checkouts))
    for n in args.agents:
        cells = [f"{best[(str(c), n)]['min']:.1f} / {best[(str(c), n)]['median']:.1f}"
                 for c in checkouts]
        print(f"| {n} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
