"""PIBT and LaCAM* on warehouse maps, side by side with the authors' C++ lacam3 in the same run.

Sections (each optional):

1. ``pibt``: PIBT plain and with swap on the first N rows of each scenario, ``--pibt-steps``
   steps at most: success, SOC / lower bound (lower bound = sum of BFS distances), and the
   median time of one step (greedy preferences + kernel) at the largest N.
2. ``first``: LaCAM's first solution (``anytime=False``) and lacam3 ``--no-star`` on the same
   instances, alternating. Our time includes the BFS distance tables (computed fresh, as lacam3's
   times include its own); lacam3's time is its reported ``comp_time``.
3. ``anytime``: LaCAM* ``anytime=True`` and lacam3 (default, anytime with refiners) for
   ``--time-limit`` seconds on ``--anytime-scen`` at ``--anytime-agents``: SOC at the end.
4. ``generated``: ``scenarios.generate`` instances (random kind) on generated warehouse maps,
   ``spec:agents`` pairs; lacam3 reads them from files written to a temporary folder.

Every solution of ours is checked with ``validate_solution``. CPU seconds are printed next to
wall seconds because the machine may be shared (lacam3 runs 10 PIBT threads and 4 refiners;
its CPU time can exceed its wall time).

Example (the docs/planners.md table)::

    nice python benchmarks/lacam.py --lacam3 /work/ext/lacam3/build/main --time-limit 10

``--cpu-clock`` makes every clock of this process read CPU time (the planners' deadlines
included), an estimate of an idle core on a shared machine; lacam3 keeps its own clock.
"""

from __future__ import annotations

import argparse
import ast
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mapf_env.core.instance import _MATRIX_CACHE, Instance  # noqa: E402
from mapf_env.maps import load_map, load_scenario, warehouse  # noqa: E402
from mapf_env.maps.movingai import write_map, write_scenario  # noqa: E402
from mapf_env.maps.scenarios import generate  # noqa: E402
from mapf_env.planners import make_planner, validate_solution  # noqa: E402
from mapf_env.planners.pibt import (  # noqa: E402
    PIBTScratch,
    greedy_preferences,
    init_priorities,
    pibt_step,
    update_priorities,
)

MAP = "warehouse-10-20-10-2-1"
# issue 12: lacam3 on this machine kind, first N rows of even-1..5, median over the files
LACAM3_FIRST_S = {100: 0.525, 200: 0.447, 300: 0.834, 400: 1.3, 450: 1.25}
LACAM3_SOC_EVEN1 = {100: (9850, 9847), 300: (32745, 31323), 400: (46443, 43855)}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=os.environ.get("MAPF_ENV_DATA",
                                                    str(REPO / ".." / "shared" / "movingai")))
    p.add_argument("--lacam3", default=None, help="path of the lacam3 'main' binary (optional)")
    p.add_argument("--sections", default="pibt,first,anytime,generated")
    p.add_argument("--agents", default="100,200,300,400,450")
    p.add_argument("--scen", default="1,2,3,4,5", help="even-K scenario numbers")
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("--pibt-steps", type=int, default=1000)
    p.add_argument("--anytime-scen", type=int, default=1)
    p.add_argument("--anytime-agents", default="100,300,400")
    p.add_argument("--generated", default="10-20-10-2-1:1000,10-20-10-2-1:2000,20-40-10-2-2:4000")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cpu-clock", action="store_true",
                   help="estimate for an idle core: every clock of this process (our deadlines "
                        "and timers) reads CPU time; lacam3's figures stay its own")
    p.add_argument("--opt", action="append", default=[], metavar="KEY=VALUE",
                   help="LaCAM option for the first/generated sections (repeatable)")
    p.add_argument("--lacam3-seed", type=int, default=None,
                   help="lacam3's seed (default: --seed), e.g. to hold lacam3 at seed 0 while "
                        "ours runs other seeds")
    p.add_argument("--lacam3-seeds", default="",
                   help="first section: also run lacam3 --no-star with these seeds (comma-"
                        "separated) and count the files where that seed's SOC is <= the "
                        "--lacam3-seed run's: the noise floor of a per-file comparison")
    args = p.parse_args(argv)
    args.agents = [int(a) for a in args.agents.split(",") if a]
    args.scen = [int(k) for k in args.scen.split(",") if k]
    args.anytime_agents = [int(a) for a in args.anytime_agents.split(",") if a]
    args.sections = set(args.sections.split(","))
    args.lacam3_seeds = [int(k) for k in args.lacam3_seeds.split(",") if k.strip()]
    if args.lacam3_seed is None:
        args.lacam3_seed = args.seed
    args.lacam_opts = {}
    for item in args.opt:
        key, _, value = item.partition("=")
        args.lacam_opts[key] = ast.literal_eval(value)
    return args


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_lacam3(binary: str, map_path: Path, scen_path: Path, n: int, limit: float, seed: int,
               star: bool) -> dict:
    """One lacam3 run; its result file's ``key=value`` lines plus wall and CPU seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.txt"
        cmd = [binary, "-m", str(map_path), "-i", str(scen_path), "-N", str(n), "-t",
               str(limit), "-s", str(seed), "-o", str(out)] + ([] if star else ["--no-star"])
        cpu0, t0 = children_cpu(), time.perf_counter()
        subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=limit * 3 + 30)
        wall, cpu = time.perf_counter() - t0, children_cpu() - cpu0
        result = {"wall": wall, "cpu": cpu}
        if out.exists():
            for line in out.read_text().splitlines():
                key, sep, value = line.partition("=")
                if sep and key in ("solved", "soc", "soc_lb", "comp_time", "sum_of_loss",
                                   "comp_time_initial_solution", "cost_initial_solution"):
                    result[key] = int(value)
    return result


def fresh(instance: Instance) -> Instance:
    """The same instance without any cached distance tables, so that the planner's time
    includes building them (lacam3's times include its own)."""
    _MATRIX_CACHE.clear()
    return Instance(instance.grid, instance.starts, instance.goals, name=instance.name)


def solve(planner, instance: Instance, limit: float, seed: int) -> dict:
    instance = fresh(instance)
    cpu0, t0 = time.process_time(), time.perf_counter()
    result = planner.solve(instance, time_limit=limit, seed=seed)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    errors = validate_solution(instance, result.paths) if result.solved else []
    if errors:
        raise SystemExit(f"INVALID solution: {errors[0]}")
    return {"status": result.status, "wall": wall, "cpu": cpu,
            "soc": result.stats.sum_of_costs, "lb": result.stats.lower_bound,
            "first_s": result.stats.extra.get("first_solution_s", wall),
            "first_soc": result.stats.extra.get("first_sum_of_costs", -1),
            "first_sol": result.stats.extra.get("first_sum_of_loss", -1)}


def med(values: list[float]) -> str:
    return f"{statistics.median(values):.3f}" if values else "-"


def soc_ratio(ours: list[int], cpp: list[int]) -> str:
    if not ours or len(ours) != len(cpp):
        return "-"
    return f"{statistics.mean(ours) / statistics.mean(cpp):.3f}"


def section_pibt(args, grid, scens) -> None:
    print("\n## PIBT (first N rows, at most", args.pibt_steps, "steps)")
    print("| N | plain solved | plain SOC/LB | swap solved | swap SOC/LB | swap median s |")
    print("|---|---|---|---|---|---|")
    for n in args.agents:
        row = {}
        for swap in (False, True):
            planner = make_planner("pibt", swap=swap, max_steps=args.pibt_steps)
            solved, ratios, times, files = 0, [], [], 0
            for scen in scens:
                if scen.num_agents < n:
                    continue
                files += 1
                inst = scen.instance(grid, num_agents=n)
                r = solve(planner, inst, 60.0, args.seed)
                if r["status"] == "solved":
                    solved += 1
                    ratios.append(r["soc"] / r["lb"])
                    times.append(r["wall"])
            ratio = f"{statistics.mean(ratios):.3f}" if ratios else "-"
            row[swap] = (f"{solved}/{files}", ratio, med(times))
        print(f"| {n} | {row[False][0]} | {row[False][1]} | {row[True][0]} | {row[True][1]} "
              f"| {row[True][2]} |", flush=True)
    n = max(args.agents)
    scen = next(s for s in scens if s.num_agents >= n)
    inst = scen.instance(grid, num_agents=n)
    for swap in (False, True):
        print(f"PIBT one step at N = {n} (swap={swap}): median "
              f"{step_time(inst, swap, args.seed) * 1e3:.3f} ms (greedy preferences + kernel, "
              f"over a {args.pibt_steps}-step run on {inst.name or 'even-1'})", flush=True)


def step_time(inst: Instance, swap: bool, seed: int) -> float:
    grid, dist, n = inst.grid, inst.goal_distances(), inst.num_agents
    rng = np.random.default_rng(seed)
    cells = inst.starts.copy()
    prios = init_priorities(inst.shortest_path_lengths(), grid.num_cells)
    scratch, prefs = PIBTScratch(grid.num_cells, n), np.empty((n, 5))
    out = np.empty(n, dtype=np.int32)
    times = []
    for _ in range(300):
        at_goal = cells == inst.goals
        if at_goal.all():
            break
        t0 = time.perf_counter()
        update_priorities(prios, at_goal)
        greedy_preferences(grid.neighbors, cells, dist, rng=rng, out=prefs)
        pibt_step(grid.neighbors, cells, prefs, prios, swap=swap, goal_dist=dist,
                  scratch=scratch, out=out)
        times.append(time.perf_counter() - t0)
        cells = out.copy()
    return float(np.median(times))


def section_first(args, grid, scens, map_path, scen_paths) -> None:
    print(f"\n## LaCAM first solution vs lacam3 --no-star (limit {args.time_limit:g} s)")
    other = "".join(f" | lacam3 -s {k} <= -s {args.lacam3_seed}" for k in args.lacam3_seeds)
    print("| N | files | ours solved | ours median s (wall / CPU) | lacam3 solved "
          "| lacam3 median s (comp_time / CPU) | lacam3 in issue | ours SOC even-1 "
          "| lacam3 SOC even-1 | mean SOC ours / lacam3 | files ours <= lacam3 "
          f"| mean raw / lacam3 | files raw <= lacam3 | SOL ours / lacam3{other} |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(args.lacam3_seeds))
    totals = {"files": 0, "ours": 0, "raw": 0, **{k: 0 for k in args.lacam3_seeds}}
    planner = make_planner("lacam", anytime=False, **args.lacam_opts)
    print(f"ours: {planner!r}")
    for n in args.agents:
        ours_t, ours_c, cpp_t, cpp_c, ours_ok, cpp_ok, files = [], [], [], [], 0, 0, 0
        soc1 = cpp1 = "-"
        ours_soc, cpp_soc = [], []
        pairs = []  # (ours, ours raw, lacam3) first SOC per file where both solved
        ours_raw = []
        sol = []  # (ours, lacam3) sum of loss of the search's first solution
        seed_pairs: dict[int, list[tuple[int, int]]] = {k: [] for k in args.lacam3_seeds}
        for scen, path in zip(scens, scen_paths, strict=True):
            if scen.num_agents < n:
                continue
            files += 1
            inst = scen.instance(grid, num_agents=n)
            r = solve(planner, inst, args.time_limit, args.seed)
            if r["status"] == "solved":
                ours_ok += 1
                ours_t.append(r["wall"])
                ours_c.append(r["cpu"])
                ours_soc.append(r["soc"])
                ours_raw.append(r["first_soc"])
                if path.stem.endswith("even-1"):
                    soc1 = str(r["soc"])
            if args.lacam3:
                c = run_lacam3(args.lacam3, map_path, path, n, args.time_limit, args.lacam3_seed,
                               False)
                if c.get("solved"):
                    cpp_ok += 1
                    cpp_t.append(c["comp_time"] / 1000.0)
                    cpp_c.append(c["cpu"])
                    cpp_soc.append(c["soc"])
                    if path.stem.endswith("even-1"):
                        cpp1 = str(c["soc"])
                    if r["status"] == "solved":
                        pairs.append((r["soc"], r["first_soc"], c["soc"]))
                        sol.append((r["first_sol"], c["sum_of_loss"]))
                    for k in args.lacam3_seeds:
                        o = run_lacam3(args.lacam3, map_path, path, n, args.time_limit, k, False)
                        if o.get("solved"):
                            seed_pairs[k].append((o["soc"], c["soc"]))
        print(f"| {n} | {files} | {ours_ok}/{files} | {med(ours_t)} / {med(ours_c)} | "
              f"{cpp_ok}/{files if args.lacam3 else 0} | {med(cpp_t)} / {med(cpp_c)} | "
              f"{LACAM3_FIRST_S.get(n, '-')} | {soc1} | {cpp1} | {soc_ratio(ours_soc, cpp_soc)} | "
              f"{sum(a <= c for a, _, c in pairs)}/{len(pairs)} | "
              f"{soc_ratio([b for _, b, _ in pairs], [c for _, _, c in pairs])} | "
              f"{sum(b <= c for _, b, c in pairs)}/{len(pairs)} | "
              f"{soc_ratio([a for a, _ in sol], [b for _, b in sol])} |"
              + "".join(f" {sum(a <= b for a, b in v)}/{len(v)} |" for v in seed_pairs.values()),
              flush=True)
        totals["files"] += len(pairs)
        totals["ours"] += sum(a <= c for a, _, c in pairs)
        totals["raw"] += sum(b <= c for _, b, c in pairs)
        for k, v in seed_pairs.items():
            totals[k] += sum(a <= b for a, b in v)
        print("  per file SOC ours (search's own first SOC): "
              + ", ".join(f"{a} ({b})" for a, b in zip(ours_soc, ours_raw, strict=True))
              + "; lacam3: " + ", ".join(str(c) for c in cpp_soc), flush=True)
    if args.lacam3:
        print(f"all files: ours <= lacam3 {totals['ours']}/{totals['files']}, raw search <= "
              f"lacam3 {totals['raw']}/{totals['files']}"
              + "".join(f", lacam3 -s {k} <= -s {args.lacam3_seed} {totals[k]}/{totals['files']}"
                        for k in args.lacam3_seeds), flush=True)


def section_anytime(args, grid, scens, map_path, scen_paths) -> None:
    k = args.anytime_scen
    print(f"\n## Anytime, even-{k}, {args.time_limit:g} s: SOC first -> final")
    print("| N | ours first | ours final | lacam3 final (this run) | lacam3 issue first / 10 s |")
    print("|---|---|---|---|---|")
    scen, path = scens[k - 1], scen_paths[k - 1]
    planner = make_planner("lacam", anytime=True)
    for n in args.anytime_agents:
        inst = scen.instance(grid, num_agents=n)
        r = solve(planner, inst, args.time_limit, args.seed)
        cpp = "-"
        if args.lacam3:
            c = run_lacam3(args.lacam3, map_path, path, n, args.time_limit, args.seed, True)
            cpp = str(c.get("soc", "-"))
        ref = LACAM3_SOC_EVEN1.get(n, ("-", "-")) if k == 1 else ("-", "-")
        print(f"| {n} | {r['first_soc']} | {r['soc']} | {cpp} | {ref[0]} / {ref[1]} |",
              flush=True)


def section_generated(args) -> None:
    print(f"\n## Generated instances (scenarios.generate, kind random, seed {args.seed})")
    print(f"| map | N | ours status ({args.time_limit:g} s) | ours s (wall / CPU, incl. tables) "
          "| ours SOC/LB | lacam3 s (comp_time / CPU) | lacam3 SOC/LB |")
    print("|---|---|---|---|---|---|---|")
    planner = make_planner("lacam", anytime=False, **args.lacam_opts)
    print(f"ours: {planner!r}")
    for item in args.generated.split(","):
        spec, n = item.split(":")
        grid = warehouse(spec)
        scen = generate(grid, int(n), kind="random", seed=args.seed)
        inst = scen.instance(grid)
        r = solve(planner, inst, args.time_limit, args.seed)
        ours = (f"{r['wall']:.2f} / {r['cpu']:.2f}",
                f"{r['soc'] / r['lb']:.3f}" if r["status"] == "solved" else "-")
        cpp = ("-", "-")
        if args.lacam3:
            with tempfile.TemporaryDirectory() as tmp:
                map_path = write_map(grid, Path(tmp) / f"{grid.name}.map")
                scen_path = write_scenario(scen, Path(tmp) / "gen.scen")
                c = run_lacam3(args.lacam3, map_path, scen_path, int(n), args.time_limit,
                               args.seed, False)
            if c.get("solved"):
                cpp = (f"{c['comp_time'] / 1000:.2f} / {c['cpu']:.2f}",
                       f"{c['soc'] / c['soc_lb']:.3f}")
            else:
                cpp = (f"not solved / {c['cpu']:.2f}", "-")
        print(f"| warehouse-{spec} | {n} | {r['status']} | {ours[0]} | {ours[1]} | {cpp[0]} "
              f"| {cpp[1]} |", flush=True)


def warm_up() -> None:
    grid = warehouse("10-20-10-2-1")
    inst = generate(grid, 30, kind="random", seed=1).instance(grid)
    for name, opts in (("pibt", {}), ("lacam", {}), ("lacam", {"anytime": True})):
        make_planner(name, **opts).solve(inst, time_limit=2.0, seed=0)
    step_time(inst, True, 0)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.cpu_clock:
        # on a shared machine wall time is several times CPU time, and the planners split their
        # time limit by the wall clock; reading CPU time everywhere approximates one idle core
        time.perf_counter = time.process_time
        print("--cpu-clock: our deadlines and 'wall' columns read CPU time (an estimate for an "
              "idle core)")
    data = Path(args.data)
    map_path = data / "maps" / f"{MAP}.map"
    scen_paths = [data / "scen-even" / f"{MAP}-even-{k}.scen" for k in args.scen]
    grid = load_map(map_path)
    scens = [load_scenario(p) for p in scen_paths]
    t0 = time.perf_counter()
    warm_up()
    print(f"warm-up (numba compile / cache load) {time.perf_counter() - t0:.1f} s, not timed; "
          f"load average at start {os.getloadavg()}")
    if "pibt" in args.sections:
        section_pibt(args, grid, scens)
    if "first" in args.sections:
        section_first(args, grid, scens, map_path, scen_paths)
    if "anytime" in args.sections:
        section_anytime(args, grid, scens, map_path, scen_paths)
    if "generated" in args.sections:
        section_generated(args)
    print(f"\nload average at the end {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
