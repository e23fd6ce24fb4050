"""``mapf-env bench sweep CONFIG``: run a sweep config (:mod:`mapf_env.evaluation.sweep`)."""

from __future__ import annotations

import argparse
import math
import time
from collections import defaultdict
from pathlib import Path

from mapf_env.evaluation.records import EpisodeRecord
from mapf_env.evaluation.report import format_table


def add_subparser(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser(
        "sweep", help="a grid of maps x scenarios x agents x policies x seeds, resumable",
        description="Run every cell of a sweep config (TOML or JSON) on local worker processes "
                    "or Ray; finished cells go to OUT/sweep.csv (and sweep.parquet with "
                    "pyarrow) and are never recomputed by a later run into the same folder.")
    p.add_argument("config", type=Path, help="the sweep config (.toml or .json)")
    p.add_argument("--out", type=Path, default=None,
                   help="folder of the results table (default: ./mapf_env_sweep/<config name>)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes or Ray actors; 0 runs in this process (default: the "
                        "CPUs of this machine, or of the Ray cluster)")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS|local",
                   help="run on Ray: 'auto' joins the running cluster (ray start --head), an "
                        "address joins that one, 'local' starts one in this process")
    p.add_argument("--start-method", choices=("fork", "spawn", "forkserver"), default=None,
                   help="how local workers start (default: fork on Linux, after warming up "
                        "here, so workers start with numba's kernels loaded; else spawn)")
    p.add_argument("--retry-failed", action="store_true",
                   help="rerun cells recorded as timed out, crashed or failing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_bench_sweep)


def summary_rows(records: list[EpisodeRecord]) -> list[list[object]]:
    """Per (map, policy, agents): cells, solved, failed (timeout/crash/error), not run, mean SOC
    of the solved ones, mean wall time of the run ones."""
    groups: dict[tuple, list[EpisodeRecord]] = defaultdict(list)
    for r in records:
        groups[(r.map_name, r.policy, r.num_agents)].append(r)
    rows = []
    for (m, policy, n), rs in sorted(groups.items()):
        solved = [r for r in rs if r.success]
        failed = sum(r.aborted.startswith(("timeout", "crashed", "error")) for r in rs)
        not_run = sum(r.aborted.startswith("not run") for r in rs)
        ran = [r.wall_time_s for r in rs if r.num_steps]
        soc = sum(r.sum_of_costs for r in solved) / len(solved) if solved else math.nan
        rows.append([m, policy, n, len(rs), len(solved), failed, not_run,
                     "-" if math.isnan(soc) else f"{soc:.1f}",
                     f"{sum(ran) / len(ran):.2f}" if ran else "-"])
    return rows


def cmd_bench_sweep(args: argparse.Namespace) -> int:
    from mapf_env.evaluation.sweep import cells, load_config, read_table, run_sweep

    config = load_config(args.config)
    out = args.out if args.out is not None else Path("mapf_env_sweep") / config.name
    before = len(read_table(out))
    start = time.perf_counter()
    records = run_sweep(config, out, workers=args.workers, ray=args.ray,
                        retry_failed=args.retry_failed, progress=not args.no_progress,
                        start_method=args.start_method)
    total = len(cells(config))
    print(f"sweep {config.name}: {total} cells, {len(records) - before} new in this run "
          f"({time.perf_counter() - start:.1f} s), {before} already in the table")
    print(format_table(("map", "policy", "agents", "cells", "solved", "failed", "not run",
                        "mean SOC", "mean wall s"), summary_rows(records)))
    print(f"results table: {(out / 'sweep.csv').resolve()}")
    return 0
