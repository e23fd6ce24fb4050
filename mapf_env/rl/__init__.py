"""Reinforcement and imitation learning for the MAPF env with stable-baselines3 and torch.

Requires the ``rl`` extra (``pip install 'mapf_env[rl]'``). Importing this package registers the
single-agent Gymnasium view ``mapf_env/MAPFSingle-v0`` and the ``.zip`` model loader of
:mod:`mapf_env.policies.loaders` (:mod:`mapf_env.rl.loading`).

* :func:`make_vec_env` / :class:`MAPFVecEnv`: an SB3 ``VecEnv`` over the batched env, one row per
  agent (parameter sharing), auto-reset, ``terminal_observation`` / ``TimeLimit.truncated``,
  Monitor-style episode infos, ``action_masks()`` for ``MaskablePPO``;
* :class:`MAPFSingleEnv`: one agent as a Gymnasium env, the others driven by a policy;
* :class:`MAPFWindowCNN`: the features extractor for the observation window;
* :class:`SB3Policy`: a trained model as a :class:`~mapf_env.policies.Policy`;
* :func:`record_demonstrations` / :class:`Demonstrations` / :func:`behaviour_cloning`: imitation
  of PBS;
* :func:`mapf_env.rl.train.train` / :class:`TrainConfig`: what ``mapf-env train`` runs.

>>> from mapf_env.rl import make_vec_env                                  # doctest: +SKIP
>>> venv = make_vec_env("warehouse-10-20-10-2-1", None, num_envs=2, num_agents=64)  # doctest: +SKIP
>>> from stable_baselines3 import PPO                                     # doctest: +SKIP
>>> PPO("MlpPolicy", venv, policy_kwargs=default_policy_kwargs()).learn(10_000)  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

from mapf_env.rl.algos import ALGOS
from mapf_env.rl.loading import register as _register_model_loader
from mapf_env.rl.single import SINGLE_ENV_ID, MAPFSingleEnv, register_single_env

# torch and stable-baselines3 load on first use of a name below, so that ``mapf-env`` commands
# that do not train (and the gymnasium registration) stay fast.
_LAZY = {
    "evaluate_instances": "heldout", "held_out_instances": "heldout",
    "Demonstrations": "imitation", "behaviour_cloning": "imitation",
    "record_demonstrations": "imitation",
    "MAPFWindowCNN": "networks", "default_policy_kwargs": "networks",
    "SB3Policy": "policy", "load_model": "policy",
    "TrainConfig": "train", "TrainResult": "train",
    "MAPFVecEnv": "vec_env", "make_vec_env": "vec_env",
}


def __getattr__(name: str) -> Any:
    if name == "train":  # the module (its function is mapf_env.rl.train.train)
        return importlib.import_module("mapf_env.rl.train")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mapf_env.rl' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"mapf_env.rl.{module}"), name)
    globals()[name] = value
    return value


register_single_env()
_register_model_loader()  # make_policy("model.zip") loads SB3 models

__all__ = [
    "ALGOS",
    "SINGLE_ENV_ID",
    "Demonstrations",
    "MAPFSingleEnv",
    "MAPFVecEnv",
    "MAPFWindowCNN",
    "SB3Policy",
    "TrainConfig",
    "TrainResult",
    "behaviour_cloning",
    "default_policy_kwargs",
    "evaluate_instances",
    "held_out_instances",
    "load_model",
    "make_vec_env",
    "record_demonstrations",
    "register_single_env",
]
