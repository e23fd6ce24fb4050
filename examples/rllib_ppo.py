"""RLlib (ray 2.60, new API stack) PPO on the MAPF env: one policy shared by every robot, masked.

What to set (docs/rl-clients.md):

* gymnasium: ``ray[rllib]`` pins ``gymnasium==1.2.2``; mapf_env accepts ``gymnasium>=1.0``.
* Observations: RLlib's action-masking module (``ActionMaskingTorchRLModule``, shipped in
  ``ray.rllib.examples``) wants a ``Dict`` with the keys ``"observations"`` and ``"action_mask"``
  (float); the env's dict is PettingZoo's ``"observation"`` / ``"action_mask"`` (int8), so
  :class:`MAPFRLlibEnv` renames and converts. RLlib's default encoder has no CNN for a
  ``(4, 2r+1, 2r+1)`` channels-first window (its CNN expects channels-last and preset sizes), so
  the default layout here is ``"flat"`` (the window as one vector, RLlib's default MLP);
  ``"hwc"`` gives the channels-last window for RLlib's CNN with explicit ``conv_filters``.
* Shared policy: one module id ``"shared"`` and ``policy_mapping_fn`` returning it for every
  agent.
* Scale-out: ``.env_runners(num_env_runners=K)`` samples on K Ray workers (on a multi-node
  cluster, after ``ray start --head`` / ``ray start --address=HEAD:6379`` on every node and
  ``--ray-address auto`` here), ``num_envs_per_env_runner`` vectorises inside each, and
  ``.learners(num_learners=...)`` scales the update.

    python examples/rllib_ppo.py --iterations 2 --env-runners 2
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mapf_env

ENV_NAME = "mapf_env_rllib"
MODULE_ID = "shared"


def _multi_agent_env_base():
    from ray.rllib.env.multi_agent_env import MultiAgentEnv

    return MultiAgentEnv


class MAPFRLlibEnv(_multi_agent_env_base()):
    """The parallel env as an RLlib ``MultiAgentEnv`` with ``{"observations", "action_mask"}``.

    ``config`` keys: ``map`` (default ``"empty-8-8"``), ``num_agents`` (4), ``max_cycles`` (32),
    ``obs_radius`` (2), ``layout`` (``"flat"`` or ``"hwc"``), ``seed`` (None); the env's other
    arguments pass through ``env_kwargs``.
    """

    def __init__(self, config: dict | None = None) -> None:
        super().__init__()
        config = dict(config or {})
        self.layout = config.get("layout", "flat")
        if self.layout not in ("flat", "hwc"):
            raise ValueError(f"expected layout 'flat' or 'hwc', found {self.layout!r}")
        self.par = mapf_env.parallel_env(
            config.get("map", "empty-8-8"), config.get("scen"),
            num_agents=config.get("num_agents", 4), max_cycles=config.get("max_cycles", 32),
            obs_radius=config.get("obs_radius", 2), action_mask_in_obs=True,
            **config.get("env_kwargs", {}))
        self._seed = config.get("seed")
        self.agents = self.possible_agents = list(self.par.possible_agents)
        window = self.par.observation_space(self.agents[0])["observation"]
        c, h, w = window.shape
        if self.layout == "flat":
            inner = gym.spaces.Box(window.low.reshape(-1), window.high.reshape(-1),
                                   dtype=np.float32)
        else:
            inner = gym.spaces.Box(window.low.transpose(1, 2, 0), window.high.transpose(1, 2, 0),
                                   dtype=np.float32)
        space = gym.spaces.Dict({"observations": inner,
                                 "action_mask": gym.spaces.Box(0.0, 1.0, (5,), np.float32)})
        self.observation_spaces = dict.fromkeys(self.agents, space)
        self.action_spaces = {a: self.par.action_space(a) for a in self.agents}
        self.observation_space = space
        self.action_space = self.action_spaces[self.agents[0]]

    def _convert(self, obs: dict) -> dict:
        out = {}
        for agent, o in obs.items():
            window = o["observation"]
            window = window.reshape(-1) if self.layout == "flat" else window.transpose(1, 2, 0)
            out[agent] = {"observations": window,
                          "action_mask": o["action_mask"].astype(np.float32)}
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._seed is not None:
            seed, self._seed = self._seed, None
        obs, infos = self.par.reset(seed=seed, options=options)
        self.agents = list(self.par.agents)
        return self._convert(obs), infos

    def step(self, action_dict: dict):
        obs, rewards, terminated, truncated, infos = self.par.step(action_dict)
        self.agents = list(self.par.agents)
        terminated["__all__"] = bool(terminated) and all(terminated.values())
        truncated["__all__"] = not self.par.agents and not terminated["__all__"]
        return self._convert(obs), rewards, terminated, truncated, infos


def ppo_config(env_config: dict | None = None, *, env_runners: int = 0,
               envs_per_runner: int = 1, train_batch: int = 512, minibatch: int = 128,
               epochs: int = 2, hidden: tuple[int, ...] = (128, 128)):
    """The PPO config: shared policy, action masking, ``env_runners`` sampling workers."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import (
        ActionMaskingTorchRLModule,
    )
    from ray.tune.registry import register_env

    register_env(ENV_NAME, lambda cfg: MAPFRLlibEnv(cfg))
    env_config = dict(env_config or {})
    model_config: dict = {"fcnet_hiddens": list(hidden), "head_fcnet_hiddens": [64]}
    if env_config.get("layout") == "hwc":   # channels-last window: RLlib's CNN encoder
        model_config["conv_filters"] = [[16, 3, 1], [32, 3, 1]]
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=envs_per_runner)
        .multi_agent(policies={MODULE_ID},
                     policy_mapping_fn=lambda agent_id, episode, **kw: MODULE_ID)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            MODULE_ID: RLModuleSpec(module_class=ActionMaskingTorchRLModule,
                                    model_config=model_config)}))
        .training(train_batch_size_per_learner=train_batch, minibatch_size=minibatch,
                  num_epochs=epochs, lr=3e-4)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--env-runners", type=int, default=2, help="sampling workers (0: local)")
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--layout", choices=("flat", "hwc"), default="flat")
    ap.add_argument("--ray-address", default=None, help="'auto' joins a running cluster")
    args = ap.parse_args()
    import ray

    ray.init(address=args.ray_address)
    algo = ppo_config({"num_agents": args.agents, "layout": args.layout},
                      env_runners=args.env_runners).build_algo()
    for i in range(args.iterations):
        result = algo.train()
        runners = result.get("env_runners", {})
        print(f"iteration {i + 1}: episode return mean "
              f"{runners.get('episode_return_mean', float('nan')):.1f}, "
              f"env steps {runners.get('num_env_steps_sampled_lifetime', '?')}")
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
