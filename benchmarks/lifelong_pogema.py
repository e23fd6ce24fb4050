"""POGEMA's lifelong warehouse protocol in mapf_env: mean throughput next to the published numbers.

Instances: POGEMA 1.4.0's own draws (:func:`mapf_env.maps.pogema.pogema_instance`, pinned by
golden values from POGEMA) for seeds 0..127 and 32..192 agents on ``wfi_warehouse``, marked as
POGEMA-benchmark's experiment config marks it (``--layout experiment``, the default: starts at
the 192 station cells, goals beside the shelves, corridors neither) or as the raw-data copy in
``../shared/pogema-warehouse/wfi_warehouse.pogema.txt`` marks it (``--layout raw``: the draws of
``lmapf_instances.json.gz``, corridors open to starts and goals, stations goals, shelf sides
starts). Each agent's start and goal sequence runs as an explicit checkpoint sequence in
``parallel_env(..., task_mode="lifelong", max_cycles=256)``; throughput is goals reached per step
summed over agents (``EpisodeRecord.throughput``, POGEMA's ``avg_throughput``: goals reached over
the episode / ``max_episode_steps``). Published means (``published_means.csv``): Follower
(learned) and RHCR from the POGEMA benchmark, run with an earlier POGEMA (same rule, other
draws: compare means).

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
    python benchmarks/lifelong_pogema.py --layout raw              # the shared file's marking
    python benchmarks/lifelong_pogema.py --seeds 16 --policies --extra-json a.json b.json \
        --chart-counts chart.png                                   # tabulate / chart saved runs
"""

from __future__ import annotations

import argparse
import csv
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
from mapf_env.maps.pogema import experiment_layout, parse_pogema_map, pogema_instance  # noqa: E402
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


def draw_instances(folder: Path, layout: str, counts, seeds: int):
    """(grid, [instance dicts]) for POGEMA's lifelong warehouse, drawn as POGEMA 1.4.0 draws."""
    text = (folder / "wfi_warehouse.pogema.txt").read_text()
    pmap = parse_pogema_map(experiment_layout(text) if layout == "experiment" else text,
                            name="wfi_warehouse")
    out = []
    for n in counts:
        for seed in range(seeds):
            starts, seqs = pogema_instance(pmap, n, seed, max_episode_steps=STEPS)
            out.append({"seed": seed, "num_agents": n, "starts": starts, "goal_sequences": seqs})
    return pmap.grid, out


def make_env(grid, inst: dict):
    return mapf_env.parallel_env(grid, None, starts=inst["starts"], goals=inst["goal_sequences"],
                                 task_mode="lifelong", max_cycles=STEPS)


def counts_chart(path: str, counts, specs, results: dict, pub: dict, seeds: int,
                 layout: str) -> None:
    """Mean throughput against the agent count: our policies, the published means, the bound."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.4), dpi=100)
    ax.plot(counts, [results["free_flow"][n] for n in counts], color="0.6", ls=":",
            label="free-flow bound")
    for algo, style in (("Follower", "--"), ("RHCR", "--")):
        if algo in pub:
            ax.plot(counts, [pub[algo].get(n, (np.nan,))[0] for n in counts], ls=style,
                    marker="x", label=f"{algo} (published)")
    for spec in specs:
        ax.plot(counts, [np.mean([r[0] for r in results["policies"][spec][n]]) for n in counts],
                marker="o", label=f"{spec} (ours)")
    ax.set_xlabel("agents")
    ax.set_ylabel("throughput (goals / step)")
    ax.set_xticks(list(counts))
    ax.set_title(f"POGEMA lifelong warehouse, {layout} marking, {seeds} seeds", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", help="the pogema-warehouse folder")
    parser.add_argument("--layout", choices=("experiment", "raw"), default="experiment",
                        help="which marking of the map's start/goal cells (module docstring)")
    parser.add_argument("--agents", type=int, nargs="+", default=list(COUNTS))
    parser.add_argument("--seeds", type=int, default=128, help="first N seeds (default 128)")
    parser.add_argument("--policies", nargs="*", default=["pibt", "rhcr"],
                        help="policies to run (none: only tabulate/chart --extra-json)")
    parser.add_argument("--model", help="a learned policy (*.zip) to add")
    parser.add_argument("--time-limit", type=float, default=1.0,
                        help="seconds per planner call for planning policies (default 1)")
    parser.add_argument("--json", help="write all episode throughputs and times here")
    parser.add_argument("--chart", help="write a throughput-over-steps chart (largest count)")
    parser.add_argument("--chart-counts", help="write a mean-throughput-per-agent-count chart "
                                               "(ours, the published means, the free-flow bound)")
    parser.add_argument("--extra-json", nargs="+", default=[],
                        help="earlier runs' --json files: their policies that this run does not "
                             "rerun join the table and the chart (same seeds and layout; the "
                             "first file that has a policy wins)")
    parser.add_argument("--extra-policies", nargs="+",
                        help="only these policies from --extra-json (default: all not rerun)")
    args = parser.parse_args(argv)

    folder = data_dir(args.data)
    grid, all_instances = draw_instances(folder, args.layout, [8] + list(args.agents), args.seeds)
    data = {"instances": all_instances}
    pub = published(folder)
    specs = list(args.policies) + ([args.model] if args.model else [])
    policies = {spec: make_policy(spec, time_limit=args.time_limit) for spec in specs}
    # warm-up: numba compilation / cache loading stays out of the timings
    small = data["instances"][0]
    for policy in policies.values():
        run_episode(make_env(grid, small), policy, seed=0)

    results: dict = {"seeds": args.seeds, "layout": args.layout, "policies": {}, "free_flow": {}}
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

    for extra in args.extra_json:
        earlier = json.loads(Path(extra).read_text())
        if earlier["seeds"] != args.seeds or earlier.get("layout") != args.layout:
            raise SystemExit(f"{extra}: expected {args.seeds} seeds, {args.layout} layout; "
                             f"found {earlier['seeds']}, {earlier.get('layout')}")
        for spec, per_count in earlier["policies"].items():
            wanted = args.extra_policies is None or spec in args.extra_policies
            if wanted and spec not in specs and all(str(n) in per_count for n in args.agents):
                results["policies"][spec] = {n: per_count[str(n)] for n in args.agents}
                specs.append(spec)
                print(f"{spec}: from {extra}")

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
    if args.chart_counts:
        counts_chart(args.chart_counts, args.agents, specs, results, pub, args.seeds, args.layout)
    if args.chart and chart_records:
        from mapf_env.evaluation.plots import plot_throughput_over_steps

        plot_throughput_over_steps(list(chart_records.values()), args.chart,
                                   title=f"POGEMA lifelong warehouse, {max(args.agents)} agents, "
                                         f"seed {data['instances'][0]['seed']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
