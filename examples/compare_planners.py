"""Compare planners the way the thesis did: same scenarios, fresh plan every step, two charts.

    python examples/compare_planners.py                          # PBS vs CBS, 10 and 30 robots
    python examples/compare_planners.py --agents 10,50,100 --planners pbs,cbs,pp --scenarios 5

One :class:`EpisodeRecord` per (scenario, robots, planner) from :func:`mapf_env.evaluation.evaluate`,
a summary table, and the charts: planner runtime and sum of costs over the steps (one line per
planner, on the first scenario and largest robot count) and success / runtime / SOC over robot
counts. Needs the MovingAI files (MAPF_ENV_DATA) for the warehouse scenarios.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mapf_env.evaluation import evaluate, plots, save_records
from mapf_env.evaluation.thesis import THESIS_MAP, THESIS_SCENARIOS, thesis_table
from mapf_env.evaluation.warmup import warm_up
from mapf_env.policies import ExpertPolicy


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="10,30",
                        help="comma-separated robot counts (default: %(default)s)")
    parser.add_argument("--planners", default="pbs,cbs",
                        help="comma-separated planner names (default: %(default)s)")
    parser.add_argument("--scenarios", type=int, default=2,
                        help="how many of even-1..5 (default: %(default)s)")
    parser.add_argument("--time-limit", type=float, default=60.0,
                        help="seconds per planner call (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("compare_planners_out"),
                        help="folder for records and charts (default: %(default)s)")
    args = parser.parse_args(argv)

    counts = [int(n) for n in args.agents.split(",")]
    names = args.planners.split(",")
    scenarios = THESIS_SCENARIOS[: args.scenarios]
    warm_up(names, THESIS_MAP, scenarios[0])   # compile the numba kernels before timing
    policies = [ExpertPolicy(name, replan="every_step", time_limit=args.time_limit)
                for name in names]
    records = evaluate(THESIS_MAP, scenarios, agent_counts=counts, policies=policies,
                       selection="buckets", max_planner_failures=1)

    print(thesis_table(records, num_scenarios=len(scenarios)))
    save_records(records, args.out, stem="compare")
    largest = [r for r in records if r.scenario == records[0].scenario
               and r.num_agents == max(counts)]
    plots.plot_runtime_over_steps(largest, args.out / "runtime_over_steps.png")
    plots.plot_soc_over_steps(largest, args.out / "soc_over_steps.png")
    if plots.summary_worth_drawing(records):   # one agent count: the table says it all
        plots.plot_summary(records, args.out / "summary.png")
    print(f"records and charts in {args.out}/")


if __name__ == "__main__":
    main()
