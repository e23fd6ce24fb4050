"""A learned policy next to PBS and CBS: one table, runtime and SOC charts, all from the evaluator.

    python examples/compare_learned_vs_experts.py --model runs/rl/bc_ppo/model.zip
    python examples/compare_learned_vs_experts.py --model m.zip --agents 16,100,400 \\
        --scenarios random-32-32-10-random-1 --seeds 0 --max-cycles 20 --time-limit 10

Every policy plays the same episodes through :func:`mapf_env.evaluation.evaluate` (same env,
same seeds; each seed draws a different subset of the scenario's rows, the held-out instances
of docs/rl.md; ``--no-sample`` takes the first N rows of each file instead). The table gives, per policy and agent count: success rate,
mean SOC over the episodes every policy solved and its ratio to PBS's, and the decision time
per step (the policy's ``act`` wall time: a planner call for the experts, one batched forward
pass for the learned policy). Charts: decision time per step over the steps of the first
episode at the largest agent count, SOC over agent counts, decision time over agent counts.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

import mapf_env
from mapf_env.evaluation import evaluate, run_episode, save_records
from mapf_env.evaluation.report import format_table
from mapf_env.evaluation.warmup import warm_up
from mapf_env.policies import ExpertPolicy
from mapf_env.rl import SB3Policy

HELD_OUT = [f"random-32-32-10-{kind}-{i}" for kind in ("random", "even") for i in (1, 2, 3)]


def _table(records: list, policies: list[str]) -> tuple[str, dict]:
    by_key = defaultdict(dict)   # (agents, scenario, seed) -> policy -> record
    for r in records:
        by_key[(r.num_agents, r.scenario, r.seed)][r.policy] = r
    rows, stats = [], {}
    for n in sorted({r.num_agents for r in records}):
        common = [k for k, v in by_key.items() if k[0] == n
                  and all(p in v and v[p].success for p in policies)]
        pbs_soc = np.mean([by_key[k]["pbs"].sum_of_costs for k in common]) if (
            common and "pbs" in policies) else math.nan
        for p in policies:
            rs = [v[p] for k, v in by_key.items() if k[0] == n and p in v]
            soc = np.mean([by_key[k][p].sum_of_costs for k in common]) if common else math.nan
            per_step = [s.action_time_s for r in rs for s in r.steps]
            stats[(p, n)] = {"success": np.mean([r.success for r in rs]), "soc": soc,
                             "mean_step_s": np.mean(per_step) if per_step else math.nan,
                             "max_step_s": np.max(per_step) if per_step else math.nan}
            st = stats[(p, n)]
            rows.append([p, n, len(rs), f"{st['success']:.0%}",
                         f"{soc:.1f}" if common else "-",
                         f"{soc / pbs_soc:.3f}" if common and pbs_soc > 0 else "-",
                         len(common), f"{1e3 * st['mean_step_s']:.2f}",
                         f"{1e3 * st['max_step_s']:.2f}"])
    headers = ["policy", "agents", "episodes", "success", "SOC (common)", "SOC / PBS",
               "common", "mean ms/step", "max ms/step"]
    return format_table(headers, rows, markdown=True), stats


def _charts(records: list, stats: dict, policies: list[str], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    largest = max(r.num_agents for r in records)
    fig, ax = plt.subplots(figsize=(7, 4))
    for p in policies:
        first = next((r for r in records if r.policy == p and r.num_agents == largest), None)
        if first is not None:
            ax.plot([s.step for s in first.steps], [s.action_time_s for s in first.steps],
                    marker=".", label=p)
    ax.set_yscale("log")
    ax.set(xlabel="step", ylabel="decision time per step [s]",
           title=f"Decision time over steps ({largest} agents, first episode)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    paths.append(out / "runtime_over_steps.png")
    fig.savefig(paths[-1], dpi=100, bbox_inches="tight")
    plt.close(fig)
    counts = sorted({r.num_agents for r in records})
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for p in policies:
        axes[0].plot(counts, [stats[(p, n)]["success"] for n in counts], marker="o", label=p)
        axes[1].plot(counts, [stats[(p, n)]["soc"] for n in counts], marker="o", label=p)
        axes[2].plot(counts, [stats[(p, n)]["mean_step_s"] for n in counts], marker="o", label=p)
    axes[0].set(xlabel="agents", ylabel="success rate", ylim=(-0.05, 1.05))
    axes[1].set(xlabel="agents", ylabel="SOC (episodes all solved)")
    axes[2].set(xlabel="agents", ylabel="mean decision time per step [s]", yscale="log")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    paths.append(out / "summary.png")
    fig.savefig(paths[-1], dpi=100, bbox_inches="tight")
    plt.close(fig)
    return paths


def _warm_up(map_: str, scen: str, learned: SB3Policy, planners: list[str]) -> None:
    """Untimed: numba compiles (or loads its cache) and torch initialises on the first call,
    which would otherwise be the largest "decision time" of the first episode."""
    warm_up(planners, map_, scen)
    env = mapf_env.parallel_env(map_, scen, num_agents=2, max_cycles=2)
    try:
        run_episode(env, learned, seed=0)
    finally:
        env.close()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a model zip from mapf-env train")
    parser.add_argument("--map", default="random-32-32-10",
                        help="map path or name (default: %(default)s)")
    parser.add_argument("--scenarios", default=",".join(HELD_OUT),
                        help="comma-separated held-out scenario files or names (default: the six "
                             "MovingAI files of random-32-32-10)")
    parser.add_argument("--agents", default="16",
                        help="comma-separated agent counts (default: %(default)s)")
    parser.add_argument("--seeds", default="0,1,2,3,4",
                        help="env seeds; each draws other scenario rows (unless --no-sample)")
    parser.add_argument("--no-sample", dest="sample", action="store_false",
                        help="use the first N rows of each scenario (one instance per file)")
    parser.add_argument("--planners", default="pbs,cbs",
                        help="comma-separated expert planners (default: %(default)s)")
    parser.add_argument("--time-limit", type=float, default=10.0,
                        help="seconds per plan (default: %(default)s)")
    parser.add_argument("--replan", default="every_step", choices=["every_step", "on_deviation"],
                        help="experts plan afresh every step (default, the thesis) or only "
                             "when the state leaves the plan")
    parser.add_argument("--max-cycles", type=int, default=256,
                        help="episode limit (default: %(default)s)")
    parser.add_argument("--temperature", type=float, default=1.0,
                        help="sampling temperature of the learned policy (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("compare_learned_out"),
                        help="folder for the table, records and charts (default: %(default)s)")
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    learned = SB3Policy.load(args.model, deterministic=False, temperature=args.temperature)
    experts = [ExpertPolicy(p, replan=args.replan, time_limit=args.time_limit)
               for p in args.planners.split(",")]
    policies = [learned, *experts]
    names = [p.name for p in policies]
    _warm_up(args.map, args.scenarios.split(",")[0], learned, args.planners.split(","))
    seeds = [int(s) for s in args.seeds.split(",")] if args.sample else [None]
    records = evaluate(args.map, args.scenarios.split(","),
                       agent_counts=[int(n) for n in args.agents.split(",")],
                       policies=policies, seeds=seeds, max_cycles=args.max_cycles,
                       env_kwargs={"sample_agents": True} if args.sample else None,
                       max_planner_failures=1)
    args.out.mkdir(parents=True, exist_ok=True)
    table, stats = _table(records, names)
    print(table)
    (args.out / "table.md").write_text(table + "\n")
    save_records(records, args.out, stem="compare")
    charts = _charts(records, stats, names, args.out)
    print(f"records, table and charts in {args.out}/: " + ", ".join(p.name for p in charts))


if __name__ == "__main__":
    main()
