"""Ablation of the dense observation's channels: what each adds to the cloned policy.

Every variant is cloned (no DAgger) from the same demonstrations (the ``--dataset`` the training
pipeline saved), with the same fit budget and seed, on a subset of the channels of
:mod:`mapf_env.envs.dense`, then run on validation instances: generated "even" scenarios on
warehouse-10-20-10-2-1 (seeds 900 + k; never the evaluation files), with the shield (the
shipped settings) and without (sampling at temperature 1). Prints a markdown table.

    python benchmarks/learned_ablation.py --dataset runs/learned/demos_v2.npz --fit-seconds 120
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import mapf_env
from mapf_env.envs.dense import DENSE_CHANNELS
from mapf_env.evaluation import run_episode
from mapf_env.maps import resolve_map, scenarios
from mapf_env.policies.learned import LearnedPolicy
from mapf_env.policies.shield import ShieldedPolicy
from mapf_env.rl.dense_imitation import DenseDataset, ScorerNet, fit

BASE = ("obstacles", "agents", "cost_to_go", "goal")
VARIANTS = {
    "base (the default window's 4 channels)": BASE,
    "+ neighbour_next (greedy next cells)": (*BASE, "neighbour_next"),
    "+ neighbour_at_goal, neighbour_togo": (*BASE, "neighbour_at_goal", "neighbour_togo"),
    "+ stalled (recent moves)": (*BASE, "stalled"),
    "all 8 (shipped)": DENSE_CHANNELS,
}


def evaluate(scorer, n: int, seeds: list[int], shield: bool, weight: float, fallback: int):
    grid = resolve_map("warehouse-10-20-10-2-1")
    out = []
    for s in seeds:
        scen = scenarios.generate(grid, n, "even", 900 + s)
        env = mapf_env.parallel_env(grid, scen, num_agents=n, max_cycles=512)
        pol = LearnedPolicy(scorer, seed=s)
        if shield:
            pol = ShieldedPolicy(pol, heuristic_weight=weight, fallback_after=fallback)
        r = run_episode(env, pol, seed=s)
        out.append((r.success, r.sum_of_costs / r.lower_bound_soc))
    a = np.array(out, dtype=float)
    ok = a[:, 0] > 0
    return a[:, 0].mean(), (a[ok, 1].mean() if ok.any() else float("nan"))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--fit-seconds", type=float, default=120.0)
    p.add_argument("--agents", type=int, default=100)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--heuristic-weight", type=float, default=3.0)
    p.add_argument("--fallback-after", type=int, default=8)
    args = p.parse_args()
    torch.set_num_threads(1)
    seeds = [int(s) for s in args.seeds.split(",")]
    full = DenseDataset.load(args.dataset)
    radius = (full.windows.shape[-1] - 1) // 2
    lines = ["| channels | train accuracy | shielded success | shielded soc/lb | unshielded "
             "success | unshielded soc/lb |", "|---|---:|---:|---:|---:|---:|"]
    for label, chans in VARIANTS.items():
        sel = [DENSE_CHANNELS.index(c) for c in chans]
        data = DenseDataset(np.ascontiguousarray(full.windows[:, sel]), full.actions, full.masks,
                            full.scale[sel], full.meta)
        torch.manual_seed(0)
        net = ScorerNet(data.windows[0].size, (128, 128))
        t0 = time.perf_counter()
        hist = fit(net, data, epochs=100, time_budget_s=args.fit_seconds, seed=0)
        scorer = net.export(radius, tuple(chans))
        s_ok, s_soc = evaluate(scorer, args.agents, seeds, True, args.heuristic_weight,
                               args.fallback_after)
        u_ok, u_soc = evaluate(scorer, args.agents, seeds, False, 0, 0)
        lines.append(f"| {label} | {hist[-1]['accuracy']:.3f} | {s_ok:.0%} | {s_soc:.3f} | "
                     f"{u_ok:.0%} | {u_soc:.3f} |")
        print(lines[-1], f"({time.perf_counter() - t0:.0f} s)", flush=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
