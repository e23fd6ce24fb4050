"""Random agents in the MAPF env: the PettingZoo loop, action masks, infos and rendering.

    python examples/random_env.py                                  # generated warehouse
    python examples/random_env.py --map path/to/x.map --scen path/to/x.scen --agents 50
    python examples/random_env.py --render ansi --steps 3          # print the map as text

Each agent picks uniformly among the moves its ``action_mask`` allows (walls only; conflicts
with other agents are resolved by the env's step rule and counted in ``infos``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mapf_env


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", default="warehouse-10-20-10-2-1",
                        help="a .map file or a map name (default: the built-in warehouse)")
    parser.add_argument("--scen", default=None, help="a .scen file; default: generated per seed")
    parser.add_argument("--agents", type=int, default=50,
                        help="number of agents (default: %(default)s)")
    parser.add_argument("--steps", type=int, default=64,
                        help="max_cycles of the episode (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0,
                        help="reset and action seed (default: %(default)s)")
    parser.add_argument("--render", choices=["ansi", "rgb_array"], default=None,
                        help="print the map every step (ansi) or report the last frame")
    args = parser.parse_args(argv)

    env = mapf_env.parallel_env(args.map, args.scen, num_agents=args.agents,
                                max_cycles=args.steps, render_mode=args.render)
    observations, infos = env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    collisions = invalid = 0
    total_reward = 0.0
    start = time.perf_counter()
    while env.agents:
        actions = {}
        for agent in env.agents:
            allowed = np.flatnonzero(infos[agent]["action_mask"])
            actions[agent] = int(rng.choice(allowed))
        observations, rewards, terminations, truncations, infos = env.step(actions)
        collisions += sum(info["collisions"] for info in infos.values())
        invalid += sum(info["invalid_action"] for info in infos.values())
        total_reward += sum(rewards.values())
        if args.render == "ansi":
            print(env.render(), end="\n\n")
    elapsed = time.perf_counter() - start
    summary = {
        "steps": env.num_steps,
        "on_goal": int(env.at_goal.sum()),
        "collisions_prevented": collisions,
        "invalid_actions": invalid,
        "return": total_reward,
        "agent_steps_per_s": env.num_steps * args.agents / elapsed,
    }
    print(f"{env.num_steps} steps, {summary['on_goal']}/{args.agents} agents on goal, "
          f"{collisions} collisions prevented, {invalid} invalid actions, return "
          f"{total_reward:.0f}, {summary['agent_steps_per_s']:.0f} agent-steps/s "
          f"(random policy included)")
    if args.render == "rgb_array":
        frame = env.render()
        print(f"last frame: {frame.shape} {frame.dtype}")
    env.close()
    return summary


if __name__ == "__main__":
    main()
