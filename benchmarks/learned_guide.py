"""Guide paths in the shield, on VALIDATION instances (never the evaluation files).

Runs policy specs (default: PIBT and the shielded model, each with and without guide paths,
``mapf_env.policies.guide``) on generated instances and prints one markdown table:

* ``warehouse``: warehouse-10-20-10-2-1, generated "even" scenarios with seeds 900 + k (the
  validation instances of docs/rl.md), ``max_cycles`` 512, the policy seeded with k;
* ``pogema``: POGEMA's warehouse on the experiment marking, POGEMA 1.4.0's one-shot draws with
  seeds 1000 + k (the evaluation uses seeds 0-127), 128 steps.

Columns: success, soc/lb (mean over solved episodes), soc over the reference policy's (the
first spec; mean ratio on episodes both solved), mean / max decision ms per step (the max
step holds the guide-path planning).

    python benchmarks/learned_guide.py warehouse --agents 100,300 --seeds 0-5
    python benchmarks/learned_guide.py pogema --agents 64,192 --seeds 0-15
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

import mapf_env
from mapf_env.evaluation import run_episode
from mapf_env.maps import resolve_map, scenarios
from mapf_env.maps.pogema import experiment_layout, parse_pogema_map, pogema_one_shot
from mapf_env.policies import make_policy

POGEMA = Path(__file__).resolve().parents[1] / ".." / "shared" / "pogema-warehouse"
DEFAULT = "pibt,pibt:guide=true,learned,learned:guide=true"


def _ints(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def episodes(suite: str, n: int, seeds: list[int]):
    """``(label, seed, make_env, instance or None)`` of the validation instances."""
    if suite == "warehouse":
        grid = resolve_map("warehouse-10-20-10-2-1")
        for k in seeds:
            scen = scenarios.generate(grid, n, "even", 900 + k)
            yield f"even-{900 + k}", k, (lambda scen=scen: mapf_env.parallel_env(
                grid, scen, num_agents=n, max_cycles=512)), None
        return
    yield from pogema_episodes(n, seeds)


def pogema_episodes(n: int, seeds: list[int], offset: int = 1000, layout: str = "experiment"):
    """``(label, seed, make_env, instance)``: POGEMA 1.4.0's one-shot draw ``offset + k`` on the
    experiment (or ``"raw"``) marking for each ``k`` in ``seeds``, 128 steps (offset 1000:
    validation; 0: the evaluation draws of ``learned_vs_planners.py pogema``)."""
    text = (POGEMA / "wfi_warehouse.pogema.txt").read_text()
    pmap = parse_pogema_map(experiment_layout(text) if layout == "experiment" else text,
                            name="wfi_warehouse")
    grid = pmap.grid
    for k in seeds:
        inst = pogema_one_shot(pmap, n, offset + k)
        yield inst.name, k, (lambda: mapf_env.parallel_env(grid, None, num_agents=n,
                                                           max_cycles=128)), inst


def run_one(make_env, spec: str, seed: int, inst) -> dict:
    env = make_env()
    pol = make_policy(spec, seed=seed)
    rec = run_episode(env, pol, seed=seed,
                      options=None if inst is None else {"instance": inst})
    times = [s.action_time_s for s in rec.steps] or [0.0]
    env.close()
    return {"success": bool(rec.success), "soc": rec.sum_of_costs, "lb": rec.lower_bound_soc,
            "mean_ms": 1e3 * rec.action_time_s / max(1, rec.num_steps),
            "max_ms": 1e3 * max(times), "steps": rec.num_steps}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("suite", choices=("warehouse", "pogema"))
    p.add_argument("--agents", type=_ints, default=[100, 300])
    p.add_argument("--seeds", type=_ints, default=list(range(6)))
    p.add_argument("--policies", default=DEFAULT)
    args = p.parse_args(argv)
    specs = args.policies.split(",")
    for spec in specs:   # untimed warm-up: numba compiles or loads its caches
        env = mapf_env.parallel_env("warehouse-10-20-10-2-1", None, num_agents=20, max_cycles=8)
        run_episode(env, make_policy(spec, seed=0), seed=0)
    rows: dict[tuple[str, int], list[tuple[str, dict]]] = defaultdict(list)
    for n in args.agents:
        for label, seed, make_env, inst in episodes(args.suite, n, args.seeds):
            for spec in specs:
                t0 = time.perf_counter()
                r = run_one(make_env, spec, seed, inst)
                rows[(spec, n)].append((label, r))
                print(f"{spec:40s} N={n:4d} {label:14s} success={int(r['success'])} "
                      f"soc/lb={r['soc'] / max(1, r['lb']):.3f} steps={r['steps']} "
                      f"max_ms={r['max_ms']:.1f} wall={time.perf_counter() - t0:.1f}s",
                      flush=True)
    ref = specs[0]
    print(f"\n{args.suite} validation, seeds {args.seeds[0]}-{args.seeds[-1]}\n")
    print(f"| policy | N | episodes | success | soc/lb | soc/{ref} | mean ms/step | "
          "max ms/step |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.agents:
        base = {label: r for label, r in rows[(ref, n)] if r["success"]}
        for spec in specs:
            rs = rows[(spec, n)]
            ok = [(label, r) for label, r in rs if r["success"]]
            soc_lb = np.mean([r["soc"] / r["lb"] for _, r in ok]) if ok else float("nan")
            ratio = [r["soc"] / base[label]["soc"] for label, r in ok if label in base]
            ratio_text = f"{np.mean(ratio):.3f} ({len(ratio)})" if ratio else "-"
            print(f"| {spec} | {n} | {len(rs)} | {len(ok) / len(rs):.0%} | {soc_lb:.3f} | "
                  f"{ratio_text} | {np.mean([r['mean_ms'] for _, r in rs]):.2f} | "
                  f"{max(r['max_ms'] for _, r in rs):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
