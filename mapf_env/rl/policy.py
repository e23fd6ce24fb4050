"""SB3Policy: a trained SB3 model as a :class:`~mapf_env.policies.base.Policy`.

``SB3Policy(model)`` (or ``SB3Policy.load("model.zip")``) runs a PPO / MaskablePPO model, trained
with parameter sharing on the per-agent observation window, in :func:`mapf_env.evaluation.run_episode`,
:func:`~mapf_env.evaluation.evaluate` and ``mapf-env run --policy model.zip`` exactly like an
expert. Each ``act`` call stacks the observations of the live agents into one batch, runs one
forward pass of the policy network, and masks the moves into walls / off the map (the env's
action masks) before choosing:

* ``deterministic=False`` (default): a sample from the policy's distribution
  (``softmax(logits / temperature)``) restricted to the allowed actions, drawn with a
  ``torch.Generator`` seeded from ``reset``'s seed (or the constructor's ``seed``), so a seeded
  episode is reproducible. Sampling breaks the symmetric deadlocks that a deterministic
  decentralised policy gets stuck in (two agents whose moves target the same cell both wait,
  see the same windows again, and repeat);
* ``deterministic=True``: the most probable allowed action (deadlocks often; docs/rl.md).

The model sees only each agent's own window; nothing is centralised at decision time.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mapf_env.errors import MapfEnvError
from mapf_env.policies.base import action_masks
from mapf_env.types import EnvLike


def _observation_window(obs: Any) -> np.ndarray:
    if isinstance(obs, dict):
        obs = obs["observation"]
    return np.asarray(obs, dtype=np.float32)


def model_algorithm(path: str | Path) -> str:
    """``"maskable-ppo"`` or ``"ppo"``: which SB3 class saved ``path`` (from its ``data`` entry)."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise MapfEnvError(f"expected an SB3 model zip at {path}, found an unreadable file "
                           f"({exc})") from exc
    policy_class = data.get("policy_class", {})
    text = json.dumps(policy_class)
    if "sb3_contrib" in text or "Maskable" in text:
        return "maskable-ppo"
    return "ppo"


def load_model(path: str | Path, device: str = "auto") -> Any:
    """Load a PPO or MaskablePPO model saved by :mod:`mapf_env.rl` (class detected)."""
    if model_algorithm(path) == "maskable-ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO.load(str(path), device=device)
    from stable_baselines3 import PPO

    return PPO.load(str(path), device=device)


class SB3Policy:
    """Drive every agent with one shared SB3 policy network (module docstring).

    Args:
        model: a trained ``PPO`` or ``MaskablePPO`` (anything with ``.policy`` an SB3
            ``ActorCriticPolicy`` and ``.device``).
        deterministic: argmax (True) or sample (False, default) among the allowed actions.
        temperature: sampling temperature (logits are divided by it; below 1 sharpens the
            distribution towards the argmax, which keeps agents on their goals while still
            breaking deadlocks).
        seed: fixed sampling seed for every episode; None uses the episode seed of :meth:`reset`.
        name: label in records and plots.
    """

    def __init__(self, model: Any, *, deterministic: bool = False, temperature: float = 1.0,
                 seed: int | None = None, name: str = "learned") -> None:
        if not hasattr(model, "policy"):
            raise MapfEnvError(f"expected an SB3 model with a .policy, found "
                               f"{type(model).__name__}")
        self.model = model
        self.deterministic = bool(deterministic)
        if not float(temperature) > 0:
            raise MapfEnvError(f"expected a positive temperature, found {temperature!r}")
        self.temperature = float(temperature)
        self.seed = seed
        self.name = name
        self.last_info = None
        self._generator = torch.Generator(device="cpu")
        self._shape = tuple(model.policy.observation_space.shape)

    @property
    def obs_radius(self) -> int:
        """The observation radius the model was trained with (its window is ``2r+1`` wide)."""
        return (self._shape[-1] - 1) // 2

    @classmethod
    def load(cls, path: str | Path, *, device: str = "auto", **kwargs: Any) -> SB3Policy:
        """The policy of a model zip saved by ``model.save`` (PPO or MaskablePPO)."""
        return cls(load_model(path, device=device), **kwargs)

    def reset(self, env: EnvLike, seed: int | None = None) -> None:
        chosen = self.seed if self.seed is not None else seed
        if chosen is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(int(chosen))

    def act(self, env: EnvLike, observations: dict[str, Any]) -> dict[str, int]:
        """One action per agent in ``observations``, from one batched forward pass."""
        agents = list(observations)
        if not agents:
            return {}
        batch = np.stack([_observation_window(observations[a]) for a in agents])
        if batch.shape[1:] != self._shape:
            raise MapfEnvError(f"expected observations of shape {self._shape} (the model's "
                               f"obs_radius={self.obs_radius}), found {batch.shape[1:]}; build "
                               f"the env with obs_radius={self.obs_radius}")
        mask = _masks(env, observations, agents)
        mask[:, 0] = True
        chosen = self.choose(batch, mask)
        return dict(zip(agents, chosen.tolist(), strict=True))

    def choose(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Actions ``(B,)`` for a batch of windows ``(B, C, S, S)`` and bool masks ``(B, 5)``."""
        policy = self.model.policy
        with torch.no_grad():
            obs = torch.as_tensor(batch, device=policy.device)
            logits = action_logits(policy, obs)
            allowed = torch.as_tensor(mask, device=logits.device)
            logits = logits.masked_fill(~allowed, -torch.inf)
            if self.deterministic:
                actions = logits.argmax(dim=1)
            else:
                probs = torch.softmax(logits / self.temperature, dim=1).cpu()
                actions = torch.multinomial(probs, 1, generator=self._generator).squeeze(1)
        return actions.cpu().numpy().astype(np.int64)


def _masks(env: EnvLike, observations: dict[str, Any], agents: list[str]) -> np.ndarray:
    """``(B, 5)`` bool wall masks of ``agents``; straight from the env's positions when it
    exposes them (this package's env), else through :func:`mapf_env.policies.action_masks`."""
    base = getattr(env, "unwrapped", env)
    positions = getattr(base, "positions", None)
    grid = getattr(base, "grid", None)
    if positions is not None and grid is not None and hasattr(base, "agent_index"):
        rows = np.fromiter((base.agent_index(a) for a in agents), dtype=np.int64,
                           count=len(agents))
        return grid.neighbors[positions[rows]] >= 0
    masks = action_masks(env, observations)
    return np.stack([masks[a] for a in agents])


def action_logits(policy: Any, obs: torch.Tensor) -> torch.Tensor:
    """Unnormalised action scores ``(B, 5)`` of an SB3 actor-critic policy (no masking)."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    latent_pi = policy.mlp_extractor.forward_actor(features)
    return policy.action_net(latent_pi)
