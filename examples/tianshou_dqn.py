"""Tianshou 2.0 on the AEC env with action masks: one DQN shared by every robot.

What to set (docs/rl-clients.md): the AEC env (``mapf_env.env``) with
``action_mask_in_obs=True``, wrapped in ``tianshou.env.PettingZooEnv`` (it turns the
``{"observation", "action_mask"}`` dict into Tianshou's ``obs`` / ``mask``, and DQN never picks a
masked move); one ``DQN`` object listed once per agent in ``MultiAgentOffPolicyAlgorithm`` is a
shared policy (every agent's transitions train the same network).

    python examples/tianshou_dqn.py --agents 4 --steps 2000
"""

from __future__ import annotations

import argparse

import mapf_env


def make_env(num_agents: int = 4, map: str = "empty-8-8", max_cycles: int = 32,
             obs_radius: int = 2):
    from tianshou.env import PettingZooEnv

    aec = mapf_env.env(map, None, num_agents=num_agents, max_cycles=max_cycles,
                       obs_radius=obs_radius, action_mask_in_obs=True)
    return PettingZooEnv(aec)


def build(num_agents: int = 4, lr: float = 1e-3, buffer_size: int = 20_000, **env_kwargs):
    """The shared-DQN algorithm and a training collector over one env."""
    import numpy as np
    from tianshou.algorithm import DQN
    from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
    from tianshou.algorithm.multiagent.marl import MultiAgentOffPolicyAlgorithm
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.utils.net.common import Net

    env = make_env(num_agents, **env_kwargs)
    obs_space = env.observation_space["observation"]
    net = Net(state_shape=int(np.prod(obs_space.shape)), action_shape=env.action_space.n,
              hidden_sizes=[128, 128])
    policy = DiscreteQLearningPolicy(model=net, action_space=env.action_space,
                                     observation_space=obs_space, eps_training=0.1)
    dqn = DQN(policy=policy, optim=AdamOptimizerFactory(lr=lr), gamma=0.95,
              target_update_freq=200)
    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=[dqn] * num_agents, env=env)
    envs = DummyVectorEnv([lambda: make_env(num_agents, **env_kwargs)])
    collector = Collector(algorithm.policy, envs, VectorReplayBuffer(buffer_size, 1),
                          exploration_noise=True)
    return algorithm, collector, dqn


def train(num_agents: int = 4, steps: int = 2000, batch_size: int = 64, **env_kwargs):
    """Collect ``steps`` AEC turns, updating the shared DQN after each 100; returns the DQN and
    the mean episode return seen."""
    from tianshou.utils.torch_utils import policy_within_training_step, torch_train_mode

    algorithm, collector, dqn = build(num_agents, **env_kwargs)
    collector.reset()
    returns = []
    for _ in range(max(1, steps // 100)):
        with policy_within_training_step(algorithm.policy):
            stats = collector.collect(n_step=100)
            if stats.n_collected_episodes:
                returns.append(float(stats.returns.mean()))
            with torch_train_mode(algorithm):
                algorithm.update(buffer=collector.buffer, sample_size=batch_size)
    return dqn, returns


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    _, returns = train(args.agents, args.steps)
    print(f"episodes: {len(returns)}; mean return first {returns[:1]} last {returns[-1:]}")


if __name__ == "__main__":
    main()
