"""POGEMA's lifelong warehouse protocol in mapf_env: mean throughput next to the published numbers.

Instances: ``../shared/pogema-warehouse/lmapf_instances.json.gz`` (POGEMA 1.4's
``get_lifelong_targets_xy`` for seeds 0..127 and 32..192 agents on ``wfi_warehouse``): each
agent's start and goal sequence runs as an explicit checkpoint sequence in
``parallel_env(..., task_mode="lifelong", max_cycles=256)``; throughput is goals reached per step
summed over agents (``EpisodeRecord.throughput``, POGEMA's ``avg_throughput``). Published means
(``published_means.csv``): Follower (learned) and RHCR from the POGEMA benchmark, run on
instances of an earlier POGEMA generator (same rule, other draws: compare means).

Also printed per agent count: the *free-flow bound*, the throughput if every agent walked its
sequence on shortest paths with nobody in the way (an upper bound for any policy on these
instances), and the mean wall time per episode (``run_episode``: policy + env).

Step rule: ours (vertex conflicts: every claimant waits) where POGEMA's ``soft`` collision
system lets the lowest-index claimant through; both cancel swaps, allow following and
rotations, and turn moves into obstacles into waits. PIBT and RHCR plans have no vertex
conflicts, so for them the two rules execute the same moves (docs/lifelong.md).

    python benchmarks/lifelong_pogema.py                           # all counts, 128 seeds
    python benchmarks/lifelong_pogema.py --seeds 16 --policies pibt rhcr
    python benchmarks/lifelong_pogema.py --model runs/policy.zip   # add a learned policy
    python benchmarks/lifelong_pogema.py --json out.json --chart throughput.png
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import mapf_env  # noqa: E402
from mapf_env.evaluation import run_episode  # noqa: E402
from mapf_env.policies import make_policy  # noqa: E402

COUNTS = (32, 64, 96, 128, 160, 192)
STEPS = 256


def data_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    env = os.environ.get("MAPF_ENV_POGEMA")
    return Path(env) if env else REPO.parent / "shared" / "pogema-warehouse"


def published(folder: Path) -> dict[str, dict[int, tuple[float, float]]]:
    """algorithm -> agents -> (avg_throughput, runtime_s) of the lifelong rows."""
    out: dict[str, dict[int, tuple[float, float]]] = {}
    with (folder / "published_means.csv").open() as fh:
        for row in csv.DictReader(fh):
            if row["protocol"] == "lmapf":
                out.setdefault(row["algorithm"], {})[int(row["num_agents"])] = (
                    float(row["avg_throughput"]), float(row["runtime_s"]))
    return out


def free_flow(grid, inst: dict) -> float:
    """Goals per step if every agent walked its sequence alone on shortest paths."""
    total = 0
    for start, seq in zip(inst["starts"], inst["goal_sequences"], strict=True):
        t, prev = 0, grid.cell_id(*start)
        for goal in seq:
            cell = grid.cell_id(*goal)
            t += max(1, int(grid.distances(cell)[prev]))  # a visit takes at least one step
            if t > STEPS:
                break
            total += 1
            prev = cell
    return total / STEPS


def make_env(grid, inst: dict):
    return mapf_env.parallel_env(grid, None, starts=inst["starts"], goals=inst["goal_sequences"],
                                 task_mode="lifelong", max_cycles=STEPS)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", help="the pogema-warehouse folder")
    parser.add_argument("--agents", type=int, nargs="+", default=list(COUNTS))
    parser.add_argument("--seeds", type=int, default=128, help="first N seeds (default 128)")
    parser.add_argument("--policies", nargs="+", default=["pibt", "rhcr"])
    parser.add_argument("--model", help="a learned policy (*.zip) to add")
    parser.add_argument("--time-limit", type=float, default=1.0,
                        help="seconds per planner call for planning policies (default 1)")
    parser.add_argument("--json", help="write all episode throughputs and times here")
    parser.add_argument("--chart", help="write a throughput-over-steps chart (largest count)")
    args = parser.parse_args(argv)

    folder = data_dir(args.data)
    with gzip.open(folder / "lmapf_instances.json.gz") as fh:
        data = json.loads(fh.read())
    grid = mapf_env.load_map(folder / "wfi_warehouse.map")
    pub = published(folder)
    specs = list(args.policies) + ([args.model] if args.model else [])
    policies = {spec: make_policy(spec, time_limit=args.time_limit) for spec in specs}
    # warm-up: numba compilation / cache loading stays out of the timings
    first = data["instances"][0]
    small = {"starts": first["starts"][:8], "goal_sequences": first["goal_sequences"][:8]}
    for policy in policies.values():
        run_episode(make_env(grid, small), policy, seed=0)

    results: dict = {"seeds": args.seeds, "policies": {}, "free_flow": {}}
    chart_records = {}
    for n in args.agents:
        instances = [x for x in data["instances"] if x["num_agents"] == n][:args.seeds]
        results["free_flow"][n] = float(np.mean([free_flow(grid, x) for x in instances]))
        for spec, policy in policies.items():
            rows = []
            for inst in instances:
                env = make_env(grid, inst)
                t0 = time.perf_counter()
                rec = run_episode(env, policy, seed=int(inst["seed"]))
                rows.append((rec.throughput, time.perf_counter() - t0, rec.planner_failures,
                             sum(s.collisions for s in rec.steps)))
                if n == max(args.agents) and inst is instances[0]:
                    chart_records[spec] = rec
            results["policies"].setdefault(spec, {})[n] = rows
            tp = np.array([r[0] for r in rows])
            print(f"n={n:3d} {spec:>8}: throughput {tp.mean():.3f} (sd {tp.std():.3f}), "
                  f"{np.mean([r[1] for r in rows]):.2f} s/episode, max "
                  f"{max(r[1] for r in rows):.2f} s, failed calls {sum(r[2] for r in rows)}, "
                  f"collisions {sum(r[3] for r in rows)}", flush=True)

    print(f"\nmean throughput over the first {args.seeds} seeds (POGEMA lifelong warehouse, "
          f"{STEPS} steps); published: 128 seeds of POGEMA's earlier instances\n")
    header = ["agents", "Follower (pub.)", "RHCR (pub.)", "free-flow bound"] + \
        [f"{s} (ours)" for s in specs] + [f"{s} s/episode" for s in specs] + \
        ["RHCR s/episode (pub.)"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for n in args.agents:
        cells = [str(n), f"{pub.get('Follower', {}).get(n, (float('nan'),))[0]:.3f}",
                 f"{pub.get('RHCR', {}).get(n, (float('nan'),))[0]:.3f}",
                 f"{results['free_flow'][n]:.3f}"]
        cells += [f"{np.mean([r[0] for r in results['policies'][s][n]]):.3f}" for s in specs]
        cells += [f"{np.mean([r[1] for r in results['policies'][s][n]]):.2f}" for s in specs]
        cells.append(f"{pub.get('RHCR', {}).get(n, (0, float('nan')))[1]:.1f}")
        print("| " + " | ".join(cells) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    if args.chart and chart_records:
        from mapf_env.evaluation.plots import plot_throughput_over_steps

        plot_throughput_over_steps(list(chart_records.values()), args.chart,
                                   title=f"POGEMA lifelong warehouse, {max(args.agents)} agents, "
                                         f"seed {data['instances'][0]['seed']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
