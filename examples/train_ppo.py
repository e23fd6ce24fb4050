"""Train PPO from scratch with parameter sharing on a small map, then run it through the evaluator.

    python examples/train_ppo.py                                  # empty-8-8, 4 agents, ~1 min
    python examples/train_ppo.py --map random-32-32-10 --agents 16 --steps 500000 --maskable

Every agent is one row of the SB3 VecEnv (``mapf_env.rl.make_vec_env``) and the policy network
is the window CNN (``mapf_env.rl.default_policy_kwargs``). The saved zip runs anywhere a policy
does: ``mapf-env run --map ... --agents ... --policy ppo_model.zip``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

import mapf_env
from mapf_env.evaluation import run_episode
from mapf_env.evaluation.report import episode_table
from mapf_env.rl import SB3Policy, default_policy_kwargs, make_vec_env


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="empty-8-8",
                        help="map path or name (default: %(default)s)")
    parser.add_argument("--agents", type=int, default=4,
                        help="agents per env (default: %(default)s)")
    parser.add_argument("--envs", type=int, default=8, help="batched envs (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=40_000,
                        help="PPO budget in agent-steps (default: %(default)s)")
    parser.add_argument("--maskable", action="store_true", help="sb3-contrib MaskablePPO")
    parser.add_argument("--out", type=Path, default=Path("ppo_model.zip"),
                        help="model zip (default: %(default)s)")
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    venv = make_vec_env(args.map, None, num_envs=args.envs, num_agents=args.agents,
                        max_cycles=64)
    venv.seed(0)
    if args.maskable:
        from sb3_contrib import MaskablePPO as Algo
    else:
        from stable_baselines3 import PPO as Algo
    model = Algo("MlpPolicy", venv, n_steps=64, batch_size=512, gamma=0.95, ent_coef=0.005,
                 policy_kwargs=default_policy_kwargs(), seed=0, device="auto")
    model.learn(args.steps, progress_bar=True)
    model.save(str(args.out))

    env = mapf_env.parallel_env(args.map, None, num_agents=args.agents, max_cycles=64)
    policy = SB3Policy.load(args.out, deterministic=False)
    records = [run_episode(env, policy, seed=seed) for seed in range(5)]
    print(episode_table(records))
    print(f"model saved to {args.out}")


if __name__ == "__main__":
    main()
