"""AEC throughput: turns per second of the native AEC env against PettingZoo's ``parallel_to_aec``.

Contestants, all over the same :class:`mapf_env.envs.MAPFParallelEnv` configuration (the
generated warehouse-10-20-10-2-1 with a generated "even" scenario of N agents, observations on,
``max_cycles`` 256, so episodes end by truncation and include their dead steps and resets):

* ``native``: ``mapf_env.env(...)``, :class:`mapf_env.envs.MAPFAECEnv` (its order and bounds
  checks built in);
* ``parallel_to_aec``: PettingZoo's own ``parallel_to_aec`` over the parallel env, no wrappers
  (the faster of the two PettingZoo forms, and the baseline of the target);
* ``pz+wrappers``: that inside ``AssertOutOfBoundsWrapper`` + ``OrderEnforcingWrapper``, the
  form ``mapf_env.env`` returned before the native env (the same semantics as ``native``).

The timed loop is the plain one of PettingZoo's docs::

    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        env.step(None if term or trunc else actions[k])

A fourth column, ``parallel step``, drives the parallel env itself (``step`` with a dict of the
live agents' actions, one cycle per call) and counts agent-steps per second: it is the rate the
native env would reach if its turns cost nothing, since every cycle of both AEC forms pays that
same step. ``ceiling`` = parallel step / parallel_to_aec is therefore the largest
native / parallel_to_aec ratio any AEC layer over this parallel step can show.

Actions are drawn uniformly from ``0..4`` before timing (a policy's cost is not measured). Each
round runs every contestant for ``--turns`` turns (after a warm-up that also compiles or loads
the numba kernels), in rotating order; the table shows the median of ``--rounds`` rounds and
the ratio of medians. One process, one core; the machine may be shared, which is why the
contestants alternate within each round. ``--clock cpu`` times with the process's CPU time
instead of the wall clock (less disturbed by other processes on a busy machine; the same on a
quiet one); the header prints the load average before and after.

    python benchmarks/aec_throughput.py                  # N = 10, 100, 400
    python benchmarks/aec_throughput.py --agents 100 --rounds 5
    python benchmarks/aec_throughput.py --clock cpu
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from pettingzoo.utils import parallel_to_aec

import mapf_env
from mapf_env.envs import MAPFParallelEnv
from mapf_env.envs.aec import pettingzoo_aec_env
from mapf_env.maps.scenarios import generate


def _kwargs(num_agents: int) -> dict:
    grid = mapf_env.maps.warehouse("10-20-10-2-1")
    scen = generate(grid, num_agents, kind="even", seed=1)
    return dict(map=grid, scen=scen, num_agents=num_agents, max_cycles=256)


def contestants(num_agents: int) -> dict:
    kw = _kwargs(num_agents)
    return {
        "native": mapf_env.env(**kw),
        "parallel_to_aec": parallel_to_aec(MAPFParallelEnv(**kw)),
        "pz+wrappers": pettingzoo_aec_env(**kw),
    }


CLOCK = time.perf_counter   # --clock cpu: time.process_time


def run_turns(env, actions: list[int], seed: int) -> float:
    """Seconds for ``len(actions)`` turns of the plain loop (resets when an episode ends)."""
    total = len(actions)
    k = 0
    start = CLOCK()
    while k < total:
        env.reset(seed=seed)
        for _agent in env.agent_iter():
            _, _, term, trunc, _ = env.last()
            env.step(None if term or trunc else actions[k])
            k += 1
            if k == total:
                break
    return CLOCK() - start


def run_cycles(env, actions: list[int], seed: int) -> float:
    """Seconds for ``len(actions)`` agent-steps of the parallel env, a cycle per ``step``."""
    total = len(actions)
    k = 0
    start = CLOCK()
    while k < total:
        env.reset(seed=seed)
        while env.agents and k < total:
            live = env.agents
            env.step(dict(zip(live, actions[k:k + len(live)], strict=False)))
            k += len(live)
    return CLOCK() - start


def measure(num_agents: int, turns: int, rounds: int) -> dict[str, list[float]]:
    envs = contestants(num_agents)
    envs["parallel step"] = MAPFParallelEnv(**_kwargs(num_agents))
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 5, size=turns).tolist()

    def run(name: str, acts: list[int], seed: int) -> float:
        return (run_cycles if name == "parallel step" else run_turns)(envs[name], acts, seed)

    for name in envs:  # warm-up: kernels, first reset, caches
        run(name, actions[: min(turns, 4 * num_agents + 10)], seed=0)
    names = list(envs)
    rates: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        order = names[r % len(names):] + names[: r % len(names)]
        for name in order:
            rates[name].append(turns / run(name, actions, seed=r))
    return rates


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--agents", default="10,100,400", help="comma-separated agent counts")
    ap.add_argument("--turns", type=int, default=60_000, help="turns per contestant per round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall clock (default) or this process's CPU time")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    print(f"turns/s ({args.clock} clock), median of {args.rounds} rounds of {args.turns} turns "
          f"(warehouse-10-20-10-2-1, generated even scenario, max_cycles 256); load average "
          f"{os.getloadavg()[0]:.1f}")
    print("| N | native | parallel_to_aec | pz+wrappers | parallel step | "
          "native / parallel_to_aec | ceiling | native / pz+wrappers |")
    print("|---|---|---|---|---|---|---|---|")
    for n in (int(x) for x in args.agents.split(",")):
        rates = measure(n, args.turns, args.rounds)
        med = {k: statistics.median(v) for k, v in rates.items()}
        print(f"| {n} | {med['native'] / 1e3:.0f} k | {med['parallel_to_aec'] / 1e3:.1f} k | "
              f"{med['pz+wrappers'] / 1e3:.1f} k | {med['parallel step'] / 1e3:.0f} k | "
              f"{med['native'] / med['parallel_to_aec']:.1f}x | "
              f"{med['parallel step'] / med['parallel_to_aec']:.1f}x | "
              f"{med['native'] / med['pz+wrappers']:.1f}x |", flush=True)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
