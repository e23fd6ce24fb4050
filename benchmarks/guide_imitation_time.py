"""Per-step decision time of the unshielded guide-imitation student against guided PIBT, same run.

warehouse-10-20-10-2-1 even-1 (first N rows), ``max_cycles`` 512, one env: every step the
baseline (``--baseline``, default ``pibt:guide=true:guide_release=16``, the student's teacher)
and the student (``--student``) each decide on the same state (the student's moves are
applied); each ``act`` call is timed (perf_counter, and the thread's CPU time). The student's
time is split into the windows + guide channels (``features``), the network (``scores``) and
the sampling + yield rule (``rule``). The first step plans the guide paths (both policies do it
once per episode): it is reported apart (``first``), the medians and 90th percentiles are over
the other steps. A warm-up on a separate 20-agent episode compiles numba first. Pin to one core:

    taskset -c 0 python benchmarks/guide_imitation_time.py --agents 100,300,450 \\
        --student learned:shield=none:model=runs/guideimit3/model-r3.npz:rule=yield:deterministic=false
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import mapf_env
from mapf_env.policies import make_policy


def _q(x: list[float]) -> str:
    a = 1e3 * np.asarray(x[1:] if len(x) > 1 else x)
    return f"{np.median(a):.2f} / {np.percentile(a, 90):.2f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", default="100,300,450")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--student", required=True, help="the unshielded student's spec")
    p.add_argument("--baseline", default="pibt:guide=true:guide_release=16")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    print(f"{args.student} against {args.baseline}; load average {os.getloadavg()[0]:.2f}\n")
    print("| N | student ms (median / p90) | its CPU ms | features | scores | rule | "
          "first step ms | baseline ms (median / p90) | its first step ms |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    scen = "warehouse-10-20-10-2-1-even-1"
    for n in (int(x) for x in args.agents.split(",")):
        student, base = make_policy(args.student, seed=0), make_policy(args.baseline, seed=0)
        warm = mapf_env.parallel_env("warehouse-10-20-10-2-1", scen, num_agents=20,
                                     max_cycles=4, observations=False)
        warm.reset(seed=0)
        for pol in (student, base):
            pol.reset(warm, seed=0)
            pol.act(warm, {a: None for a in warm.agents})
        env = mapf_env.parallel_env("warehouse-10-20-10-2-1", scen, num_agents=n,
                                    max_cycles=512, observations=False)
        env.reset(seed=0)
        for pol in (student, base):
            pol.reset(env, seed=0)
        wall, cpu, ref, parts = [], [], [], {"features_s": [], "scores_s": [], "rule_s": []}
        for _ in range(args.steps):
            obs = {a: None for a in env.agents}
            t0 = time.perf_counter()
            base.act(env, obs)
            t1 = time.perf_counter()
            c1 = time.thread_time()
            actions = student.act(env, obs)
            wall.append(time.perf_counter() - t1)
            cpu.append(time.thread_time() - c1)
            ref.append(t1 - t0)
            for k in parts:
                parts[k].append(student.last_timing.get(k, 0.0))
            env.step(actions)
            if not env.agents:
                break
        print(f"| {n} | {_q(wall)} | {_q(cpu)} | {_q(parts['features_s'])} | "
              f"{_q(parts['scores_s'])} | {_q(parts['rule_s'])} | {1e3 * wall[0]:.1f} | "
              f"{_q(ref)} | {1e3 * ref[0]:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
