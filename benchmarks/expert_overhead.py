"""Expert overhead: where an every-step expert episode spends the time outside planner calls.

Runs the 100-robot row of the thesis benchmark (``mapf-env bench thesis``): map
``warehouse-10-20-10-2-1``, scenarios ``even-1..5``, robots of buckets 0-9, an
:class:`~mapf_env.policies.ExpertPolicy` with ``replan="every_step"`` and 60 s per call, one
:func:`~mapf_env.evaluation.run_episode` per scenario, exactly as the thesis run does. The
overhead is :attr:`EpisodeRecord.overhead_fraction` (wall time outside planner calls over wall
time), the figure of the thesis table. Per episode it is split into

* ``policy``: ``act`` time outside the ``solve`` call (``env.unwrapped.instance()``, plan
  checks, path to actions, the actions dict);
* ``env.step``: the env's step (move resolution, observations unless skipped, dicts);
* ``loop``: the rest of the evaluator's step loop (infos read, StepRecord, flags).

``--variants`` runs the same episodes with different env settings, interleaved per scenario and
repeat (A/B in one process): ``default`` (the expert declares ``needs_observations = False``, so
``run_episode`` turns the env's observations off for the episode), ``obs`` (observations built
as for a learned policy: the env is built with ``observations=True`` and the runner is told to
keep them). Medians over ``--repeats`` repeats per scenario; ``--cpu K`` pins the process.

    python benchmarks/expert_overhead.py --cpu 0 --repeats 3
    python benchmarks/expert_overhead.py --planner cbs --variants default
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

MAP = "warehouse-10-20-10-2-1"
SCENARIOS = tuple(f"{MAP}-even-{k}" for k in range(1, 6))
VARIANTS = ("default", "obs")


class _KeepObservations:
    """The expert, declaring that it reads observations (the runner then leaves them on)."""

    needs_observations = True

    def __init__(self, policy) -> None:
        self._policy = policy
        self.name = policy.name

    def reset(self, env, seed=None):
        self._policy.reset(env, seed=seed)

    def act(self, env, observations):
        return self._policy.act(env, observations)

    @property
    def last_info(self):
        return self._policy.last_info


def run_one(scenario: str, n: int, planner: str, variant: str, time_limit: float):
    import mapf_env
    from mapf_env.evaluation.runner import run_episode, selection_kwargs
    from mapf_env.policies import make_policy

    env = mapf_env.parallel_env(MAP, scenario, max_cycles=512, **selection_kwargs("buckets", n))
    policy = make_policy(planner, replan="every_step", time_limit=time_limit)
    if variant == "obs":
        policy = _KeepObservations(policy)
    try:
        return run_episode(env, policy, max_planner_failures=1, scenario=scenario)
    finally:
        env.close()


def parts(record) -> dict[str, float]:
    """Sums (s), per-step medians (ms; the loop: its mean) of the parts of one episode."""
    steps = record.steps
    policy = [s.action_time_s - s.planner_wall_s for s in steps]
    env = [s.env_step_time_s for s in steps]
    loop_total = record.wall_time_s - record.action_time_s - record.env_step_time_s
    return {
        "steps": len(steps),
        "planner_s": record.planner_time_s,
        "wall_s": record.wall_time_s,
        "policy_s": sum(policy),
        "env_s": sum(env),
        "loop_s": loop_total,
        "planner_med_ms": 1e3 * statistics.median(s.planner_wall_s for s in steps),
        "policy_med_ms": 1e3 * statistics.median(policy),
        "env_med_ms": 1e3 * statistics.median(env),
        "loop_mean_ms": 1e3 * loop_total / max(len(steps), 1),
        "overhead": record.overhead_fraction,
        "success": record.success,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--planner", default="pbs")
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--scen", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--cpu", type=int, help="pin this process to this core")
    args = parser.parse_args(argv)
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})

    from mapf_env.evaluation.warmup import warm_up

    t0 = time.perf_counter()
    warm_up([args.planner], "warehouse-10-20-10-2-1", "warehouse-10-20-10-2-1-even-1")
    for scen in args.scen[:1]:   # one untimed episode: the first 100-robot calls are slower
        run_one(scen, args.agents, args.planner, args.variants[0], args.time_limit)
    results: dict[tuple[str, str], list[dict[str, float]]] = {}
    for _ in range(args.repeats):
        for scen in args.scen:
            for variant in args.variants:
                rec = run_one(scen, args.agents, args.planner, variant, args.time_limit)
                results.setdefault((scen, variant), []).append(parts(rec))
    load = os.getloadavg()

    print(f"\n{args.planner} every_step, {args.agents} robots (buckets 0-9), median of "
          f"{args.repeats} episodes per row; load average {load[0]:.2f} {load[1]:.2f}; "
          f"{time.perf_counter() - t0:.0f} s in all\n")
    cols = ("scenario", "variant", "steps", "planner s", "wall s", "policy s", "env.step s",
            "loop s", "planner ms/step", "policy ms/step", "env ms/step", "loop ms/step (mean)",
            "overhead")
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join("---" for _ in cols) + "|")
    per_variant: dict[str, list[float]] = {}
    for (scen, variant), rows in results.items():
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        per_variant.setdefault(variant, []).append(med["overhead"])
        print(f"| {scen.rsplit('-', 2)[-2] + '-' + scen.rsplit('-', 1)[-1]} | {variant} | "
              f"{med['steps']:.0f} | {med['planner_s']:.3f} | {med['wall_s']:.3f} | "
              f"{med['policy_s']:.4f} | {med['env_s']:.4f} | {med['loop_s']:.4f} | "
              f"{med['planner_med_ms']:.2f} | {med['policy_med_ms']:.3f} | "
              f"{med['env_med_ms']:.3f} | {med['loop_mean_ms']:.3f} | "
              f"{100 * med['overhead']:.1f}% |")
    print()
    for variant, values in per_variant.items():
        print(f"{variant}: overhead median over scenarios {100 * float(np.median(values)):.1f}% "
              f"(the thesis table's statistic), mean {100 * float(np.mean(values)):.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
