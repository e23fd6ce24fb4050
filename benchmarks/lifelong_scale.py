"""Lifelong scale: PIBT driving big warehouses through run_episode, timed end to end.

Rows (``--rows``, default both):

* ``1000``: ``warehouse-10-20-10-2-1``, 1,000 agents, ``goals="warehouse"`` (pick beside a
  shelf, then drop at a side station), ``task_mode="lifelong"``, 1,000 steps. Target: <= 30 s
  in all (env construction, reset and the whole episode).
* ``4000``: ``warehouse-20-40-10-2-2``, 4,000 agents, same task stream, ``--steps-4000``
  steps (default 200). Target: <= 1 s per step, the first one included.
* ``10000`` (only when asked): the same map with 10,000 agents (the League of Robot Runners
  2023 warehouse's count), ``--steps-10000`` steps (default 100).

Each row runs ``--policy`` (default ``pibt``) and then ``--baseline`` (default
``pibt:fill_budget=all``: every distance row filled in the step its goal appears, plain PIBT at
any scale, the old default; ``none`` skips it), each in a fresh Python process started
``--gap`` seconds after the previous one ended, so that every run pays the first touch of its
own memory as a fresh process does (on this VM, memory a process freed is fast to touch again for
a few seconds after, and costly again later; a second run in the same process would look
faster). Each run warms the numba kernels up on a 20-step episode first (untimed, compilation
or cache loading), then times: construction + ``reset`` (``setup s``), the episode (``episode
s``: ``run_episode`` wall time, policy + env), the first step, the mean step and the largest
step (policy + env step), throughput, goals, collisions, the process's peak resident memory
(``ru_maxrss``) and the 1-minute load average when the run started. ``first CPU s`` and ``max
CPU s``: the process's CPU seconds (user + system, all threads) of the first and of the largest
step, which other sessions' load does not inflate: on an idle machine a one-thread step's wall
time is about its CPU time, a step whose row fill runs on two threads takes less.

    python benchmarks/lifelong_scale.py
    python benchmarks/lifelong_scale.py --rows 4000 --steps-4000 200
    git archive 43334cd | tar -x -C /tmp/before    # the package before this session's rows
    python benchmarks/lifelong_scale.py --rows 4000 --baseline pibt --baseline-tree /tmp/before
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

# --tree: a run may import another checkout of the package (the before side of a before/after)
sys.path.insert(0, os.environ.get("LIFELONG_SCALE_TREE") or str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import mapf_env  # noqa: E402
from mapf_env.evaluation import run_episode  # noqa: E402
from mapf_env.policies import make_policy  # noqa: E402

ROWS = {"1000": ("warehouse-10-20-10-2-1", 1000), "4000": ("warehouse-20-40-10-2-2", 4000),
        "10000": ("warehouse-20-40-10-2-2", 10000)}
DEFAULT_ROWS = ["1000", "4000"]


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_row(map_name: str, agents: int, steps: int, policy_spec: str, seed: int) -> dict:
    warm = mapf_env.parallel_env(map_name, None, num_agents=min(agents, 50), goals="warehouse",
                                 task_mode="lifelong", max_cycles=20)
    run_episode(warm, make_policy(policy_spec), seed=seed)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    env = mapf_env.parallel_env(map_name, None, num_agents=agents, goals="warehouse",
                                task_mode="lifelong", max_cycles=steps, observations=False)
    env.reset(seed=seed)
    setup = time.perf_counter() - t0
    policy = make_policy(policy_spec)
    marks: list[float] = []     # process CPU seconds after the resets and after each step
    rec = run_episode(env, policy, seed=seed, on_reset=lambda _env: marks.append(_cpu_s()),
                      on_step=lambda _env, _step: marks.append(_cpu_s()))
    total = time.perf_counter() - t0
    per_step = [s.action_time_s + s.env_step_time_s for s in rec.steps]
    cpu = np.diff(np.asarray(marks)).tolist()
    return {"map": map_name, "agents": agents, "policy": policy_spec, "steps": rec.num_steps,
            "setup_s": setup, "episode_s": rec.wall_time_s, "total_s": total,
            "first_step_s": per_step[0], "mean_step_s": sum(per_step) / len(per_step),
            "max_step_s": max(per_step), "first_cpu_s": cpu[0], "max_cpu_s": max(cpu),
            "throughput": rec.throughput,
            "goals": sum(rec.goals_reached), "collisions": sum(s.collisions for s in rec.steps),
            "peak_mib": _peak_mib(), "load": load}


def _in_fresh_process(key: str, steps: int, spec: str, seed: int, tree: str | None) -> dict:
    cmd = [sys.executable, __file__, "--one", key, str(steps), spec, str(seed)]
    env = dict(os.environ, LIFELONG_SCALE_TREE=tree or "")
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    if argv is None and len(sys.argv) == 6 and sys.argv[1] == "--one":
        key, steps, spec, seed = sys.argv[2], int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
        print(json.dumps(run_row(*ROWS[key], steps, spec, seed)))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", nargs="+", choices=sorted(ROWS), default=DEFAULT_ROWS)
    parser.add_argument("--steps-1000", type=int, default=1000)
    parser.add_argument("--steps-4000", type=int, default=200)
    parser.add_argument("--steps-10000", type=int, default=100)
    parser.add_argument("--policy", default="pibt")
    parser.add_argument("--baseline", default="pibt:fill_budget=all",
                        help="second policy run side by side ('none': skip)")
    parser.add_argument("--gap", type=float, default=8.0,
                        help="seconds between runs (default 8)")
    parser.add_argument("--baseline-tree", default=None,
                        help="run the baseline with the package of this checkout (e.g. an "
                             "older commit unpacked by `git archive`); default: this one")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    specs = [(args.policy, None)]
    if args.baseline.lower() != "none":
        specs.append((args.baseline, args.baseline_tree))
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| map | agents | policy | steps | setup s | episode s | total s | first s/step "
          "| mean s/step | max s/step | first CPU s | max CPU s | throughput | goals | collisions "
          "| peak MiB | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key in args.rows:
        steps = {"1000": args.steps_1000, "4000": args.steps_4000}.get(key, args.steps_10000)
        for spec, tree in specs:
            time.sleep(args.gap)
            r = _in_fresh_process(key, steps, spec, args.seed, tree)
            label = f"`{r['policy']}`" + (f" ({Path(tree).name})" if tree else "")
            print(f"| {r['map']} | {r['agents']} | {label} | {r['steps']} | "
                  f"{r['setup_s']:.2f} | {r['episode_s']:.2f} | {r['total_s']:.2f} | "
                  f"{r['first_step_s']:.4f} | {r['mean_step_s']:.4f} | {r['max_step_s']:.4f} | "
                  f"{r['first_cpu_s']:.3f} | {r['max_cpu_s']:.3f} | "
                  f"{r['throughput']:.2f} | {r['goals']} | {r['collisions']} | "
                  f"{r['peak_mib']:.0f} | {r['load']:.2f} |", flush=True)
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
