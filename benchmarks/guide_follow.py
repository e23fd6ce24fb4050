"""Unshielded guide-path followers on VALIDATION instances: does SUO guidance alone (no PIBT
shield) solve POGEMA's one-shot warehouse at density?

Runs policy specs, typically ``pibt:guide=true:shield=none:rule=R[:jitter=P]``
(:class:`mapf_env.policies.guide_follow.GuideFollowerPolicy`; rules ``none``, ``vertex``,
``local``, ``yield`` in its module docstring) against ``learned:shield=none``, on POGEMA 1.4.0's
one-shot draws on the experiment marking, 128 steps: seeds 1000 + k (validation) or, with
``--evaluation``, the evaluation draws k of ``learned_vs_planners.py pogema --pogema-layout
experiment`` (run once, after the configuration is fixed); the policy is seeded with k.
``learned:shield=none:guide=true[:jitter=P]`` is the same follower with the bundled model's
sampled move for the agents without a guide move (instead of the greedy move). Columns: CSR (share of episodes solved), ISR
(mean share of agents on their goals at the end), soc/lb over solved episodes.

    python benchmarks/guide_follow.py --agents 32,64,128 --seeds 0-31 --policies \
        pibt:guide=true:shield=none:rule=none,pibt:guide=true:shield=none,learned:shield=none,\
        learned:shield=none:guide=true:jitter=0.2
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learned_guide import _ints  # noqa: E402
from learned_guide import pogema_episodes as episodes  # noqa: E402

from mapf_env.evaluation import run_episode  # noqa: E402
from mapf_env.policies import make_policy  # noqa: E402


def run_one(make_env, spec: str, seed: int, inst) -> dict:
    env = make_env()
    pol = make_policy(spec, seed=seed)
    rec = run_episode(env, pol, seed=seed, options={"instance": inst})
    on_goal = float(np.mean(env.unwrapped.at_goal))
    env.close()
    return {"success": bool(rec.success), "isr": float(on_goal), "soc": rec.sum_of_costs,
            "lb": rec.lower_bound_soc}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agents", type=_ints, default=[32, 64, 128])
    p.add_argument("--seeds", type=_ints, default=list(range(32)))
    p.add_argument("--policies", default="pibt:guide=true:shield=none:rule=none,"
                   "pibt:guide=true:shield=none,learned:shield=none")
    p.add_argument("--evaluation", action="store_true",
                   help="the evaluation draws 0-127 instead of validation 1000+k (run once, "
                        "after the configuration is fixed)")
    p.add_argument("--layout", choices=("experiment", "raw"), default="experiment",
                   help="the map's marking: POGEMA-benchmark's experiment marking (default) or "
                        "the raw-data copy's, which the shared instance file follows (validation "
                        "draws for learned_vs_planners.py pogema without --pogema-layout)")
    args = p.parse_args(argv)
    if args.evaluation and args.layout == "raw":
        p.error("the raw marking's evaluation instances are the shared file: run "
                "learned_vs_planners.py pogema")
    specs = args.policies.split(",")
    rows: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for n in args.agents:
        for label, seed, make_env, inst in episodes(n, args.seeds,
                                                    0 if args.evaluation else 1000,
                                                    args.layout):
            for spec in specs:
                t0 = time.perf_counter()
                r = run_one(make_env, spec, seed, inst)
                rows[(spec, n)].append(r)
                print(f"{spec:50s} N={n:4d} {label:12s} success={int(r['success'])} "
                      f"isr={r['isr']:.3f} wall={time.perf_counter() - t0:.1f}s", flush=True)
    which = "EVALUATION draws k" if args.evaluation else "validation draws 1000+k"
    print(f"\nPOGEMA one-shot, {args.layout} marking, {which}, seeds {args.seeds[0]}-{args.seeds[-1]}, "
          "unshielded\n")
    print("| policy | N | episodes | CSR | ISR | soc/lb (solved) |")
    print("|---|---:|---:|---:|---:|---:|")
    for n in args.agents:
        for spec in specs:
            rs = rows[(spec, n)]
            ok = [r["soc"] / r["lb"] for r in rs if r["success"]]
            solved = sum(bool(r["success"]) for r in rs)
            print(f"| {spec} | {n} | {len(rs)} | {solved / len(rs):.3f} ({solved}) | "
                  f"{np.mean([r['isr'] for r in rs]):.3f} | "
                  f"{np.mean(ok) if ok else float('nan'):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
