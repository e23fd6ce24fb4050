"""POGEMA + supersuit + SB3 side of benchmarks/rl_throughput.py; runs in its own venv.

supersuit is broken against SB3 2.9 (our venv), so this runs with the newest combination that
still works together: pogema 1.4.0, gymnasium 0.28.1, pettingzoo 1.23.1, supersuit 3.8.1,
stable-baselines3 2.0.0, numpy 1.26 (torch is the same build as ours). It imports nothing from
mapf_env.

Usage: ``python _pogema_sb3_worker.py REQUEST.json`` where the request holds ``map`` (rows of
``.``/``#``), ``starts``/``goals`` (``[[r, c], ...]``), ``obs_radius``, ``max_steps``, ``mode``
(``"learn"``: ``PPO.learn`` for ``timesteps``, whole wall time; ``"rollout"``: the same run, only
the time of its rollout-collection phases; ``"adapter"``: the same run, only the time spent
inside the vec env; ``"collect"``: random actions through the vec env for
``steps`` steps), the PPO settings ``n_steps``, ``batch_size``, ``n_epochs``, ``seed`` and
``threads``. Prints one JSON line: ``{"seconds": ..., "agent_steps": ..., "versions": {...}}``.

The policy network is the same architecture as ``mapf_env.rl.networks.MAPFWindowCNN`` (3x3
convolutions 16-32-32, strides 1-2-2, linear 128, heads 64), on POGEMA's 3-channel window.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from _sb3_timing import collection_timer as _collection_timer
from _sb3_timing import step_timer as _step_timer


def _network_kwargs():
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from torch import nn

    class WindowCNN(BaseFeaturesExtractor):
        def __init__(self, observation_space, features_dim=128):
            super().__init__(observation_space, features_dim)
            c = observation_space.shape[0]
            self.cnn = nn.Sequential(
                nn.Conv2d(c, 16, 3, padding=1), nn.ReLU(),
                nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten())
            with torch.no_grad():
                flat = self.cnn(torch.zeros(1, *observation_space.shape)).shape[1]
            self.linear = nn.Sequential(nn.Linear(flat, features_dim), nn.ReLU())

        def forward(self, obs):
            return self.linear(self.cnn(obs))

    return {"features_extractor_class": WindowCNN, "net_arch": {"pi": [64], "vf": [64]},
            "normalize_images": False}


def _vec_env(request):
    import supersuit as ss
    from pogema import GridConfig

    config = GridConfig(
        map=request["map"], agents_xy=[list(map(int, p)) for p in request["starts"]],
        targets_xy=[list(map(int, p)) for p in request["goals"]],
        obs_radius=int(request["obs_radius"]), collision_system="block_both",
        on_target="nothing", max_episode_steps=int(request["max_steps"]), seed=0)
    from pettingzoo.utils.env import ParallelEnv
    from pogema.integrations.pettingzoo import PogemaParallel

    # POGEMA's PettingZoo env is duck-typed; supersuit insists on the ParallelEnv base class
    class PogemaParallelEnv(PogemaParallel, ParallelEnv):
        pass

    env = PogemaParallelEnv(config)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, 1, num_cpus=0, base_class="stable_baselines3")
    return _ResetFix(venv)


def _ResetFix(venv):
    """supersuit 3.8's SB3 wrapper returns ``(obs, infos)`` from reset; SB3 2.0 wants ``obs``.

    The smallest patch that lets ``PPO.learn`` run; everything else is supersuit's (which
    also sets no ``terminal_observation``, so SB3 cannot bootstrap truncated episodes).
    """
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class ResetFix(VecEnvWrapper):
        def reset(self):
            out = self.venv.reset()
            return out[0] if isinstance(out, tuple) else out

        def step_wait(self):
            return self.venv.step_wait()

        def seed(self, seed=None):
            return [None] * self.num_envs

    return ResetFix(venv)


def main() -> None:
    import pogema
    import stable_baselines3
    import supersuit
    import torch

    with open(sys.argv[1]) as fh:
        request = json.load(fh)
    torch.set_num_threads(int(request.get("threads", 1)))
    venv = _vec_env(request)
    versions = {"pogema": pogema.__version__, "stable_baselines3": stable_baselines3.__version__,
                "supersuit": getattr(supersuit, "__version__", "3.8.1"), "torch": torch.__version__,
                "numpy": np.__version__}
    if request["mode"] == "collect":
        rng = np.random.default_rng(int(request["seed"]))
        venv.reset()  # supersuit 3.8's ConcatVecEnv has no seed(); POGEMA's starts are fixed
        rows = venv.num_envs
        for _ in range(int(request.get("warmup", 5))):
            venv.step(rng.integers(0, 5, size=rows))
        t0 = time.perf_counter()
        for _ in range(int(request["steps"])):
            venv.step(rng.integers(0, 5, size=rows))
        seconds = time.perf_counter() - t0
        agent_steps = rows * int(request["steps"])
    else:
        from stable_baselines3 import PPO

        torch.manual_seed(int(request["seed"]))  # PPO(seed=) would call the missing seed()
        venv.reset()  # as on mapf_env's side: first calls out of the timed run
        venv.step(np.zeros(venv.num_envs, dtype=np.int64))
        venv = _step_timer(venv)
        model = PPO("MlpPolicy", venv, n_steps=int(request["n_steps"]),
                    batch_size=int(request["batch_size"]), n_epochs=int(request["n_epochs"]),
                    policy_kwargs=_network_kwargs(), device="cpu",
                    verbose=0)
        timer = _collection_timer()
        t0 = time.perf_counter()
        model.learn(total_timesteps=int(request["timesteps"]), callback=timer)
        seconds = time.perf_counter() - t0
        agent_steps = int(model.num_timesteps)
        if request["mode"] == "rollout":
            seconds, agent_steps = timer.seconds, timer.steps
        elif request["mode"] == "adapter":
            seconds, agent_steps = venv.seconds, venv.steps
        versions["policy_parameters"] = int(sum(p.numel() for p in model.policy.parameters()))
    print(json.dumps({"seconds": seconds, "agent_steps": agent_steps, "versions": versions}))


if __name__ == "__main__":
    main()
