"""Imitation of the planners: record expert demonstrations, behaviour cloning, PPO warm start.

Recording (:func:`record_demonstrations`): an :class:`~mapf_env.policies.ExpertPolicy` (PBS by
default, ``replan="on_deviation"``) drives a :class:`~mapf_env.envs.parallel.MAPFParallelEnv`; at
every step each live agent's observation window, action mask and the expert's action are stored
as one sample (parameter sharing: agents are interchangeable samples). With ``noise=p`` each
agent's *executed* action is replaced, with probability ``p``, by a random allowed one while the
*recorded label* stays the expert's; the expert then replans from the perturbed state, so the
data covers states slightly off the expert's own trajectories (DART-style noise injection), which
a cloned policy visits as soon as it makes a mistake. With ``learner=`` (DAgger) the learner's
actions are executed (the expert's with probability ``beta`` per agent) and the expert labels the
states the learner reaches, including the head-on and crossing conflicts in which a cloned policy
deadlocks and which never occur in conflict-free expert plans. Steps on which the planner failed (timeout,
infeasible) are not recorded. Per-agent discounted returns (``gamma``) of the env rewards are
stored too, so cloning can also fit the value head used by PPO afterwards.

The dataset (:class:`Demonstrations`) is one ``.npz`` file: ``observations`` ``(M, C, S, S)``
int8 holding ``round(window * obs_scale)`` (exact: channels 0-2 are 0/1 and the cost-to-go
channel is a multiple of ``1 / (2r)``), ``obs_scale`` ``(C,)``, ``actions`` ``(M,)`` int8,
``masks`` ``(M, 5)`` bool, ``rewards`` / ``returns`` ``(M,)`` float32, ``episode``, ``step``,
``agent`` ``(M,)`` int32, per-episode ``episode_success``, ``episode_soc``, ``episode_steps``,
and ``meta`` (JSON: map, agents, expert, seeds, noise, gamma, obs_radius, max_cycles).

Cloning (:func:`behaviour_cloning`): cross-entropy of the policy's masked action distribution
on the expert labels, plus ``value_coef`` times the squared error of the value head on the
returns, with Adam, on an SB3 actor-critic policy in place (``model.policy``). A ``PPO`` (or
``MaskablePPO``) model whose policy was cloned this way is then fine-tuned with ``model.learn``
(:func:`mapf_env.rl.train.train` with ``algo="bc+ppo"``).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from mapf_env.errors import DatasetError
from mapf_env.types import NUM_ACTIONS

DATASET_VERSION = 1
_ARRAYS = ("observations", "obs_scale", "actions", "masks", "rewards", "returns", "episode",
           "step", "agent", "episode_success", "episode_soc", "episode_steps")


@dataclass
class Demonstrations:
    """Expert demonstrations (module docstring for the fields)."""

    observations: np.ndarray
    obs_scale: np.ndarray
    actions: np.ndarray
    masks: np.ndarray
    rewards: np.ndarray
    returns: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    agent: np.ndarray
    episode_success: np.ndarray
    episode_soc: np.ndarray
    episode_steps: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    @property
    def num_episodes(self) -> int:
        return int(self.episode_success.shape[0])

    def windows(self, index: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Float32 observation windows (as the env returns them) of the selected samples."""
        q = self.observations[index].astype(np.float32)
        return q / self.obs_scale.reshape(1, -1, 1, 1)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the ``.npz`` (compressed); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        meta = {**self.meta, "version": DATASET_VERSION}
        with open(path, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Demonstrations:
        """Read a dataset written by :meth:`save`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [n for n in (*_ARRAYS, "meta") if n not in data.files]
                if missing:
                    raise DatasetError(f"{path}: expected a demonstrations file with arrays "
                                       f"{list(_ARRAYS)}, found it missing {missing}")
                arrays = {name: data[name] for name in _ARRAYS}
                meta = json.loads(str(data["meta"]))
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path}: expected a demonstrations .npz, found an unreadable "
                               f"file ({exc})") from exc
        if meta.get("version") != DATASET_VERSION:
            raise DatasetError(f"{path}: expected dataset version {DATASET_VERSION}, found "
                               f"{meta.get('version')!r}")
        return cls(**arrays, meta=meta)

    @classmethod
    def concatenate(cls, parts: list[Demonstrations]) -> Demonstrations:
        """One dataset from several (episode numbers are renumbered)."""
        if not parts:
            raise DatasetError("expected at least one dataset to concatenate, found none")
        offset = 0
        episodes = []
        for part in parts:
            episodes.append(part.episode + offset)
            offset += part.num_episodes
        cat = {name: np.concatenate([getattr(p, name) for p in parts]) for name in _ARRAYS
               if name not in ("obs_scale", "episode")}
        meta = {**parts[0].meta, "parts": [p.meta for p in parts]}
        return cls(**cat, obs_scale=parts[0].obs_scale, episode=np.concatenate(episodes),
                   meta=meta)


def _obs_scale(obs_radius: int, channels: int) -> np.ndarray:
    scale = np.ones(channels, dtype=np.float32)
    scale[-1] = 2 * obs_radius  # cost-to-go: multiples of 1/(2r)
    return scale


def _quantise(windows: np.ndarray, scale: np.ndarray) -> np.ndarray:
    q = np.rint(windows * scale.reshape(1, -1, 1, 1))
    if not np.allclose(q / scale.reshape(1, -1, 1, 1), windows, atol=1e-6):
        raise DatasetError("expected observation windows on the 1/(2r) grid (exact int8 "
                           "storage), found other values; the observation layout changed")
    return q.astype(np.int8)


def _discounted(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Per-agent discounted returns of ``rewards`` ``(T, N)`` (0 after the last step)."""
    out = np.zeros_like(rewards, dtype=np.float64)
    acc = np.zeros(rewards.shape[1], dtype=np.float64)
    for t in range(rewards.shape[0] - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        out[t] = acc
    return out.astype(np.float32)


def record_demonstrations(map: Any, scen: Any = None, *, num_agents: int | None = None,
                          episodes: int = 10, seed: int = 0, expert: str = "pbs",
                          noise: float = 0.0, gamma: float = 0.99, time_limit: float = 10.0,
                          max_cycles: int = 256, obs_radius: int = 5,
                          max_samples: int | None = None, progress: bool = False,
                          learner: Any = None, beta: float = 0.0,
                          **env_kwargs: Any) -> Demonstrations:
    """Run the expert through the env and collect ``(observation, mask, action)`` samples.

    Args:
        map, scen, num_agents, max_cycles, obs_radius, **env_kwargs: as
            :func:`mapf_env.parallel_env` (``scen=None``: a generated scenario per episode).
        episodes: episodes to record (episode ``k`` uses ``env.reset(seed=seed + k)``).
        seed: first episode seed; also seeds the noise.
        expert: planner name for :class:`~mapf_env.policies.ExpertPolicy`.
        noise: probability that an agent's executed action is a random allowed one.
        gamma: discount of the stored returns.
        time_limit: seconds per planner call.
        max_samples: stop after the episode during which this many samples were collected.
        progress: show a progress bar over episodes.
        learner: DAgger: a policy with ``reset(env, seed)`` and ``choose(windows, masks)`` (e.g.
            :class:`~mapf_env.rl.SB3Policy`) whose actions are *executed* while the expert's
            are recorded as labels; None executes the expert's.
        beta: with a learner, the probability that an agent executes the expert's action
            instead of the learner's in a step (DAgger's mixture).
    """
    import mapf_env
    from mapf_env.evaluation.progress import progress_bar
    from mapf_env.policies.expert import ExpertPolicy

    if not 0.0 <= float(noise) <= 1.0:
        raise DatasetError(f"expected noise in [0, 1], found {noise}")
    env = mapf_env.parallel_env(map, scen, num_agents=num_agents, max_cycles=max_cycles,
                                obs_radius=obs_radius, **env_kwargs)
    policy = ExpertPolicy(expert, replan="on_deviation", time_limit=time_limit)
    rng = np.random.default_rng(seed)
    agents = env.possible_agents
    n = len(agents)
    shape = env.observation_space(agents[0]).shape
    assert shape is not None, "the env's observation space is a Box"
    scale = _obs_scale(obs_radius, shape[0])
    chunks: dict[str, list[np.ndarray]] = {k: [] for k in ("observations", "actions", "masks",
                                                           "rewards", "returns", "episode",
                                                           "step", "agent")}
    ep_success, ep_soc, ep_steps = [], [], []
    total = 0
    with progress_bar(episodes, f"recording {expert}", enabled=progress) as bar:
        for k in range(int(episodes)):
            obs, infos = env.reset(seed=int(seed) + k)
            policy.reset(env, seed=int(seed) + k)
            if learner is not None:
                learner.reset(env, seed=int(seed) + k)
            windows, labels, masks, rewards, keep = [], [], [], [], []
            arrival = np.zeros(n, dtype=np.int64)
            at_goal = env.unwrapped.at_goal
            t = 0
            while env.agents:
                window = np.stack([obs[a] for a in agents])
                mask = np.stack([infos[a]["action_mask"] for a in agents]).astype(bool)
                mask[:, 0] = True
                label_dict = policy.act(env, obs)
                failed = bool(policy.last_info is not None and policy.last_info.failure)
                label = np.array([label_dict[a] for a in agents], dtype=np.int64)
                executed = label.copy()
                if learner is not None:
                    own = learner.choose(window, mask)
                    use = rng.random(n) >= beta
                    executed[use] = own[use]
                if noise > 0:
                    flip = rng.random(n) < noise
                    for i in np.flatnonzero(flip):
                        executed[i] = rng.choice(np.flatnonzero(mask[i]))
                obs, rew, _term, _trunc, infos = env.step(dict(zip(agents, executed.tolist(), strict=True)))
                t += 1
                now = env.unwrapped.at_goal
                arrival[now & ~at_goal] = t
                at_goal = now
                windows.append(window)
                labels.append(label)
                masks.append(mask)
                rewards.append(np.array([rew[a] for a in agents], dtype=np.float32))
                keep.append(not failed)
            steps = t
            ret = _discounted(np.stack(rewards), gamma) if rewards else np.zeros((0, n))
            rows = np.flatnonzero(keep)
            if rows.size:
                chunks["observations"].append(_quantise(np.stack(windows)[rows].reshape(
                    -1, *window.shape[1:]), scale))
                chunks["actions"].append(np.stack(labels)[rows].reshape(-1).astype(np.int8))
                chunks["masks"].append(np.stack(masks)[rows].reshape(-1, NUM_ACTIONS))
                chunks["rewards"].append(np.stack(rewards)[rows].reshape(-1))
                chunks["returns"].append(ret[rows].reshape(-1))
                chunks["episode"].append(np.full(rows.size * n, k, dtype=np.int32))
                chunks["step"].append(np.repeat(rows.astype(np.int32), n))
                chunks["agent"].append(np.tile(np.arange(n, dtype=np.int32), rows.size))
                total += rows.size * n
            ep_success.append(bool(at_goal.all()))
            ep_soc.append(int(np.where(at_goal, arrival, steps).sum()))
            ep_steps.append(steps)
            bar.update(1)
            if max_samples is not None and total >= max_samples:
                break
    env.close()
    if total == 0:
        raise DatasetError("expected at least one recorded step, found none (every planner "
                           "call failed?)")
    arrays = {k: np.concatenate(v) for k, v in chunks.items()}
    meta = {"map": env.unwrapped.grid.name, "scenario": None if scen is None else str(scen),
            "num_agents": n, "expert": expert, "seed": int(seed), "episodes": len(ep_steps),
            "noise": float(noise), "gamma": float(gamma), "obs_radius": int(obs_radius),
            "learner": None if learner is None else str(getattr(learner, "name", "learner")),
            "beta": float(beta),
            "max_cycles": int(max_cycles)}
    return Demonstrations(**arrays, obs_scale=scale,
                          episode_success=np.array(ep_success, dtype=bool),
                          episode_soc=np.array(ep_soc, dtype=np.int64),
                          episode_steps=np.array(ep_steps, dtype=np.int64), meta=meta)


@dataclass
class CloningEpoch:
    """One epoch of :func:`behaviour_cloning`: mean losses and label accuracy on the data."""

    epoch: int
    loss: float
    action_loss: float
    value_loss: float
    accuracy: float
    seconds: float


def behaviour_cloning(policy: Any, demos: Demonstrations, *, epochs: int = 5,
                      batch_size: int = 512, learning_rate: float = 1e-3,
                      value_coef: float = 0.05, seed: int = 0, progress: bool = False,
                      time_budget_s: float | None = None,
                      on_epoch: Callable[[CloningEpoch], None] | None = None
                      ) -> list[CloningEpoch]:
    """Fit an SB3 actor-critic ``policy`` (e.g. ``model.policy``) to the demonstrations in place.

    Args:
        policy: an SB3 ``ActorCriticPolicy`` (or sb3-contrib's maskable one).
        demos: the dataset.
        epochs: passes over the data (stops early once ``time_budget_s`` is spent).
        batch_size, learning_rate: Adam minibatch size and step size.
        value_coef: weight of the value-head regression on the discounted returns (0: off).
        seed: shuffling seed.
        progress: a progress bar over minibatches.
        time_budget_s: stop after the minibatch during which this many seconds passed.
        on_epoch: called with each epoch's summary.
    """
    from mapf_env.evaluation.progress import progress_bar
    from mapf_env.rl.policy import action_logits

    if len(demos) == 0:
        raise DatasetError("expected a non-empty demonstrations dataset, found 0 samples")
    device = policy.device
    optimiser = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    rng = np.random.default_rng(seed)
    m = len(demos)
    batches = math.ceil(m / batch_size)
    history: list[CloningEpoch] = []
    start = time.perf_counter()
    policy.set_training_mode(True)
    scale = torch.as_tensor(demos.obs_scale.reshape(1, -1, 1, 1), device=device)
    with progress_bar(epochs * batches, "behaviour cloning", enabled=progress) as bar:
        for epoch in range(int(epochs)):
            t0 = time.perf_counter()
            order = rng.permutation(m)
            sums = np.zeros(4)
            out_of_time = False
            for b in range(batches):
                idx = np.sort(order[b * batch_size:(b + 1) * batch_size])
                obs = torch.as_tensor(demos.observations[idx], device=device).float() / scale
                actions = torch.as_tensor(demos.actions[idx].astype(np.int64), device=device)
                masks = torch.as_tensor(demos.masks[idx], device=device)
                logits = action_logits(policy, obs).masked_fill(~masks, -1e8)
                action_loss = F.cross_entropy(logits, actions)
                loss = action_loss
                value_loss = torch.zeros((), device=device)
                if value_coef > 0:
                    returns = torch.as_tensor(demos.returns[idx], device=device)
                    values = policy.predict_values(obs).flatten()
                    value_loss = F.mse_loss(values, returns)
                    loss = loss + value_coef * value_loss
                optimiser.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
                optimiser.step()
                acc = (logits.argmax(1) == actions).float().mean()
                sums += np.array([loss.item(), action_loss.item(), value_loss.item(),
                                  acc.item()]) * len(idx)
                bar.update(1)
                if time_budget_s is not None and time.perf_counter() - start > time_budget_s:
                    out_of_time = True
                    break
            seen = max(1, min(m, (b + 1) * batch_size))
            means = (sums / seen).tolist()
            summary = CloningEpoch(epoch, means[0], means[1], means[2], means[3],
                                   seconds=time.perf_counter() - t0)
            history.append(summary)
            if on_epoch is not None:
                on_epoch(summary)
            if out_of_time:
                break
    policy.set_training_mode(False)
    return history
