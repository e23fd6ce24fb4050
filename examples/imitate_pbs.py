"""Imitate PBS: record demonstrations, clone them (plus DAgger rounds), compare with PBS.

    python examples/imitate_pbs.py                                  # empty-16-16, 8 agents, ~2 min
    python examples/imitate_pbs.py --map random-32-32-10 --agents 16 --demo-steps 150000 \\
        --dagger-rounds 6                                           # the docs/rl.md setting

1. ``record_demonstrations``: ExpertPolicy("pbs") drives the env; each agent's window, action mask
   and PBS's action form one sample (saved to ``--dataset``, an ``.npz``);
2. ``behaviour_cloning``: cross-entropy on the expert's actions (and the value head on returns);
3. DAgger: the cloned policy drives, PBS labels the states it reaches, clone the aggregate again;
4. evaluate the learned policy and PBS on generated instances the training never saw.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from mapf_env.maps.resolve import resolve_map
from mapf_env.maps.scenarios import generate
from mapf_env.planners import PBS
from mapf_env.rl import SB3Policy, TrainConfig, evaluate_instances
from mapf_env.rl.train import train


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="empty-16-16",
                        help="map path or name (default: %(default)s)")
    parser.add_argument("--agents", type=int, default=8,
                        help="agents per episode (default: %(default)s)")
    parser.add_argument("--demo-steps", type=int, default=30_000,
                        help="agent-steps of PBS demonstrations to record (default: %(default)s)")
    parser.add_argument("--bc-epochs", type=int, default=3,
                        help="behaviour-cloning epochs (default: %(default)s)")
    parser.add_argument("--dagger-rounds", type=int, default=2,
                        help="DAgger rounds after cloning, the learner drives and PBS labels "
                             "(default: %(default)s)")
    parser.add_argument("--dataset", type=Path, default=Path("pbs_demos.npz"),
                        help="demonstrations .npz: loaded when it exists, else recorded "
                             "(default: %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("bc_model.zip"),
                        help="model zip (default: %(default)s)")
    parser.add_argument("--test-instances", type=int, default=20,
                        help="generated instances for the comparison with PBS "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    cfg = TrainConfig(algo="bc", map=args.map, num_agents=args.agents,
                      demo_steps=args.demo_steps, bc_epochs=args.bc_epochs,
                      dagger_rounds=args.dagger_rounds, dataset=str(args.dataset),
                      save_path=str(args.out), progress=True)
    result = train(cfg)
    print("demonstrations:", result.demo_summary)
    for epoch in result.bc_history:
        print(f"  epoch {epoch.epoch}: loss {epoch.action_loss:.3f} accuracy {epoch.accuracy:.3f}")

    grid = resolve_map(args.map)
    tests = [generate(grid, args.agents, seed=900_000 + k).instance(grid)
             for k in range(args.test_instances)]   # seeds far from the training ones
    learned = evaluate_instances(SB3Policy(result.model, deterministic=False), tests)
    pbs = [PBS().solve(inst, time_limit=10.0) for inst in tests]
    both = [(r.sum_of_costs, p.stats.sum_of_costs) for r, p in zip(learned, pbs, strict=True)
            if r.success and p.status == "solved"]
    ratio = f"{np.mean([a / b for a, b in both]):.3f}" if both else "-"
    print(f"learned: success {np.mean([r.success for r in learned]):.0%}, "
          f"SOC / PBS SOC {ratio} on {len(both)} solved by both")
    print(f"model saved to {args.out}")


if __name__ == "__main__":
    main()
