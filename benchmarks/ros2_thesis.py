"""The thesis's experiment end to end over DDS (sim + controller + planner as three processes)
next to ``mapf-env bench thesis`` (the same experiment in one process): SOC and step counts.

For every scenario and robot count (the thesis's bucket selection) it runs

* ``run_thesis`` (what ``mapf-env bench thesis`` runs) with the planner, in this process;
* a ``mapf-env ros2 sim`` process (``--agents N --buckets 0-(ceil(N/10)-1)``) and a
  ``mapf-env ros2 controller`` process against one ``mapf-env ros2 planner`` process kept for the
  whole run (loopback, a domain of its own),

and prints both runs' sum of costs, makespan and steps, and whether they are equal.

Run: ``python benchmarks/ros2_thesis.py [--scen even-1,...] [--agents 10,30,...] [--planner pbs]``
(default: even-1..5, 10..100 robots, PBS, 60 s per call, 512 steps at most). Needs the ros2 extra.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mapf_env.evaluation import read_json  # noqa: E402
from mapf_env.evaluation.thesis import (  # noqa: E402
    THESIS_AGENT_COUNTS,
    THESIS_MAP,
    THESIS_SCENARIOS,
    run_thesis,
)


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _node(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mapf_env", "ros2", *args], cwd=REPO,
                            env=_env(), stdout=log.open("wb"), stderr=subprocess.STDOUT)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def ros2_episode(scen: str, n: int, domain: int, work: Path, max_cycles: int,
                 time_limit: float) -> dict:
    buckets = f"0-{math.ceil(n / 10) - 1}"
    out = work / f"{Path(scen).stem}_{n}"
    sim = _node(["sim", "--map", THESIS_MAP, "--scen", scen, "--agents", str(n), "--buckets",
                 buckets, "--max-cycles", str(max_cycles), "--domain-id", str(domain),
                 "--log-level", "WARNING"], work / f"sim_{Path(scen).stem}_{n}.log")
    try:
        start = time.perf_counter()
        ctl = subprocess.run([sys.executable, "-m", "mapf_env", "ros2", "controller", "--out",
                              str(out), "--max-cycles", str(max_cycles), "--domain-id",
                              str(domain), "--time-limit", str(time_limit), "--log-level",
                              "WARNING", "--scenario-label", Path(scen).stem],
                             cwd=REPO, env=_env(), capture_output=True, text=True, timeout=3600)
        wall = time.perf_counter() - start
        if ctl.returncode != 0:
            return {"error": ctl.stderr[-500:]}
        sim.wait(timeout=60)
    finally:
        _stop(sim)
    (record,) = read_json(out / "episode.json")
    return {"soc": record.sum_of_costs, "makespan": record.makespan, "steps": record.num_steps,
            "success": record.success, "wall_s": wall}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scen", default=",".join(THESIS_SCENARIOS))
    p.add_argument("--agents", default=",".join(map(str, THESIS_AGENT_COUNTS)))
    p.add_argument("--planner", default="pbs")
    p.add_argument("--time-limit", type=float, default=60.0)
    p.add_argument("--max-cycles", type=int, default=512)
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = p.parse_args()
    # SIGTERM runs the finally blocks below, which stop the node processes
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    scens = [s for s in args.scen.split(",") if s]
    counts = [int(a) for a in args.agents.split(",") if a]

    start = time.perf_counter()
    local = run_thesis(map=THESIS_MAP, scenarios=scens, agent_counts=counts,
                       planners=[args.planner], time_limit=args.time_limit,
                       max_cycles=args.max_cycles, progress=False)
    local_s = time.perf_counter() - start
    by_key = {(r.scenario, r.num_agents): r for r in local}

    domain = 200 + os.getpid() % 30   # tests use 100..199
    work = Path(tempfile.mkdtemp(prefix="ros2_thesis_"))
    planner_log = work / "planner.log"
    planner = _node(["planner", "--planner", args.planner, "--time-limit", str(args.time_limit),
                     "--domain-id", str(domain)], planner_log)
    rows = []
    try:
        while "waiting for instances" not in planner_log.read_text(errors="replace"):
            if planner.poll() is not None:
                raise SystemExit(f"planner node exited:\n{planner_log.read_text()}")
            time.sleep(0.2)
        for scen in scens:
            for n in counts:
                r = by_key[(Path(scen).stem, n)]
                wire = ros2_episode(scen, n, domain, work, args.max_cycles, args.time_limit)
                rows.append({"scenario": Path(scen).stem, "robots": n, "bench_soc":
                             r.sum_of_costs, "bench_makespan": r.makespan,
                             "bench_steps": r.num_steps, "bench_success": r.success, **{
                                 f"ros2_{k}": v for k, v in wire.items()}})
                print(json.dumps(rows[-1]), flush=True)
    finally:
        _stop(planner)

    print(f"\n{args.planner}, {THESIS_MAP}, buckets protocol, {args.time_limit:g} s per call; "
          f"bench thesis in process {local_s:.0f} s")
    print("| scenario | robots | bench SOC | ROS 2 SOC | bench steps | ROS 2 steps | "
          "bench makespan | ROS 2 makespan | equal | ROS 2 wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    equal = 0
    for row in rows:
        same = all(row.get(f"ros2_{k}") == row[f"bench_{k}"]
                   for k in ("soc", "steps", "makespan", "success"))
        equal += same
        print(f"| {row['scenario']} | {row['robots']} | {row['bench_soc']} | "
              f"{row.get('ros2_soc', 'error')} | {row['bench_steps']} | "
              f"{row.get('ros2_steps', '-')} | {row['bench_makespan']} | "
              f"{row.get('ros2_makespan', '-')} | {'yes' if same else 'NO'} | "
              f"{row.get('ros2_wall_s', float('nan')):.1f} |")
    print(f"\n{equal} of {len(rows)} episodes equal (SOC, steps, makespan, success)")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if equal == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
