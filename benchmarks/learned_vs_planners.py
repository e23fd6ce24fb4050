"""CBS, PBS, PIBT, LaCAM, the learned policy with and without the shield, over agent counts.

Two suites, one table (markdown) and one chart each (success rate, SOC / lower bound, per-step
decision time against the agent count):

* ``warehouse``: warehouse-10-20-10-2-1, the first N rows of even-1..5, seeds 0..2 (the seed
  drives the policies' randomness; deterministic planners run once per instance and count for
  every seed), ``max_cycles`` 512. Planners run as experts (``replan="on_deviation"``: plan once,
  follow the plan), a failed call ends the episode (the thesis's protocol).
* ``pogema``: POGEMA's one-shot warehouse (``../shared/pogema-warehouse``): its map and its
  instances (seeds, 32-192 agents), 128 steps, agents stay on their goals. CSR = share of
  episodes that end with every agent on its goal (our ``success``); ISR = share of agents on
  their goals at the end.

Decision time: the evaluator's ``action_time_s`` per step (one ``act`` call, the shield included),
mean over all steps of all episodes, and the maximum; for the planners the first step holds the
whole planning call. ``soc/lb``: sum of costs / sum of single-agent shortest paths, mean over
solved episodes; ``soc/PBS`` and ``soc/LaCAM``: the mean ratio on the episodes both solved;
``first/LaCAM first``: for LaCAM-based policies (``lacam:polish=0``, ``learned:shield=lacam``),
the first planning call's search SOC before LNS polish over plain LaCAM's (does the learned
guidance help LaCAM's search?).

    python benchmarks/learned_vs_planners.py warehouse --agents 100,300,450 --out runs/compare
    python benchmarks/learned_vs_planners.py pogema --agents 32,64,96,128,160,192 --out runs/compare

``--lacam3 BINARY`` (warehouse, first-N only) adds the authors' C++ lacam3 as the pseudo-policy
``lacam3``: its first solution (``--no-star``, seeded with each seed, the same time limit), run
on the same scenario file and agent count, and a ``soc/lacam3`` column (mean ratio on episodes
both solved). lacam3 counts only its own planning time (``comp_time``) as the max step.

    python benchmarks/learned_vs_planners.py warehouse --agents 100,300,450 \
        --policies lacam3,learned --lacam3 /work/ext/lacam3/build/main --out runs/compare
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

import mapf_env
from mapf_env.core.instance import Instance
from mapf_env.errors import ScenarioError
from mapf_env.evaluation import run_episode
from mapf_env.evaluation.runner import selection_kwargs
from mapf_env.maps import load_map
from mapf_env.maps.pogema import experiment_layout, parse_pogema_map, pogema_one_shot
from mapf_env.policies import make_policy

DETERMINISTIC = ("cbs", "pbs", "pp")
DEFAULT_POLICIES = ("cbs,pbs,pibt,pibt:swap=false,lacam,learned,learned:shield=none,"
                    "learned:shield=lacam")
POGEMA = Path(os.environ.get("MAPF_ENV_POGEMA", Path(__file__).resolve().parents[1] / ".." /
                             "shared" / "pogema-warehouse"))


def _policy(spec: str, seed: int, time_limit: float):
    return make_policy(spec, replan="on_deviation", time_limit=time_limit, seed=seed)


def _row(suite, spec, n, instance, seed, rec, env, wall) -> dict:
    steps = max(1, rec.num_steps)
    times = [s.action_time_s for s in rec.steps] or [0.0]
    at_goal = env.unwrapped.at_goal
    plans = [s for s in rec.steps if s.planner_stats is not None]
    first = plans[0].planner_stats.extra.get("first_sum_of_costs", "") if plans else ""
    return {"suite": suite, "policy": spec, "agents": n, "instance": instance, "seed": seed,
            "success": int(rec.success), "isr": float(at_goal.mean()),
            "soc": rec.sum_of_costs, "lb": rec.lower_bound_soc, "steps": rec.num_steps,
            "mean_ms": 1e3 * rec.action_time_s / steps, "max_ms": 1e3 * max(times),
            "aborted": rec.aborted, "wall_s": wall,
            # planner calls, and the first call's search SOC before LNS polish (LaCAM)
            "plans": len(plans), "first_soc": first}


FIELDS = ["suite", "policy", "agents", "instance", "seed", "success", "isr", "soc", "lb",
          "steps", "mean_ms", "max_ms", "aborted", "wall_s", "plans", "first_soc"]


def run_lacam3_row(args, n: int, label: str, seed: int) -> dict:
    """The ``lacam3`` pseudo-policy's row: lacam3 --no-star on the scenario file itself."""
    from lacam import run_lacam3  # benchmarks/lacam.py (this folder is on sys.path)

    data = Path(os.environ.get("MAPF_ENV_DATA", Path(__file__).resolve().parents[1] / ".." /
                               "shared" / "movingai"))
    res = run_lacam3(args.lacam3, data / "maps" / "warehouse-10-20-10-2-1.map",
                     data / "scen-even" / f"{label}.scen", n, args.time_limit, seed, star=False)
    ok = int(res.get("solved", 0)) == 1
    ms = float(res.get("comp_time", 0))
    return {"suite": "warehouse", "policy": "lacam3", "agents": n, "instance": label,
            "seed": seed, "success": int(ok), "isr": 1.0 if ok else 0.0,
            "soc": res.get("soc", 0) if ok else 0, "lb": res.get("soc_lb", 0),
            "steps": 0, "mean_ms": ms, "max_ms": ms, "aborted": not ok,
            "wall_s": res["wall"], "plans": 1, "first_soc": res.get("soc", "") if ok else ""}


def warehouse_cells(args):
    for n in args.agents:
        for f in args.files:
            scen = f"warehouse-10-20-10-2-1-even-{f}"
            kwargs = selection_kwargs(args.selection, n)
            label = scen if args.selection == "first-n" else f"{scen}/{args.selection}"
            yield n, label, (lambda kwargs=kwargs, scen=scen: mapf_env.parallel_env(
                "warehouse-10-20-10-2-1", scen, max_cycles=512, **kwargs)), None


def pogema_cells(args):
    if args.pogema_layout == "experiment":
        yield from _pogema_experiment_cells(args)
        return
    with gzip.open(POGEMA / "mapf_instances.json.gz") as fh:
        data = json.load(fh)
    grid = load_map(str(POGEMA / "wfi_warehouse.map"))
    by_key = {(d["seed"], d["num_agents"]): d for d in data["instances"]}
    for n in args.agents:
        for s in args.pogema_seeds:
            d = by_key[(s, n)]
            starts = grid.cell_ids(np.array(d["starts"]))
            goals = grid.cell_ids(np.array(d["goals"]))
            inst = Instance(grid, starts, goals, name=f"pogema-{n}-{s}")
            yield n, inst.name, (lambda n=n: mapf_env.parallel_env(
                grid, None, num_agents=n, max_cycles=128)), inst


def _pogema_experiment_cells(args):
    """POGEMA 1.4.0's one-shot draws on POGEMA-benchmark's experiment marking (starts in the
    192 station cells, goals beside the shelves, corridors neither: docs/lifelong.md), the
    marking the published one-shot results were run on."""
    text = (POGEMA / "wfi_warehouse.pogema.txt").read_text()
    pmap = parse_pogema_map(experiment_layout(text), name="wfi_warehouse")
    grid = pmap.grid
    for n in args.agents:
        for s in args.pogema_seeds:
            inst = pogema_one_shot(pmap, n, s, name=f"pogema-exp-{n}-{s}")
            yield n, inst.name, (lambda n=n: mapf_env.parallel_env(
                grid, None, num_agents=n, max_cycles=128)), inst


def warm_up(policies: list[str], time_limit: float) -> None:
    """Untimed: numba compiles or loads its caches for every policy (a first call would
    otherwise count seconds of compilation as decision time and may hit the time limit)."""
    for spec in policies:
        if spec == "lacam3":
            continue
        for n in (8, 40):
            env = mapf_env.parallel_env("warehouse-10-20-10-2-1", None, num_agents=n,
                                        max_cycles=16)
            run_episode(env, _policy(spec, 0, time_limit), seed=0)
            env.close()


def run(args) -> list[dict]:
    warm_up(args.policies, args.time_limit)
    rows = []
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"{args.suite}{_suffix(args)}.csv"
    done = set()
    if csv_path.exists() and args.resume:
        with open(csv_path) as fh:
            for r in csv.DictReader(fh):
                rows.append(r)
                done.add((r["policy"], int(r["agents"]), r["instance"], int(r["seed"])))
    cells = warehouse_cells(args) if args.suite == "warehouse" else pogema_cells(args)
    seeds = args.seeds if args.suite == "warehouse" else [0]
    # rewritten with today's columns (a CSV of an older version lacks the last ones)
    fh = open(csv_path, "w", newline="")  # noqa: SIM115 (appended to cell by cell)
    writer = csv.DictWriter(fh, fieldnames=FIELDS, restval="")
    writer.writeheader()
    writer.writerows(rows)
    failed_at: dict[str, int] = {}
    for n, name, make_env, inst in cells:
        for spec in args.policies:
            if spec in failed_at and n > failed_at[spec] and args.skip_larger:
                continue
            for seed in seeds:
                key = (spec, n, name, seed)
                if key in done:
                    continue
                if spec == "lacam3":
                    if args.suite != "warehouse" or args.selection != "first-n" \
                            or not args.lacam3:
                        raise SystemExit("lacam3 needs --lacam3 BINARY, warehouse, first-n")
                    try:
                        make_env()   # the same skip as the other policies' (too few rows)
                    except ScenarioError:
                        break
                    row = run_lacam3_row(args, n, name, seed)
                    rows.append(row)
                    writer.writerow(row)
                    fh.flush()
                    print(f"lacam3 N={n:4d} {name:28s} seed={seed} success={row['success']} "
                          f"soc={row['soc']}", flush=True)
                    continue
                if spec.split(":")[0] in DETERMINISTIC and seed != seeds[0]:
                    continue  # counted for every seed below
                try:
                    env = make_env()
                except ScenarioError as exc:  # even-3 and even-4 hold 430 and 440 rows
                    print(f"skip {name} N={n}: {exc}", flush=True)
                    break
                pol = _policy(spec, seed, args.time_limit)
                t0 = time.perf_counter()
                if inst is not None:
                    rec = _run_instance(env, pol, seed, inst)
                else:
                    rec = run_episode(env, pol, seed=seed, max_planner_failures=1)
                wall = time.perf_counter() - t0
                copies = seeds if spec.split(":")[0] in DETERMINISTIC else [seed]
                for s in copies:
                    row = _row(args.suite, spec, n, name, s, rec, env, wall)
                    rows.append(row)
                    writer.writerow(row)
                fh.flush()
                print(f"{spec:24s} N={n:4d} {name:28s} seed={seed} success={int(rec.success)} "
                      f"soc/lb={rec.sum_of_costs / max(1, rec.lower_bound_soc):.3f} "
                      f"steps={rec.num_steps} wall={wall:.1f}s", flush=True)
                env.close()
                if not rec.success and rec.aborted:
                    failed_at.setdefault(spec, n)
    fh.close()
    return rows


def _run_instance(env, policy, seed, inst):
    """run_episode on a given instance (the env is reset with ``options={"instance": ...}``)."""
    return run_episode(env, policy, seed=seed, max_planner_failures=1,
                       options={"instance": inst})


def summarise(rows: list[dict]) -> tuple[str, dict]:
    groups: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["policy"], int(r["agents"]))].append(r)

    def ref(policy: str) -> dict:
        return {(int(r["agents"]), r["instance"], int(r["seed"])): float(r["soc"])
                for r in rows if r["policy"] == policy and int(r["success"])}

    refs = {"pbs": ref("pbs"), "lacam": ref("lacam"), "pibt": ref("pibt")}
    with_lacam3 = any(r["policy"] == "lacam3" for r in rows)
    if with_lacam3:
        refs["lacam3"] = ref("lacam3")
    first_ref = {(int(r["agents"]), r["instance"], int(r["seed"])): float(r["first_soc"])
                 for r in rows if r["policy"] == "lacam" and r.get("first_soc")}
    extra = " soc/lacam3 |" if with_lacam3 else ""
    lines = ["| policy | N | episodes | success | ISR | soc/lb | soc/PBS | soc/LaCAM | soc/PIBT "
             f"|{extra} first/LaCAM first | mean ms/step | max ms/step |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
             + ("---:|" if with_lacam3 else "")]
    table = {}
    order = {p: k for k, p in enumerate(dict.fromkeys(r["policy"] for r in rows))}
    for (policy, n), rs in sorted(groups.items(), key=lambda x: (x[0][1], order[x[0][0]])):
        ok = [r for r in rs if int(r["success"])]
        ratio = {}
        for name, table_ref in refs.items():
            vals = [float(r["soc"]) / table_ref[k] for r in ok
                    if (k := (n, r["instance"], int(r["seed"]))) in table_ref]
            ratio[name] = (float(np.mean(vals)), len(vals)) if vals else (float("nan"), 0)
        # the planner's own first solution (before LNS polish) against plain LaCAM's
        vals = [float(r["first_soc"]) / first_ref[k] for r in ok if r.get("first_soc")
                and (k := (n, r["instance"], int(r["seed"]))) in first_ref]
        ratio["first"] = (float(np.mean(vals)), len(vals)) if vals else (float("nan"), 0)
        soc_lb = float(np.mean([float(r["soc"]) / float(r["lb"]) for r in ok])) if ok else \
            float("nan")
        mean_ms = float(np.mean([float(r["mean_ms"]) for r in rs]))
        max_ms = float(np.max([float(r["max_ms"]) for r in rs]))
        success = len(ok) / len(rs)
        isr = float(np.mean([float(r["isr"]) for r in rs]))
        table[(policy, n)] = {"success": success, "soc_lb": soc_lb, "mean_ms": mean_ms,
                              "max_ms": max_ms, "isr": isr, **{f"soc_{k}": v[0]
                                                              for k, v in ratio.items()}}

        def fmt(v):
            return "-" if v[1] == 0 else f"{v[0]:.3f} ({v[1]})"
        lines.append(f"| {policy} | {n} | {len(rs)} | {success:.0%} ({len(ok)}) | {isr:.3f} | "
                     f"{soc_lb:.3f} | {fmt(ratio['pbs'])} | {fmt(ratio['lacam'])} | "
                     f"{fmt(ratio['pibt'])} | "
                     + (f"{fmt(ratio['lacam3'])} | " if with_lacam3 else "")
                     + f"{fmt(ratio['first'])} | {mean_ms:.2f} | "
                     f"{max_ms:.1f} |")
    return "\n".join(lines), table


def chart(table: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    policies = list(dict.fromkeys(p for p, _ in table))
    for p in policies:
        ns = sorted(n for q, n in table if q == p)
        for ax, key in zip(axes, ("success", "soc_lb", "mean_ms"), strict=True):
            ax.plot(ns, [table[(p, n)][key] for n in ns], marker="o", label=p)
    for ax, label in zip(axes, ("success rate", "SOC / lower bound (solved)",
                                "decision time per step (ms, mean)"), strict=True):
        ax.set_xlabel("agents")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[2].set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _suffix(args) -> str:
    if args.suite == "pogema":
        return "-experiment" if getattr(args, "pogema_layout", "shared") == "experiment" else ""
    return "" if getattr(args, "selection", "first-n") == "first-n" else f"-{args.selection}"


def _ints(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("suite", choices=("warehouse", "pogema"))
    p.add_argument("--agents", type=_ints, default=None)
    p.add_argument("--policies", default=DEFAULT_POLICIES)
    p.add_argument("--files", type=_ints, default=[1, 2, 3, 4, 5])
    p.add_argument("--selection", choices=("first-n", "buckets"), default="first-n",
                   help="warehouse: the first N rows (default) or the thesis's buckets")
    p.add_argument("--seeds", type=_ints, default=[0, 1, 2])
    p.add_argument("--pogema-seeds", type=_ints, default=list(range(128)))
    p.add_argument("--pogema-layout", choices=("shared", "experiment"), default="shared",
                   help="pogema: the shared instance file (default) or POGEMA 1.4.0's draws on "
                        "the experiment marking the published results used")
    p.add_argument("--time-limit", type=float, default=30.0,
                   help="seconds per planner call (default 30)")
    p.add_argument("--skip-larger", action="store_true",
                   help="skip a policy at larger N once one of its calls failed")
    p.add_argument("--resume", action="store_true", help="keep the rows of an existing CSV")
    p.add_argument("--table-only", action="store_true", help="summarise the CSV, run nothing")
    p.add_argument("--out", default="runs/compare")
    p.add_argument("--lacam3", default=None, metavar="BINARY",
                   help="lacam3's 'main': adds the pseudo-policy lacam3 (module docstring)")
    args = p.parse_args(argv)
    args.policies = args.policies.split(",")
    if args.agents is None:
        args.agents = [100, 300, 450] if args.suite == "warehouse" else [32, 64, 96, 128, 160, 192]
    if args.table_only:
        with open(Path(args.out) / f"{args.suite}{_suffix(args)}.csv") as fh:
            rows = list(csv.DictReader(fh))
    else:
        rows = run(args)
    text, table = summarise(rows)
    print(text)
    out = Path(args.out)
    stem = f"{args.suite}{_suffix(args)}"
    (out / f"{stem}.md").write_text(text + "\n")
    chart(table, out / f"{stem}.png", f"{stem}: learned vs planners")
    return 0


if __name__ == "__main__":
    sys.exit(main())
