"""Benchmark the built-in MAPF planners on MovingAI maps and scenarios.

Runs every selected planner on every (scenario, agent count) and prints one row per run: status,
runtime, sum of costs, makespan and node counts. Every reported solution is checked with
:func:`mapf_env.planners.validate_solution`. Numba kernels are compiled (or loaded from cache)
on a tiny instance first, so no timing includes compilation.

Agent selections:

* ``first-n`` (the standard MovingAI protocol, used by the C++ reference figures): the first N rows
  of the scenario file;
* ``buckets`` (the source thesis): buckets ``0 .. k-1`` with the smallest k holding at least N
  agents, then the first N of those rows (N = 10 k for the "even" scenarios).

Examples::

    python benchmarks/planners.py --planner pbs --agents 10,30,50,100
    python benchmarks/planners.py --planner pbs --planner pp --opt pp:order=shortest_first \\
        --scen even-1..5 --selection both --csv results.csv
    python benchmarks/planners.py --planner cbs --agents 10,30 --time-limit 60
    python benchmarks/planners.py --planner pibt:swap=false --planner pibt --planner lacam \
        --agents 100,200,300,400,450 --time-limit 10
    python benchmarks/planners.py --planner eecbs --opt eecbs:suboptimality=1.2 \
        --agents 100,200,300,400 --cpp-eecbs /work/ext/EECBS/eecbs

Data: ``--data``, else ``$MAPF_ENV_DATA``, else ``../shared/movingai`` next to the repository.
"""

from __future__ import annotations

import argparse
import ast
import csv
import math
import os
import re
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mapf_env.core.grid import GridMap  # noqa: E402
from mapf_env.core.instance import Instance  # noqa: E402
from mapf_env.core.scenario import Scenario  # noqa: E402
from mapf_env.maps import load_map, load_scenario  # noqa: E402
from mapf_env.planners import available_planners, make_planner, validate_solution  # noqa: E402
from mapf_env.planners.validate import sum_of_costs  # noqa: E402
from mapf_env.policies.factory import parse_planner_spec  # noqa: E402

# Measured with the authors' C++ code on the reference machine kind (2 cores), standard selection,
# warehouse-10-20-10-2-1 even-1..5, 60 s limit (issue 3).
CPP_PBS_MEDIAN_S = {10: 0.0014, 30: 0.0079, 50: 0.021, 100: 0.13}
CPP_CBSH2_MEDIAN_S = {10: 0.001, 30: 0.013, 50: 0.057, 100: 0.75}
# lacam3 first solution, first N rows of even-1..5 (issue 12; benchmarks/lacam.py runs it live)
CPP_LACAM3_FIRST_S = {100: 0.525, 200: 0.447, 300: 0.834, 400: 1.3, 450: 1.25}
# EECBS w = 1.2 (issue 12; N = 400: 4/5 solved, the median over the five with a timeout)
CPP_EECBS_MEDIAN_S = {100: 0.113, 200: 0.516, 300: 1.97, 400: 7.53}
CPP_REFERENCE = {"pbs": ("C++ PBS", CPP_PBS_MEDIAN_S), "cbs": ("C++ CBSH2-RTC", CPP_CBSH2_MEDIAN_S),
                 "lacam": ("C++ lacam3", CPP_LACAM3_FIRST_S),
                 "eecbs": ("C++ EECBS", CPP_EECBS_MEDIAN_S)}
# Optimal SOC (CBSH2-RTC), standard selection: (scenario tag, N) -> SOC.
OPTIMAL_SOC = {("even-1", 10): 869, ("even-1", 30): 2658, ("even-1", 50): 4822,
               ("even-1", 100): 9782, ("even-2", 50): 4912, ("even-3", 50): 4146,
               ("even-5", 30): 2632}
REFERENCE_MAP = "warehouse-10-20-10-2-1"

FIELDS = ["map", "scenario", "selection", "agents", "planner", "status", "runtime_s", "soc",
          "makespan", "hl_generated", "hl_expanded", "ll_generated", "ll_expanded", "ll_calls",
          "valid", "optimal_soc", "soc_gap_pct", "lower_bound", "cpu_s", "ct_nodes"]


@dataclass
class Row:
    map: str
    scenario: str
    selection: str
    agents: int
    planner: str
    status: str
    runtime_s: float
    soc: int
    makespan: int
    hl_generated: int
    hl_expanded: int
    ll_generated: int
    ll_expanded: int
    ll_calls: int
    valid: str
    optimal_soc: int | None
    soc_gap_pct: float | None
    lower_bound: int = -1  # the bound a planner proved (EECBS: SOC <= w x this)
    cpu_s: float = float("nan")  # CPU seconds of the solve (the C++ EECBS reports only these)
    ct_nodes: int = -1  # EECBS: CT nodes put on its lists (bypass children are not; the C++'s count)

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in FIELDS}


# -- command line ---------------------------------------------------------------------------------
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("--planner", action="append", default=None,
                        help=f"planner name, repeatable (available: {available_planners()}); "
                             "default pbs")
    parser.add_argument("--opt", action="append", default=[], metavar="[PLANNER:]KEY=VALUE",
                        help="planner option (Python literal or string); 'pbs:max_hl_nodes=1000' "
                             "applies to one planner, 'key=value' to all")
    parser.add_argument("--data", default=None, help="MovingAI data folder")
    parser.add_argument("--map", default=REFERENCE_MAP, help="map name (file stem)")
    parser.add_argument("--scen", default="even-1..5",
                        help="comma-separated scenario tags: 'even-1..5' ranges, globs "
                             "('random-*'), or plain tags ('even-2')")
    parser.add_argument("--agents", default="10,30,50,100",
                        help="comma-separated agent counts")
    parser.add_argument("--selection", choices=("first-n", "buckets", "both"), default="first-n")
    parser.add_argument("--time-limit", type=float, default=60.0, help="seconds per call")
    parser.add_argument("--seed", type=int, default=0, help="seed passed to every solve")
    parser.add_argument("--repeat", type=int, default=1,
                        help="solve each instance this many times and report the fastest run "
                             "(robust timing on a shared machine); default 1")
    parser.add_argument("--csv", default=None, help="write all rows to this CSV file")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--cpp-eecbs", default=None, metavar="BINARY",
                        help="also run the authors' EECBS binary (built outside the repository) "
                             "on every instance of planner eecbs, same limit and w, rows "
                             "'eecbs-c++'")
    args = parser.parse_args(argv)
    args.planner = args.planner or ["pbs"]
    # a planner may carry options, "pibt:swap=false", to run one planner in several variants
    unknown = [p for p in args.planner if p.split(":")[0].lower() not in available_planners()]
    if unknown:
        parser.error(f"unknown planner(s) {unknown}; available: {available_planners()}")
    try:
        args.agents = [int(a) for a in str(args.agents).split(",") if a.strip()]
    except ValueError:
        parser.error(f"expected comma-separated integers for --agents, found {args.agents!r}")
    if not args.agents or min(args.agents) < 1:
        parser.error("expected at least one positive agent count")
    if args.repeat < 1:
        parser.error(f"expected --repeat >= 1, found {args.repeat}")
    try:
        args.options = planner_options(args.planner, args.opt)
    except ValueError as err:
        parser.error(str(err))
    return args


def parse_value(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def planner_options(planners: list[str], specs: list[str]) -> dict[str, dict]:
    """``{planner: {key: value}}`` from ``[planner:]key=value`` strings."""
    options: dict[str, dict] = {p: {} for p in planners}
    for spec in specs:
        if "=" not in spec:
            raise ValueError(f"expected --opt [PLANNER:]KEY=VALUE, found {spec!r}")
        key, value = spec.split("=", 1)
        targets = planners
        if ":" in key:
            name, key = key.split(":", 1)
            if name not in options:
                raise ValueError(f"--opt {spec!r} names planner {name!r}, which is not selected")
            targets = [name]
        for name in targets:
            options[name][key.strip()] = parse_value(value.strip())
    return options


def data_folder(arg: str | None) -> Path:
    folder = Path(arg or os.environ.get("MAPF_ENV_DATA") or REPO / ".." / "shared" / "movingai")
    folder = folder.resolve()
    if not (folder / "maps").is_dir():
        raise SystemExit(f"expected a MovingAI data folder with maps/ at {folder} "
                         "(set --data or MAPF_ENV_DATA)")
    return folder


def scenario_files(folder: Path, map_name: str, spec: str) -> list[tuple[str, Path]]:
    """``(tag, path)`` for every scenario matching the comma-separated ``spec``."""
    found: dict[str, Path] = {}
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        match = re.fullmatch(r"(\w+)-(\d+)\.\.(\d+)", part)
        tags = ([f"{match[1]}-{k}" for k in range(int(match[2]), int(match[3]) + 1)]
                if match else [part])
        for tag in tags:
            hits = sorted(folder.glob(f"scen-*/{map_name}-{tag}.scen"))
            if not hits:
                raise SystemExit(f"expected scenario files {map_name}-{tag}.scen under "
                                 f"{folder}/scen-*, found none")
            for hit in hits:
                found.setdefault(hit.stem[len(map_name) + 1:], hit)
    return sorted(found.items(), key=lambda item: _natural_key(item[0]))


def _natural_key(text: str) -> list:
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", text)]


def select(scenario: Scenario, grid: GridMap, agents: int, selection: str) -> Instance | None:
    """The instance of ``agents`` agents under ``selection``; None if the file has too few."""
    if selection == "first-n":
        if agents > scenario.num_agents:
            return None
        return scenario.instance(grid, num_agents=agents)
    buckets = scenario.bucket_ids()
    counts = np.cumsum([int((scenario.buckets == b).sum()) for b in range(int(buckets.max()) + 1)])
    enough = np.flatnonzero(counts >= agents)
    if enough.size == 0:
        return None
    k = int(enough[0]) + 1
    return scenario.instance(grid, num_agents=agents, buckets=range(k))


# -- running --------------------------------------------------------------------------------------
def warm_up(planners: dict[str, object]) -> float:
    """Solve a tiny instance with every planner (compiles or loads the numba kernels)."""
    started = time.perf_counter()
    grid = GridMap.from_ascii("....\n.@@.\n....")
    instance = Instance(grid, np.array([0, 3, 8]), np.array([3, 0, 11]))
    for planner in planners.values():
        planner.solve(instance, time_limit=60.0, seed=0)
    return time.perf_counter() - started


def run_one(planner, name: str, instance: Instance, *, map_name: str, tag: str, selection: str,
            time_limit: float, seed: int, repeat: int = 1) -> Row:
    runs, cpu = [], []
    for _ in range(repeat):
        started = time.process_time()
        runs.append(planner.solve(instance, time_limit=time_limit, seed=seed))
        cpu.append(time.process_time() - started)
    best = min(range(repeat), key=lambda k: runs[k].stats.runtime_s)
    result = runs[best]
    stats = result.stats
    valid = "-"
    if result.solved:
        errors = validate_solution(instance, result.paths)
        valid = "ok" if not errors else f"INVALID: {errors[0]}"
        if not errors and sum_of_costs(result.paths) != stats.sum_of_costs:
            valid = f"INVALID: stats SOC {stats.sum_of_costs} != {sum_of_costs(result.paths)}"
    optimal = OPTIMAL_SOC.get((tag, instance.num_agents)) if (
        map_name == REFERENCE_MAP and selection == "first-n") else None
    gap = (None if optimal is None or not result.solved
           else 100.0 * (stats.sum_of_costs - optimal) / optimal)
    return Row(map_name, tag, selection, instance.num_agents, name, result.status,
               stats.runtime_s, stats.sum_of_costs, stats.makespan, stats.hl_generated,
               stats.hl_expanded, stats.ll_generated, stats.ll_expanded, stats.ll_calls, valid,
               optimal, gap, stats.lower_bound, cpu[best],
               int(stats.extra.get("ct_nodes", -1)))


def run_cpp_eecbs(binary: str, map_path: Path, scen_path: Path, instance: Instance, *,
                  w: float, time_limit: float, tag: str, map_name: str) -> Row:
    """The authors' EECBS on the first N rows of the same file (its CSV output: runtime,
    HL expanded/generated, LL expanded/generated, solution cost, min f value); its paths are
    not read back, so ``valid`` is ``-``. Its runtime is CPU time (it times itself with
    ``clock()``, after loading the map and its distance tables), so the row's ``runtime_s``
    and ``cpu_s`` are that figure; on a loaded machine compare it with our ``cpu_s``."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "stats.csv"
        cmd = [binary, "-m", str(map_path), "-a", str(scen_path), "-k", str(instance.num_agents),
               "-t", str(time_limit), "--suboptimality", str(w), "-o", str(out), "-s", "0"]
        started = time.perf_counter()
        # its cutoff is CPU time, checked between CT nodes only: the wall-clock guard leaves
        # room for a loaded machine (a process there gets a fraction of a core) and overruns
        try:
            subprocess.run(cmd, check=True, capture_output=True, timeout=3 * time_limit + 30)
            values = out.read_text().splitlines()[-1].split(",")
        except subprocess.TimeoutExpired:
            values = [str(time.perf_counter() - started), "0", "0", "0", "0", "-1", "-1"]
    runtime, hl_exp, hl_gen, ll_exp, ll_gen, soc, lb = (float(v) for v in values[:7])
    solved = soc >= 0 and runtime < time_limit
    return Row(map_name, tag, "first-n", instance.num_agents, "eecbs-c++",
               "solved" if solved else "timeout", runtime, int(soc) if solved else -1, -1,
               int(hl_gen), int(hl_exp), int(ll_gen), int(ll_exp), 0, "-", None, None, int(lb),
               runtime, int(hl_gen))


class Progress:
    """tqdm when installed (and wanted), else one plain line per finished run on stderr."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.bar = total, 0, None
        self.enabled = enabled
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, file=sys.stderr, unit="run", leave=False)

    def start(self, label: str) -> None:
        if self.bar is not None:
            self.bar.set_description(label)

    def finish(self, label: str, outcome: str) -> None:
        self.done += 1
        if self.bar is not None:
            self.bar.update(1)
        elif self.enabled:
            print(f"[{self.done}/{self.total}] {label}: {outcome}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# -- output ---------------------------------------------------------------------------------------
def print_rows(rows: list[Row]) -> None:
    header = (f"{'scenario':<10} {'selection':<9} {'N':>4} {'planner':<8} {'status':<10} "
              f"{'runtime_s':>10} {'cpu_s':>8} {'SOC':>7} {'mksp':>5} {'HL gen':>7} {'HL exp':>7} "
              f"{'LL gen':>9} {'LL exp':>9} {'gap%':>6} {'bound':>7} valid")
    print(header)
    print("-" * len(header))
    for r in rows:
        gap = "" if r.soc_gap_pct is None else f"{r.soc_gap_pct:.2f}"
        print(f"{r.scenario:<10} {r.selection:<9} {r.agents:>4} {r.planner:<8} {r.status:<10} "
              f"{r.runtime_s:>10.4f} {r.cpu_s:>8.3f} {r.soc:>7} {r.makespan:>5} {r.hl_generated:>7} "
              f"{r.hl_expanded:>7} {r.ll_generated:>9} {r.ll_expanded:>9} {gap:>6} "
              f"{r.lower_bound:>7} {r.valid}")


def print_summary(rows: list[Row], map_name: str) -> None:
    print()
    print("summary: median runtime over scenarios; 'C++ ref' = median of the authors' C++ code "
          "(PBS for pbs, CBSH2-RTC for cbs: issue 3; lacam3 first solution for lacam: issue 12) "
          "on even-1..5, standard selection; "
          "ratio = median / C++ ref; cpu ratio = median CPU seconds / C++ ref (the EECBS "
          "reference figures are the C++'s own clock(), CPU time)")
    header = (f"{'planner':<8} {'selection':<9} {'N':>4} {'solved':>7} {'median_s':>9} "
              f"{'max_s':>8} {'cpu_med':>8} {'mean SOC':>9} {'C++ ref':>8} {'ratio':>6} "
              f"{'cpu ratio':>9}")
    print(header)
    print("-" * len(header))
    keys = sorted({(r.planner, r.selection, r.agents) for r in rows})
    for planner, selection, agents in keys:
        group = [r for r in rows if (r.planner, r.selection, r.agents) == (planner, selection,
                                                                           agents)]
        solved = [r for r in group if r.status == "solved"]
        times = [r.runtime_s for r in group if r.status != "error"] or [float("nan")]
        median = statistics.median(times)
        cpu_times = [r.cpu_s for r in group if r.status != "error"] or [float("nan")]
        cpu_median = statistics.median(cpu_times)
        soc = f"{statistics.mean(r.soc for r in solved):.1f}" if solved else "-"
        comparable = (map_name == REFERENCE_MAP and selection == "first-n"
                      and all(r.scenario.startswith("even-") for r in group))
        reference = CPP_REFERENCE.get(planner, ("", {}))[1]
        cpp = reference.get(agents) if comparable else None
        cpp_text = "" if cpp is None else f"{cpp:.4f}"
        ratio = "" if cpp is None or len(solved) < len(group) else f"{median / cpp:.2f}"
        cpu_ratio = ("" if cpp is None or len(solved) < len(group) or math.isnan(cpu_median)
                     else f"{cpu_median / cpp:.2f}")
        print(f"{planner:<8} {selection:<9} {agents:>4} {len(solved):>3}/{len(group):<3} "
              f"{median:>9.4f} {max(times):>8.3f} {cpu_median:>8.3f} {soc:>9} {cpp_text:>8} "
              f"{ratio:>6} {cpu_ratio:>9}")
    print_cpp_comparison(rows)


def print_cpp_comparison(rows: list[Row]) -> None:
    """Ours against the C++ EECBS of the same run, on CPU time (the only time the C++ reports;
    a run past the limit counts with its time in the medians). CT nodes: those put on the
    search lists (children tested for a bypass and dropped are not counted, as in the C++)."""
    cpp = {(r.scenario, r.agents): r for r in rows if r.planner == "eecbs-c++"}
    if not cpp:
        return
    ours_names = sorted({r.planner for r in rows if r.planner.split(":")[0] == "eecbs"
                         and r.planner != "eecbs-c++"})
    print()
    print("EECBS against the C++ of the same run (CPU seconds; SOC only where both solved)")
    header = (f"{'planner':<8} {'N':>4} {'solved':>7} {'C++ solved':>10} {'cpu_med':>8} "
              f"{'C++ med':>8} {'ratio':>6} {'CT gen':>7} {'C++ CT':>7} {'SOC<=C++':>9} "
              f"{'SOC/bound max':>13}")
    print(header)
    print("-" * len(header))
    for name in ours_names:
        for agents in sorted({r.agents for r in rows if r.planner == name}):
            ours = [r for r in rows if r.planner == name and r.agents == agents]
            theirs = [cpp[(r.scenario, agents)] for r in ours if (r.scenario, agents) in cpp]
            if not theirs:
                continue
            ok = [r for r in ours if r.status == "solved"]
            ok_cpp = [r for r in theirs if r.status == "solved"]
            both = [(a, cpp[(a.scenario, agents)]) for a in ok
                    if cpp[(a.scenario, agents)].status == "solved"]
            ours_med = statistics.median(r.cpu_s for r in ours)
            cpp_med = statistics.median(r.cpu_s for r in theirs)
            better = sum(a.soc <= b.soc for a, b in both)
            bound = max((r.soc / r.lower_bound for r in ok if r.lower_bound > 0), default=0.0)
            print(f"{name:<8} {agents:>4} {len(ok):>3}/{len(ours):<3} {len(ok_cpp):>6}/{len(theirs):<3} "
                  f"{ours_med:>8.3f} {cpp_med:>8.3f} {ours_med / cpp_med:>6.2f} "
                  f"{statistics.median(r.ct_nodes for r in ours):>7.0f} "
                  f"{statistics.median(r.ct_nodes for r in theirs):>7.0f} "
                  f"{better:>5}/{len(both):<3} {bound:>13.3f}")


def write_csv(path: str, rows: list[Row]) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow(row.as_dict())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    folder = data_folder(args.data)
    map_path = folder / "maps" / f"{args.map}.map"
    if not map_path.is_file():
        raise SystemExit(f"expected map file {map_path}, found none")
    grid = load_map(map_path)
    scen_paths = dict(scenario_files(folder, args.map, args.scen))
    scenarios = [(tag, load_scenario(path)) for tag, path in scen_paths.items()]
    selections = ["first-n", "buckets"] if args.selection == "both" else [args.selection]
    planners = {}
    for name in args.planner:
        base, spec_options = parse_planner_spec(name)
        planners[name] = make_planner(base, **spec_options, **args.options[name])

    print("warming up numba kernels on a tiny instance ... ", end="", flush=True)
    print(f"done in {warm_up(planners):.1f} s (not included in any runtime)")
    print(f"map {args.map}, scenarios {[t for t, _ in scenarios]}, selections {selections}, "
          f"agents {args.agents}, time limit {args.time_limit:g} s, planners "
          f"{[repr(p) for p in planners.values()]}"
          + (f", runtime = fastest of {args.repeat} runs" if args.repeat > 1 else ""))

    jobs = [(tag, scen, sel, n, name) for tag, scen in scenarios for sel in selections
            for n in args.agents for name in planners]
    progress = Progress(len(jobs), enabled=not args.no_progress)
    rows: list[Row] = []
    skipped = []
    for tag, scen, selection, agents, name in jobs:
        label = f"{name} {tag} {selection} N={agents}"
        progress.start(label)
        instance = select(scen, grid, agents, selection)
        if instance is None:
            skipped.append(f"{tag} {selection} N={agents}")
            progress.finish(label, "skipped")
            continue
        try:
            row = run_one(planners[name], name, instance, map_name=args.map, tag=tag,
                          selection=selection, time_limit=args.time_limit, seed=args.seed,
                          repeat=args.repeat)
        except Exception as err:  # a crashing planner must not lose the other rows
            row = Row(args.map, tag, selection, agents, name, "error", float("nan"), -1, -1,
                      0, 0, 0, 0, 0, f"ERROR: {type(err).__name__}: {err}", None, None)
        rows.append(row)
        progress.finish(label, f"{row.status} in {row.runtime_s:.3f} s")
        if args.cpp_eecbs and name.split(":")[0] == "eecbs" and selection == "first-n":
            w = float(getattr(planners[name], "suboptimality", 1.2))
            rows.append(run_cpp_eecbs(args.cpp_eecbs, map_path, scen_paths[tag], instance, w=w,
                                      time_limit=args.time_limit, tag=tag, map_name=args.map))
    progress.close()

    print_rows(rows)
    if rows:
        print_summary(rows, args.map)
    for item in sorted(set(skipped)):
        print(f"skipped (not enough agents in the file): {item}")
    if args.csv:
        write_csv(args.csv, rows)
        print(f"wrote {len(rows)} rows to {args.csv}")
    invalid = [r for r in rows if r.valid.startswith(("INVALID", "ERROR"))]
    if invalid:
        print(f"ERROR: {len(invalid)} run(s) with an invalid solution or a crash",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
