"""``mapf-env train``: train a learned policy (PPO, MaskablePPO, BC from PBS, BC + PPO).

Registered by :func:`add_train_subparser`, which ``mapf_env.cli`` calls (torch loads only when
the command runs). Example::

    mapf-env train --algo bc+ppo --map random-32-32-10 --agents 16 --steps 500000 \\
        --time-budget 1800 --eval-scen random-32-32-10-random-1 --out runs/bc_ppo/model.zip
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from mapf_env.errors import MapfEnvError
from mapf_env.rl.algos import ALGOS


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=ALGOS, default="bc+ppo",
                   help="ppo / maskable-ppo from scratch, bc (clone PBS), bc+ppo (clone, then "
                        "fine-tune with PPO); default bc+ppo")
    p.add_argument("--map", default="random-32-32-10",
                   help="map path or name (default random-32-32-10)")
    p.add_argument("--scen", default=None,
                   help="scenario for training episodes (default: a generated one per episode)")
    p.add_argument("--agents", type=int, default=16, help="agents per env (default 16)")
    p.add_argument("--steps", type=int, default=200_000,
                   help="PPO budget in agent-steps (total_timesteps; ignored by bc)")
    p.add_argument("--envs", type=int, default=8, help="batched envs (default 8)")
    p.add_argument("--max-cycles", type=int, default=256,
                   help="episode length limit in steps (default 256)")
    p.add_argument("--obs-radius", type=int, default=5,
                   help="observation window radius r, window 2r+1 (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of envs, PPO and cloning (default 0)")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    p.add_argument("--lr", type=float, default=3e-4, help="PPO learning rate")
    p.add_argument("--ent-coef", type=float, default=0.01,
                   help="PPO entropy coefficient (default 0.01)")
    p.add_argument("--n-steps", type=int, default=64, help="PPO rollout length per row")
    p.add_argument("--batch-size", type=int, default=1024,
                   help="PPO minibatch size in samples (default 1024)")
    p.add_argument("--n-epochs", type=int, default=4,
                   help="PPO epochs per rollout (default 4)")
    p.add_argument("--demo-steps", type=int, default=100_000,
                   help="agent-steps of expert demonstrations to record (bc, bc+ppo)")
    p.add_argument("--demo-noise", type=float, default=0.1,
                   help="probability of a random executed action while recording")
    p.add_argument("--dataset", default=None,
                   help=".npz demonstrations: loaded when it exists, else recorded and saved")
    p.add_argument("--bc-epochs", type=int, default=10,
                   help="behaviour-cloning epochs on the recorded demonstrations (default 10)")
    p.add_argument("--dagger-rounds", type=int, default=4,
                   help="DAgger rounds after cloning (bc, bc+ppo): the learner drives, PBS labels")
    p.add_argument("--dagger-episodes", type=int, default=30, help="episodes per DAgger round")
    p.add_argument("--temperature", type=float, default=1.0,
                   help="sampling temperature of the learner in DAgger and evaluations")
    p.add_argument("--clip-range", type=float, default=0.2, help="PPO clip range")
    p.add_argument("--expert", default="pbs", help="planner that is imitated (default pbs)")
    p.add_argument("--time-budget", type=float, default=None,
                   help="stop training after this many seconds (recording + BC + PPO)")
    p.add_argument("--eval-scen", action="append", default=[],
                   help="held-out scenario file(s) for the success curve (repeatable)")
    p.add_argument("--eval-per-scen", type=int, default=5,
                   help="instances per held-out scenario (first rows + random subsets)")
    p.add_argument("--eval-every", type=float, default=120.0,
                   help="seconds of training between held-out evaluations")
    p.add_argument("--out", default="runs/model.zip", help="where to save the model zip")
    p.add_argument("--log-dir", default=None,
                   help="CSV (and TensorBoard, when installed) logs; default: next to --out")
    p.add_argument("--threads", type=int, default=None,
                   help="torch.set_num_threads (default: torch's choice)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="SB3's console logging (repeat for more)")


def cmd_train(args: argparse.Namespace) -> int:
    """Run :func:`mapf_env.rl.train.train` with the parsed arguments; print a summary."""
    import torch

    from mapf_env.rl.heldout import held_out_instances
    from mapf_env.rl.train import TrainConfig, train

    if args.threads is not None:
        torch.set_num_threads(int(args.threads))
    out = Path(args.out)
    log_dir = args.log_dir if args.log_dir is not None else str(out.with_suffix("")) + "_logs"
    cfg = TrainConfig(algo=args.algo, map=args.map, scen=args.scen, num_agents=args.agents,
                      steps=args.steps, num_envs=args.envs, max_cycles=args.max_cycles,
                      obs_radius=args.obs_radius, seed=args.seed, device=args.device,
                      learning_rate=args.lr, ent_coef=args.ent_coef, n_steps=args.n_steps,
                      batch_size=args.batch_size, n_epochs=args.n_epochs,
                      demo_steps=args.demo_steps, demo_noise=args.demo_noise,
                      dataset=args.dataset, bc_epochs=args.bc_epochs, expert=args.expert,
                      dagger_rounds=args.dagger_rounds, dagger_episodes=args.dagger_episodes,
                      temperature=args.temperature, clip_range=args.clip_range,
                      time_budget_s=args.time_budget, eval_every_s=args.eval_every,
                      log_dir=log_dir, save_path=str(out), progress=not args.no_progress,
                      verbose=args.verbose)
    instances = None
    if args.eval_scen:
        instances = held_out_instances(args.map, args.eval_scen, num_agents=args.agents,
                                       per_scenario=args.eval_per_scen, seed=args.seed + 1)
    result = train(cfg, instances)
    summary: dict[str, Any] = {"algo": cfg.algo, "model": str(result.save_path),
                               "train_time_s": round(result.train_time_s, 1),
                               "timesteps": result.timesteps, "device": cfg.device,
                               "log_dir": log_dir}
    if result.demo_summary:
        summary["demonstrations"] = result.demo_summary
    if result.bc_history:
        last = result.bc_history[-1]
        summary["bc"] = {"epochs": len(result.bc_history), "loss": round(last.loss, 4),
                         "accuracy": round(last.accuracy, 4)}
    if result.dagger_rounds:
        summary["dagger"] = result.dagger_rounds
    if result.curve:
        point = result.curve[-1]
        summary["held_out"] = {"success_rate": point.success_rate,
                               "mean_soc_solved": point.mean_soc_solved,
                               "instances": point.instances}
    print(json.dumps(_json_safe(summary), indent=2))
    return 0


def _json_safe(value: Any) -> Any:
    """``value`` with NaN / inf floats as None (``json.dumps`` would print invalid ``NaN``)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def add_train_subparser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``train`` to a ``mapf-env`` subparsers object; returns the new parser."""
    p = subparsers.add_parser(
        "train", help="train a learned policy (PPO, MaskablePPO, BC from PBS, BC + PPO)",
        description="Train a parameter-shared policy on the per-agent observation window with "
                    "stable-baselines3; the saved zip runs with `mapf-env run --policy`.")
    _configure(p)
    p.set_defaults(func=_checked(cmd_train))
    return p


def _checked(fn: Any) -> Any:
    def run(args: argparse.Namespace) -> int:
        if args.agents < 1 or args.envs < 1:
            raise MapfEnvError(f"expected --agents and --envs >= 1, found {args.agents} and "
                               f"{args.envs}")
        return fn(args)

    return run
