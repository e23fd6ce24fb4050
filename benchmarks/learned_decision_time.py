"""Per-step decision time of the shielded learned policy against PIBT and PBS, same run.

For each agent count: warehouse-10-20-10-2-1 even-1 (first N rows), ``max_cycles`` 512. Each
policy drives its own whole episode (``--steps`` caps the steps) after an untimed warm-up, and
every ``act`` call is timed (perf_counter, and the thread's CPU time: on a machine shared with
other jobs the wall-clock p90 measures preemption, the CPU time what one core spends). The
policies' episodes of one N run one after another, PBS's call after them. Pin it to one core
with ``taskset -c 0``.

Columns per policy:

* ``setup ms``: its ``reset`` on the episode's start state. The policies fill there what no
  decision depends on (``prepare``: the distance rows of the agents' goals, the guide
  planner's memory); it is setup in the sense that PBS's planning call is, and it is shown
  next to it, not hidden.
* ``first step``, ``max``, ``p90``, ``median`` ms: over the episode's ``act`` calls (the first
  step holds the guide-path planning without ``guide_budget``; with it, the first step holds
  the shortest paths and ``K`` searches).
* ``of which scores / shield``: the learned policy's split of the median (network + windows,
  PIBT kernel with priorities, fallbacks and guide).

PBS's decision time is its planning call on the start state (following the plan costs ~0).

The warm-up (numba compilation, caches) runs on a separate 20-agent episode, so the first
timed step is the policy's real first step.

    taskset -c 0 python benchmarks/learned_decision_time.py --agents 100,300,450
    taskset -c 0 python benchmarks/learned_decision_time.py --agents 100,300,450 \
        --policies learned,learned:guide_budget=32,learned:guide=false:heuristic_weight=3
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mapf_env
from mapf_env.planners import make_planner
from mapf_env.policies import make_policy

SCEN = "warehouse-10-20-10-2-1-even-1"


def _env(n: int, cycles: int = 512):
    return mapf_env.parallel_env("warehouse-10-20-10-2-1", SCEN, num_agents=n,
                                 max_cycles=cycles, observations=False)


def episode(spec: str, n: int, steps: int) -> dict:
    """One timed episode of ``spec`` at ``n`` agents (after a warm-up episode)."""
    pol = make_policy(spec, seed=0)
    warm = _env(20, 4)
    warm.reset(seed=0)
    pol.reset(warm, seed=0)
    for _ in range(2):
        pol.act(warm, {a: None for a in warm.agents})
    env = _env(n)
    env.reset(seed=0)
    t0 = time.perf_counter()
    pol.reset(env, seed=0)
    setup = time.perf_counter() - t0
    wall, cpu, scores, shield = [], [], [], []
    while env.agents and len(wall) < steps:
        obs = {a: None for a in env.agents}
        c0 = time.thread_time()
        t0 = time.perf_counter()
        actions = pol.act(env, obs)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        timing = getattr(pol, "last_timing", None) or {}
        scores.append(timing.get("scores_s", np.nan))
        shield.append(timing.get("shield_s", np.nan))
        env.step(actions)
    done = bool(env.unwrapped.at_goal.all())
    return {"setup": setup, "wall": np.asarray(wall), "cpu": np.asarray(cpu),
            "scores": np.asarray(scores), "shield": np.asarray(shield), "solved": done}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", default="100,300,450")
    p.add_argument("--steps", type=int, default=512, help="steps per episode at most")
    p.add_argument("--pbs-limit", type=float, default=30.0)
    p.add_argument("--learned", default="learned", help="the shielded policy's spec")
    p.add_argument("--pibt", default="pibt", help="the PIBT baseline's spec")
    p.add_argument("--policies", default=None,
                   help="comma-separated specs (default: --learned, --pibt)")
    args = p.parse_args()
    specs = args.policies.split(",") if args.policies else [args.learned, args.pibt]
    print("| N | policy | setup ms | first step ms | max ms | p90 ms | median ms | CPU first / p90 "
          "/ max ms | of which scores / shield (median ms) | steps | PBS call s |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in (int(x) for x in args.agents.split(",")):
        rows = [(spec, episode(spec, n, args.steps)) for spec in specs]
        env = _env(n)
        env.reset(seed=0)
        t0 = time.perf_counter()
        res = make_planner("pbs").solve(env.unwrapped.instance(), time_limit=args.pbs_limit)
        pbs = f"{time.perf_counter() - t0:.2f} ({res.status})"
        for spec, r in rows:
            w, c = 1e3 * r["wall"], 1e3 * r["cpu"]
            split = (f"{1e3 * np.nanmedian(r['scores']):.2f} / "
                     f"{1e3 * np.nanmedian(r['shield']):.2f}"
                     if np.isfinite(r["scores"]).any() else "-")
            print(f"| {n} | {spec} | {1e3 * r['setup']:.1f} | {w[0]:.1f} | {w.max():.1f} | "
                  f"{np.percentile(w, 90):.2f} | {np.median(w):.2f} | "
                  f"{c[0]:.1f} / {np.percentile(c, 90):.2f} / {c.max():.1f} | {split} | "
                  f"{len(w)}{'' if r['solved'] else ' (unsolved)'} | {pbs} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
