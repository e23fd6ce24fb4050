"""Per-step decision time of the shielded learned policy against PIBT and PBS, same run.

For each agent count: warehouse-10-20-10-2-1 even-1 (first N rows), the learned policy drives
``--steps`` steps after an untimed warm-up; every ``act`` call is timed (perf_counter), split
into building the windows + the network (``scores``) and the shield (PIBT kernel, priorities,
fallback). PIBT (greedy, swap) is timed the same way on the same steps' states; PBS's decision
time is its first (planning) call on the start state, then following the plan costs ~0. Medians
and 90th percentiles over the steps. Pin it to one core with ``taskset -c 0``. The CPU column
is the thread's CPU time (``time.thread_time``) of the same ``act`` calls: on a machine shared
with other jobs the wall-clock p90 measures preemption, the CPU time what one core spends.

The warm-up (numba compilation, caches) runs on a separate 20-agent episode, so the first timed
step is the policy's real first step: distance rows and, with guide paths
(``--learned learned:guide=true``), the guide-path planning. ``first step`` and ``max`` report
it; the medians and p90s are over all timed steps.

    taskset -c 0 python benchmarks/learned_decision_time.py --agents 100,300,450
    taskset -c 0 python benchmarks/learned_decision_time.py --learned learned:guide=true \
        --pibt pibt:guide=true
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mapf_env
from mapf_env.planners import make_planner
from mapf_env.policies import make_policy


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", default="100,300,450")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--pbs-limit", type=float, default=30.0)
    p.add_argument("--learned", default="learned", help="the shielded policy's spec")
    p.add_argument("--pibt", default="pibt", help="the PIBT baseline's spec")
    args = p.parse_args()
    print(f"{args.learned} against {args.pibt}\n")
    print(f"| N | {args.learned} ms (median / p90) | its CPU ms (median / p90) | of which scores "
          f"| of which shield | first step / max ms | {args.pibt} ms (median / p90) "
          "| its first step / max ms | PBS first call s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in (int(x) for x in args.agents.split(",")):
        scen = "warehouse-10-20-10-2-1-even-1"
        env = mapf_env.parallel_env("warehouse-10-20-10-2-1", scen, num_agents=n,
                                    max_cycles=512, observations=False)
        learned, pibt = make_policy(args.learned, seed=0), make_policy(args.pibt, seed=0)
        warm = mapf_env.parallel_env("warehouse-10-20-10-2-1", scen, num_agents=20,
                                     max_cycles=4, observations=False)
        warm.reset(seed=0)
        for pol in (learned, pibt):   # warm-up (numba, caches) on another episode
            pol.reset(warm, seed=0)
            pol.act(warm, {a: None for a in warm.agents})
        env.reset(seed=0)
        for pol in (learned, pibt):
            pol.reset(env, seed=0)
        total, cpu, scores, shield, greedy = [], [], [], [], []
        for _ in range(args.steps):
            obs = {a: None for a in env.agents}
            t0 = time.perf_counter()
            pibt.act(env, obs)
            t1 = time.perf_counter()
            c1 = time.thread_time()
            actions = learned.act(env, obs)
            t2 = time.perf_counter()
            cpu.append(time.thread_time() - c1)
            greedy.append(t1 - t0)
            total.append(t2 - t1)
            scores.append(learned.last_timing["scores_s"])
            shield.append(learned.last_timing["shield_s"])
            env.step(actions)
            if not env.agents:
                break
        env.reset(seed=0)
        t0 = time.perf_counter()
        res = make_planner("pbs").solve(env.unwrapped.instance(), time_limit=args.pbs_limit)
        pbs_s = time.perf_counter() - t0

        def q(x):
            x = 1e3 * np.asarray(x)
            return f"{np.median(x):.2f} / {np.percentile(x, 90):.2f}"

        def first(x):
            return f"{1e3 * x[0]:.1f} / {1e3 * max(x):.1f}"
        print(f"| {n} | {q(total)} | {q(cpu)} | {q(scores)} | {q(shield)} | {first(total)} | "
              f"{q(greedy)} | {first(greedy)} | {pbs_s:.2f} ({res.status}) |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
