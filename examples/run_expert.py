"""Run a PBS expert through the env on the thesis's warehouse and print what it recorded.

    python examples/run_expert.py                       # 30 robots, buckets 0-2 of even-1
    python examples/run_expert.py --agents 100 --planner cbs --out runs/cbs100

The expert builds an Instance from the env's current state at every step (replan="every_step",
as the thesis's controller did), so the planner's runtime and the plan's sum of costs are recorded
per step; the charts show both over the steps. Without the MovingAI files (MAPF_ENV_DATA) the
example uses the built-in warehouse generator and a generated "even" scenario instead.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mapf_env
from mapf_env.errors import MapfEnvError
from mapf_env.evaluation import plots, run_episode, save_records, thesis_buckets
from mapf_env.evaluation.report import episode_table
from mapf_env.evaluation.warmup import warm_up
from mapf_env.policies import ExpertPolicy


def setup(num_agents: int):
    """(map, scenario, env options): the thesis's selection on even-1 when the file is
    available, else the built-in warehouse with a generated scenario."""
    try:
        scen = mapf_env.load_scenario("warehouse-10-20-10-2-1-even-1")
        return "warehouse-10-20-10-2-1", scen, {"buckets": thesis_buckets(num_agents)}
    except MapfEnvError:
        from mapf_env.maps.generators import warehouse
        from mapf_env.maps.scenarios import generate

        grid = warehouse("10-20-10-2-1")
        return grid, generate(grid, num_agents, kind="even", seed=0), {}


def make_env(num_agents: int, max_cycles: int):
    map_, scen, options = setup(num_agents)
    return mapf_env.parallel_env(map_, scen, num_agents=num_agents, max_cycles=max_cycles,
                                 **options)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=30,
                        help="number of robots (default: %(default)s)")
    parser.add_argument("--planner", default="pbs", help="pbs, cbs or pp (default: %(default)s)")
    parser.add_argument("--time-limit", type=float, default=60.0,
                        help="seconds per planner call (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("run_expert_out"),
                        help="folder for records and charts (default: %(default)s)")
    args = parser.parse_args(argv)

    map_, scen, options = setup(args.agents)
    # numba compiles (or loads its cache) on the first call: keep that out of the timings below
    warm_up([args.planner], map_, scen)
    env = mapf_env.parallel_env(map_, scen, num_agents=args.agents, max_cycles=256, **options)
    policy = ExpertPolicy(args.planner, replan="every_step", time_limit=args.time_limit)
    record = run_episode(env, policy)
    env.close()

    print(episode_table([record]))
    first = record.steps[0].planner_stats
    print(f"first step: {first.algorithm} took {first.runtime_s:.4f} s, plan SOC "
          f"{first.sum_of_costs}, {first.hl_expanded} high-level nodes expanded")
    print(f"expert overhead (time outside planner calls): {100 * record.overhead_fraction:.1f}% "
          f"of {record.wall_time_s:.3f} s")
    save_records([record], args.out)
    plots.plot_runtime_over_steps([record], args.out / "runtime_over_steps.png")
    plots.plot_soc_over_steps([record], args.out / "soc_over_steps.png")
    print(f"records and charts in {args.out}/")


if __name__ == "__main__":
    main()
