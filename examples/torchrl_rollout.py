"""TorchRL 0.15 on the parallel env: ``PettingZooWrapper`` with action masks, and a rollout.

What to set (docs/rl-clients.md):

* ``action_mask_in_obs=True, info_action_mask=False``: TorchRL's ``PettingZooWrapper`` fails on
  reset when the mask is both in the observation and in the infos;
* ``use_mask=True``: the wrapper masks agents that are done (needed with ``on_goal="remove"``,
  where agents leave), together with ``done_on_any=False`` (the episode ends when all are done);
* ``categorical_actions=True``: actions as indices ``0..4``;
* ``group_map``: ``ALL_IN_ONE_GROUP`` stacks every robot into one ``"agents"`` group (a shared
  policy over ``[N, ...]`` tensors); ``ONE_GROUP_PER_AGENT`` was about 2x faster per step at 100
  robots in the issue's measurement (the wrapper clones specs per group member).

    python examples/torchrl_rollout.py --agents 100 --steps 20   # both groupings, steps/s
"""

from __future__ import annotations

import argparse
import time

import mapf_env


def make_env(num_agents: int = 4, map: str = "empty-8-8", max_cycles: int = 32,
             obs_radius: int = 2, on_goal: str = "stay", one_group_per_agent: bool = False,
             seed: int = 0):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import MarlGroupMapType

    par = mapf_env.parallel_env(map, None, num_agents=num_agents, max_cycles=max_cycles,
                                obs_radius=obs_radius, on_goal=on_goal,
                                action_mask_in_obs=True, info_action_mask=False)
    group_map = (MarlGroupMapType.ONE_GROUP_PER_AGENT if one_group_per_agent
                 else MarlGroupMapType.ALL_IN_ONE_GROUP)
    return PettingZooWrapper(env=par, use_mask=True, categorical_actions=True,
                             done_on_any=False, group_map=group_map, seed=seed)


def masked_random_policy(td):
    """A random action among the allowed moves of each agent (any group layout)."""
    import torch

    for group in td.keys():  # noqa: SIM118 - iterating a TensorDict walks its batch dim
        if group in ("done", "terminated", "truncated") or not hasattr(td[group], "keys"):
            continue
        if "action_mask" not in td[group].keys():  # noqa: SIM118
            continue
        mask = td[group, "action_mask"].float()
        td[group, "action"] = torch.multinomial(mask.reshape(-1, mask.shape[-1]), 1).reshape(
            mask.shape[:-1])
    return td


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--agents", type=int, default=8)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--map", default="empty-16-16")
    args = ap.parse_args()
    for per_agent in (False, True):
        env = make_env(args.agents, map=args.map, one_group_per_agent=per_agent,
                       max_cycles=4 * args.steps)
        env.rollout(2, masked_random_policy)   # warm-up
        start = time.perf_counter()
        env.rollout(args.steps, masked_random_policy, break_when_any_done=False)
        rate = args.steps / (time.perf_counter() - start)
        print(f"{'ONE_GROUP_PER_AGENT' if per_agent else 'ALL_IN_ONE_GROUP'}: {rate:.1f} steps/s "
              f"({args.agents} robots)")


if __name__ == "__main__":
    main()
