"""Adapter throughput during PPO training: mapf_env's SB3 VecEnv vs supersuit + POGEMA.

Setting (both sides): warehouse-10-20-10-2-1, the first ``--agents`` (default 64) rows of
warehouse-10-20-10-2-1-even-1, observation radius 5, agents stay on their goals, one env with one
SB3 row per agent (parameter sharing), the same policy network (``MAPFWindowCNN``: 3x3 convs
16-32-32 + linear 128, heads 64), ``PPO(n_steps, batch_size, n_epochs)`` identical, torch on one
thread. Four measurements, alternating ours and POGEMA's ``--repeats`` times in one run:

* ``learn``: agent-steps per second of wall time inside ``PPO.learn(total_timesteps)`` (rollout
  collection with the policy network + the PPO updates: what a user waits for);
* ``rollout``: the same kind of ``PPO.learn`` run, counting only its rollout-collection phases
  (policy forward pass + ``VecEnv.step``; the adapter's share of training), without the updates;
* ``adapter``: the same kind of ``PPO.learn`` run, counting only the time spent inside the
  ``VecEnv`` (``reset``/``step_async``/``step_wait``, timed by a thin ``VecEnvWrapper`` on both
  sides): the adapter's own throughput *during* training, on the policy's actions;
* ``collect``: agent-steps per second of ``VecEnv.step`` with random actions (env + adapter only,
  no network).

supersuit does not work with SB3 2.9 (our venv), so POGEMA's side runs with pogema 1.4.0,
supersuit 3.8.1, pettingzoo 1.23.1, stable-baselines3 2.0.0, gymnasium 0.28.1, numpy 1.26 in a
separate venv (``--pogema-python``, default ``~/.cache/mapf_env/pogema-sb3-venv``; created on first
use with pip, torch linked from this venv) through ``benchmarks/_pogema_sb3_worker.py``. The SB3
versions therefore differ (2.9.2 here, 2.0.0 there); the PPO code path is the same in both.

    python benchmarks/rl_throughput.py --timesteps 8192 --repeats 2
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _sb3_timing import collection_timer as _collection_timer
from _sb3_timing import step_timer as _step_timer

REPO = Path(__file__).resolve().parents[1]
MAP = "warehouse-10-20-10-2-1"
SCEN = "warehouse-10-20-10-2-1-even-1"
VENV = Path.home() / ".cache" / "mapf_env" / "pogema-sb3-venv"
PINS = ["pogema==1.4.0", "stable-baselines3==2.0.0", "supersuit==3.8.1", "pettingzoo==1.23.1",
        "gymnasium==0.28.1", "numpy<2"]


def pogema_python(given: str | None) -> str:
    """The interpreter of the POGEMA + SB3 2.0 venv (created, torch linked from ours, if absent)."""
    if given:
        return given
    python = VENV / "bin" / "python"
    if not python.exists():
        import torch

        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        site = next((VENV / "lib").glob("python3*/site-packages"))
        ours = Path(torch.__file__).resolve().parents[1]
        for entry in ours.iterdir():  # the same torch build: no second 700 MB download
            if entry.name.startswith(("torch", "functorch")):
                (site / entry.name).symlink_to(entry)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *PINS], check=True)
    return str(python)


def _instance(agents: int, data: Path):
    import mapf_env

    grid = mapf_env.load_map(data / "maps" / f"{MAP}.map")
    scen = mapf_env.load_scenario(data / "scen-even" / f"{SCEN}.scen")
    return grid, scen, scen.instance(grid, num_agents=agents)


def ours(mode: str, grid, scen, agents: int, args) -> float:
    from stable_baselines3 import PPO

    from mapf_env.rl import default_policy_kwargs, make_vec_env

    venv = make_vec_env(grid, scen, num_envs=1, num_agents=agents, max_cycles=args.max_cycles)
    venv.seed(args.seed)
    if mode == "collect":
        rng = np.random.default_rng(args.seed)
        venv.reset()
        for _ in range(5):
            venv.step(rng.integers(0, 5, size=venv.num_envs))
        t0 = time.perf_counter()
        for _ in range(args.collect_steps):
            venv.step(rng.integers(0, 5, size=venv.num_envs))
        return venv.num_envs * args.collect_steps / (time.perf_counter() - t0)
    venv.reset()  # the first calls load the compiled kernels; keep that out of every mode
    venv.step(np.zeros(venv.num_envs, dtype=np.int64))
    venv = _step_timer(venv)
    model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size,
                n_epochs=args.n_epochs, policy_kwargs=default_policy_kwargs(), seed=args.seed,
                device="cpu", verbose=0)
    timer = _collection_timer()
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=timer)
    if mode == "rollout":
        return timer.steps / timer.seconds
    if mode == "adapter":
        return venv.steps / venv.seconds
    return model.num_timesteps / (time.perf_counter() - t0)


def pogema(mode: str, grid, inst, python: str, args) -> float:
    text_map = "\n".join("".join("." if free else "#" for free in row) for row in grid.passable)
    request = {"map": text_map, "starts": grid.coords(inst.starts).tolist(),
               "goals": grid.coords(inst.goals).tolist(), "obs_radius": 5,
               "max_steps": args.max_cycles, "mode": mode, "steps": args.collect_steps,
               "timesteps": args.timesteps, "n_steps": args.n_steps,
               "batch_size": args.batch_size, "n_epochs": args.n_epochs, "seed": args.seed,
               "threads": 1}
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as fh:
        json.dump(request, fh)
    try:
        out = subprocess.run([python, str(Path(__file__).with_name("_pogema_sb3_worker.py")),
                              fh.name], check=True, capture_output=True, text=True)
    finally:
        os.unlink(fh.name)
    reply = json.loads(out.stdout.strip().splitlines()[-1])
    pogema.versions = reply["versions"]  # type: ignore[attr-defined]
    return reply["agent_steps"] / reply["seconds"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, default=64)
    parser.add_argument("--timesteps", type=int, default=16384, help="PPO.learn agent-steps")
    parser.add_argument("--collect-steps", type=int, default=100, help="env steps in collect")
    parser.add_argument("--n-steps", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--n-epochs", type=int, default=4)
    parser.add_argument("--max-cycles", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--modes", nargs="+", default=["collect", "adapter", "rollout", "learn"],
                        choices=["collect", "adapter", "rollout", "learn"])
    parser.add_argument("--data", default=os.environ.get("MAPF_ENV_DATA",
                                                         str(REPO.parent / "shared" / "movingai")))
    parser.add_argument("--pogema-python", default=None)
    parser.add_argument("--no-pogema", action="store_true")
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    grid, scen, inst = _instance(args.agents, Path(args.data))
    python = None if args.no_pogema else pogema_python(args.pogema_python)
    results: dict[str, dict[str, list[float]]] = {}
    for mode in args.modes:
        runs: dict[str, list[float]] = {"mapf_env": [], "pogema+supersuit": []}
        for _rep in range(args.repeats):
            runs["mapf_env"].append(ours(mode, grid, scen, args.agents, args))
            if python is not None:
                runs["pogema+supersuit"].append(pogema(mode, grid, inst, python, args))
            print(f"{mode}: {runs}", file=sys.stderr, flush=True)
        results[mode] = runs
    print(f"PPO adapter throughput, {MAP}, {args.agents} agents, obs radius 5, torch 1 thread, "
          f"median of {args.repeats} alternating runs (agent-steps/s)")
    print(f"{'mode':8s} {'mapf_env':>12s} {'pogema+supersuit':>18s} {'ratio':>7s}")
    for mode, runs in results.items():
        a = statistics.median(runs["mapf_env"])
        b = statistics.median(runs["pogema+supersuit"]) if runs["pogema+supersuit"] else None
        ratio = f"{a / b:7.1f}" if b else "      -"
        print(f"{mode:8s} {a:12,.0f} {(f'{b:,.0f}' if b else '-'):>18s} {ratio}")
    if python is not None and hasattr(pogema, "versions"):
        print("POGEMA side:", json.dumps(pogema.versions))  # type: ignore[attr-defined]
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
