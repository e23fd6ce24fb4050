"""Lifelong scale: PIBT driving big warehouses through run_episode, timed end to end.

Rows (``--rows``, default both):

* ``1000``: ``warehouse-10-20-10-2-1``, 1,000 agents, ``goals="warehouse"`` (pick beside a
  shelf, then drop at a side station), ``task_mode="lifelong"``, 1,000 steps. Target: <= 30 s
  in all (env construction, reset and the whole episode).
* ``4000``: ``warehouse-20-40-10-2-2``, 4,000 agents, same task stream, ``--steps-4000``
  steps (default 200). Target: <= 1 s per step.

Each row builds a fresh env, warms the numba kernels up on a 20-step episode first (untimed,
compilation or cache loading), then times: construction + ``reset`` (``setup s``), the episode
(``episode s``: ``run_episode`` wall time, policy + env), per step (mean, and the largest
step), throughput, and the process's peak resident memory (``ru_maxrss``, whole process).

    python benchmarks/lifelong_scale.py
    python benchmarks/lifelong_scale.py --rows 4000 --steps-4000 100 --policy pibt
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mapf_env  # noqa: E402
from mapf_env.evaluation import run_episode  # noqa: E402
from mapf_env.policies import make_policy  # noqa: E402

ROWS = {"1000": ("warehouse-10-20-10-2-1", 1000), "4000": ("warehouse-20-40-10-2-2", 4000)}


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_row(map_name: str, agents: int, steps: int, policy_spec: str, seed: int) -> dict:
    warm = mapf_env.parallel_env(map_name, None, num_agents=min(agents, 50), goals="warehouse",
                                 task_mode="lifelong", max_cycles=20)
    run_episode(warm, make_policy(policy_spec), seed=seed)
    t0 = time.perf_counter()
    env = mapf_env.parallel_env(map_name, None, num_agents=agents, goals="warehouse",
                                task_mode="lifelong", max_cycles=steps, observations=False)
    env.reset(seed=seed)
    setup = time.perf_counter() - t0
    policy = make_policy(policy_spec)
    rec = run_episode(env, policy, seed=seed)
    total = time.perf_counter() - t0
    per_step = [s.action_time_s + s.env_step_time_s for s in rec.steps]
    return {"map": map_name, "agents": agents, "steps": rec.num_steps, "setup_s": setup,
            "episode_s": rec.wall_time_s, "total_s": total,
            "mean_step_s": sum(per_step) / len(per_step), "max_step_s": max(per_step),
            "throughput": rec.throughput, "goals": sum(rec.goals_reached),
            "collisions": sum(s.collisions for s in rec.steps), "peak_mib": _peak_mib()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", nargs="+", choices=sorted(ROWS), default=sorted(ROWS))
    parser.add_argument("--steps-1000", type=int, default=1000)
    parser.add_argument("--steps-4000", type=int, default=200)
    parser.add_argument("--policy", default="pibt")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"| map | agents | steps | setup s | episode s | total s | mean s/step | max s/step "
          f"| throughput | goals | collisions | peak MiB |  (policy {args.policy})")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key in args.rows:
        map_name, agents = ROWS[key]
        steps = args.steps_1000 if key == "1000" else args.steps_4000
        r = run_row(map_name, agents, steps, args.policy, args.seed)
        print(f"| {r['map']} | {r['agents']} | {r['steps']} | {r['setup_s']:.2f} | "
              f"{r['episode_s']:.2f} | {r['total_s']:.2f} | {r['mean_step_s']:.4f} | "
              f"{r['max_step_s']:.4f} | {r['throughput']:.2f} | {r['goals']} | "
              f"{r['collisions']} | {r['peak_mib']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
