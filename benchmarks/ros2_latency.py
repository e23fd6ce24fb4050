"""Round trip through the ROS 2 planner node, minus the planner's own runtime (issue 15's target:
median <= 5 ms at 100 robots on warehouse-10-20-10-2-1, buckets 0-9).

The instances are those of a real episode: the thesis's experiment run in one process with a PBS
expert (``--scen``, buckets ``0..ceil(N/10)-1``), one instance per step. Each is then

* sent to a planner node in another process (first pass, nothing else runs here meanwhile) (``mapf-env ros2 planner``, loopback, its own
  domain) as a ``MAPFInstance``; the time from just before encoding it to the decoded
  ``MAPFSolution`` minus the ``StatisticInfo.runtime`` the planner reports is the transport
  overhead;
* solved in this process by the same planner (the baseline: ``solve`` wall time minus its own
  ``stats.runtime_s``, what the in-process expert pays outside the search);
* pushed through the codec and conversions alone, in this process (the split of the overhead).

Run: ``python benchmarks/ros2_latency.py [--agents 100] [--scen ...even-1] [--repeat 3]``.
Needs the ros2 extra. Warm-up: each instance once before the timed repeats (numba compilation,
distance tables and DDS discovery stay out).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

import mapf_env  # noqa: E402
from mapf_env.evaluation import run_episode  # noqa: E402
from mapf_env.evaluation.runner import selection_kwargs  # noqa: E402
from mapf_env.planners import make_planner  # noqa: E402
from mapf_env.policies import ExpertPolicy  # noqa: E402
from mapf_env.ros2 import cdr, convert  # noqa: E402
from mapf_env.ros2 import messages as m  # noqa: E402
from mapf_env.ros2.client import PlannerClient, default_instance_message  # noqa: E402
from mapf_env.ros2.dds import Node  # noqa: E402


def episode_instances(map_name: str, scen: str, agents: int, planner: str) -> list:
    """The instance of every step of one in-process episode (the expert's calls)."""
    seen = []

    class Recording:
        def __init__(self, inner):
            self.inner, self.name = inner, inner.name

        def solve(self, instance, **kw):
            seen.append(instance)
            return self.inner.solve(instance, **kw)

    env = mapf_env.parallel_env(map_name, scen, max_cycles=512,
                                **selection_kwargs("buckets", agents))
    try:
        run_episode(env, ExpertPolicy(Recording(make_planner(planner)), time_limit=60.0))
    finally:
        env.close()
    return seen


def codec_split(instance, planner) -> dict[str, float]:
    """Seconds of each conversion step for one instance, in this process."""
    out = {}
    t0 = time.perf_counter()
    msg = default_instance_message(instance, 1, 0)
    payload = cdr.encode(msg)
    t1 = time.perf_counter()
    decoded = convert.instance_of_message(cdr.decode(m.MAPFInstance, payload))
    t2 = time.perf_counter()
    result = planner.solve(decoded.instance, time_limit=60.0)
    t3 = time.perf_counter()
    answer = cdr.encode(convert.solution_message(result, decoded, "pbs"))
    t4 = time.perf_counter()
    back = cdr.decode(m.MAPFSolution, answer)
    convert.result_of_solution(back, instance, list(range(instance.num_agents)))
    t5 = time.perf_counter()
    out["client: build + encode instance"] = t1 - t0
    out["node: decode + check instance"] = t2 - t1
    out["node: solve outside runtime"] = (t3 - t2) - result.stats.runtime_s
    out["node: build + encode solution"] = t4 - t3
    out["client: decode + convert solution"] = t5 - t4
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--map", default="warehouse-10-20-10-2-1")
    p.add_argument("--scen", default="warehouse-10-20-10-2-1-even-1")
    p.add_argument("--agents", type=int, default=100)
    p.add_argument("--planner", default="pbs")
    p.add_argument("--repeat", type=int, default=3, help="timed sends per instance")
    p.add_argument("--pause-ms", type=float, default=0.0,
                   help="sleep between requests (a controller waiting for its robots)")
    p.add_argument("--node-log-level", default="WARNING",
                   help="the planner node's log level (DEBUG logs its per-call split)")
    args = p.parse_args()
    # SIGTERM runs the finally blocks below, which stop the node processes
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))

    print(f"episode instances: {args.map}, {args.scen}, {args.agents} robots "
          f"(buckets 0-{(args.agents + 9) // 10 - 1}), {args.planner} in process ...", flush=True)
    instances = episode_instances(args.map, args.scen, args.agents, args.planner)
    print(f"{len(instances)} instances (one per step)")

    domain = 200 + os.getpid() % 30   # tests use 100..199
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    log_path = Path(os.environ.get("TMPDIR", "/tmp")) / f"ros2_latency_{domain}.log"
    print(f"planner node log: {log_path}")
    with log_path.open("wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "mapf_env", "ros2", "planner", "--planner",
                                 args.planner, "--domain-id", str(domain), "--log-level",
                                 args.node_log_level], cwd=REPO, env=env, stdout=log,
                                stderr=subprocess.STDOUT)
    node = Node("ros2_latency", domain_id=domain)
    try:
        client = PlannerClient(node, resend_after_s=30.0, give_up_after_s=120.0)
        if not client.wait_for_planner(60.0):
            raise SystemExit("no planner node discovered")
        wire, runtimes = [], []
        # pass 1: the DDS round trips alone (this process does nothing else meanwhile)
        for k, inst in enumerate(instances):
            for rep in range(args.repeat + 1):   # rep 0 warms up
                if args.pause_ms:
                    time.sleep(args.pause_ms / 1e3)
                t0 = time.perf_counter()
                msg = default_instance_message(inst, client.next_id(), k)
                exchange = client.request(msg)
                solution = exchange.solution
                assert solution is not None and solution.paths, "planner failed"
                convert.result_of_solution(solution, inst, list(range(inst.num_agents)))
                t1 = time.perf_counter()
                if rep:
                    wire.append((t1 - t0) - solution.statistics.runtime)
                    runtimes.append(solution.statistics.runtime)
        # pass 2: the same planner in this process (the baseline), and pass 3: the split
        local = make_planner(args.planner)
        base, splits = [], []
        for inst in instances:
            local.solve(inst, time_limit=60.0)   # warm-up
            for _ in range(args.repeat):
                s0 = time.perf_counter()
                result = local.solve(inst, time_limit=60.0)
                base.append((time.perf_counter() - s0) - result.stats.runtime_s)
                splits.append(codec_split(inst, local))
    finally:
        node.close()
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()

    def row(label, values):
        a = np.asarray(values) * 1e3
        return (f"| {label} | {len(a)} | {a.min():.2f} | {np.median(a):.2f} | "
                f"{np.percentile(a, 90):.2f} | {a.max():.2f} |")

    print()
    print(f"{args.agents} robots, {len(instances)} instances x {args.repeat} sends; planner "
          f"runtime median {statistics.median(runtimes) * 1e3:.2f} ms; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print("| overhead outside the planner's runtime | calls | min ms | median ms | p90 ms | max ms |")
    print("|---|---|---|---|---|---|")
    print(row("ROS 2 planner node (DDS round trip - runtime)", wire))
    print(row("in process (solve wall - runtime), baseline", base))
    print()
    print("split of the node's path, measured in this process (median ms):")
    for key in splits[0]:
        print(f"  {key:38s} {np.median([s[key] for s in splits]) * 1e3:7.3f}")
    target = np.median(wire) * 1e3
    print(f"\ntarget: median <= 5 ms -> {'met' if target <= 5 else 'MISSED'} ({target:.2f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
