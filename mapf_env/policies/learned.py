"""A small learned scorer of moves and the policy that runs it (numpy only at decision time).

The model (:class:`MLPScorer`) maps an agent's dense window (:mod:`mapf_env.envs.dense`,
flattened) through two ReLU layers to five action scores (logits over 0 wait, 1 up, 2 down,
3 left, 4 right). It is stored as one ``.npz`` of its weights with a JSON *model card* beside it
(same stem, ``.json``) that names the observation it was trained on (radius, channels), how it
was trained (the command, the data, the seed, the commit) and what it measured.

:class:`LearnedPolicy` builds the windows itself from the env's state (current cells, current
goals, which agents are on the map), so it declares ``needs_observations = False`` and runs in
any env of this package whatever its ``obs_radius``. It exposes

* ``action_scores(env, observations) -> (B, 5)`` float64 for the agents in ``observations``
  (their order), with ``-inf`` on moves into walls or off the map: the
  :class:`~mapf_env.policies.shield.ScoringPolicy` protocol the collision shield reads;
* ``act(env, observations)``: unshielded decoding, each agent on its own: a sample from
  ``softmax(scores / temperature)`` (default; seeded from ``reset``'s seed) or the argmax
  (``deterministic=True``, which deadlocks, see docs/rl.md).

The bundled model (:func:`bundled_model_path`, ``learned-guide``) is package data: a
guide-imitation model (dense channels + :data:`GUIDE_CHANNELS`); ``make_policy("learned")``
runs it in the guided shield (:mod:`mapf_env.policies.learned_guide`),
``make_policy("learned:shield=none")`` without one
(:class:`~mapf_env.policies.guide_imitation.GuideImitationPolicy`). The dense-only model
(:func:`bundled_dense_path`, ``learned-dense``, this module's :class:`LearnedPolicy`) stays
bundled for the variants that read dense windows only (``learned:shield=lacam``,
``learned:shield=none:guide=true``).
"""

from __future__ import annotations

import ctypes
import glob
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.envs.dense import DENSE_CHANNELS, DenseObserver
from mapf_env.errors import MapfEnvError
from mapf_env.policies.base import instance_agents

MODEL_FORMAT = 1
#: The shipped model that ``learned`` and ``learned:shield=none`` run (``mapf_env/data/models``).
BUNDLED_MODEL = "learned-guide"
#: The shipped dense-only model (8 dense channels): what the variants that need a dense model
#: run by default (``learned:shield=lacam``, ``learned:shield=none:guide=true``).
BUNDLED_DENSE_MODEL = "learned-dense"
#: Policy-side guide channels of the guide-imitation experiment
#: (:mod:`mapf_env.policies.guide_imitation`); a model may end with them.
GUIDE_CHANNELS: tuple[str, ...] = ("guide_self", "guide_next", "priority_above")


def bundled_model_path() -> Path:
    """The ``.npz`` of the model shipped with the package (``mapf_env/data/models``)."""
    return Path(__file__).resolve().parent.parent / "data" / "models" / f"{BUNDLED_MODEL}.npz"


def bundled_dense_path() -> Path:
    """The ``.npz`` of the shipped dense-only model (:data:`BUNDLED_DENSE_MODEL`)."""
    return bundled_model_path().with_name(f"{BUNDLED_DENSE_MODEL}.npz")


def card_path(model_path: str | Path) -> Path:
    return Path(model_path).with_suffix(".json")


def _openblas_threads() -> tuple[Any, Any] | None:
    """``(get, set)`` of numpy's bundled OpenBLAS thread count, None when not found."""
    try:
        libs = glob.glob(os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs",
                                      "libscipy_openblas*"))
        for path in libs:
            lib = ctypes.CDLL(path)
            for suffix in ("64_", ""):
                get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None)
                put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    return get, put
    except OSError:
        pass
    return None


_BLAS = _openblas_threads()


class MLPScorer:
    """``scores = W3 relu(W2 relu(W1 x + b1) + b2) + b3`` on flattened windows (float32).

    Args:
        layers: ``[(W, b), ...]`` with ``W`` of shape ``(in, out)``.
        radius, channels: the dense observation the model reads.
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], radius: int,
                 channels: tuple[str, ...]) -> None:
        self.layers = [(np.ascontiguousarray(w, dtype=np.float32),
                        np.ascontiguousarray(b, dtype=np.float32)) for w, b in layers]
        self.radius = int(radius)
        self.channels = tuple(channels)
        size = 2 * self.radius + 1
        expected = len(self.channels) * size * size
        if self.layers[0][0].shape[0] != expected or self.layers[-1][0].shape[1] != 5:
            raise MapfEnvError(f"expected a scorer from {expected} inputs to 5 scores, found "
                               f"layers {[w.shape for w, _ in self.layers]}")

    @property
    def num_parameters(self) -> int:
        return int(sum(w.size + b.size for w, b in self.layers))

    def scores(self, x: np.ndarray) -> np.ndarray:
        """``(B, 5)`` float32 scores of ``(B, C, S, S)`` (or flattened) windows."""
        h = np.asarray(x, dtype=np.float32).reshape(x.shape[0], -1)
        # One BLAS thread: these products are small, and on a loaded machine OpenBLAS's
        # spinning worker threads made a 100-agent step 30x slower (docs/rl.md).
        blas = _BLAS
        threads = blas[0]() if blas is not None else 1
        if blas is not None and threads != 1:
            blas[1](1)
        try:
            for k, (w, b) in enumerate(self.layers):
                h = h @ w
                h += b
                if k < len(self.layers) - 1:
                    np.maximum(h, 0.0, out=h)
        finally:
            if blas is not None and threads != 1:
                blas[1](threads)
        return h

    def save(self, path: str | Path, card: dict[str, Any] | None = None) -> Path:
        """Write the weights (``.npz``) and, with ``card``, the model card (``.json``)."""
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {}
        for k, (w, b) in enumerate(self.layers):
            arrays[f"w{k}"], arrays[f"b{k}"] = w, b
        meta = {"format": MODEL_FORMAT, "radius": self.radius, "channels": list(self.channels),
                "layers": len(self.layers)}
        with open(path, "wb") as fh:
            savez: Any = np.savez_compressed   # numpy's stub types **arrays as allow_pickle
            savez(fh, meta=np.array(json.dumps(meta)), **arrays)
        if card is not None:
            card = {**card, "model": {**meta, "parameters": self.num_parameters,
                                      "file": path.name}}
            card_path(path).write_text(json.dumps(card, indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> MLPScorer:
        path = Path(path)
        if not path.is_file():
            raise MapfEnvError(f"expected a learned model (.npz) at {path}, found no such file")
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                layers = [(data[f"w{k}"], data[f"b{k}"]) for k in range(int(meta["layers"]))]
        except (OSError, KeyError, ValueError) as exc:
            raise MapfEnvError(f"{path}: expected a learned model .npz with meta and w0/b0.., "
                               f"found an unreadable file ({exc})") from exc
        if meta.get("format") != MODEL_FORMAT:
            raise MapfEnvError(f"{path}: expected model format {MODEL_FORMAT}, found "
                               f"{meta.get('format')!r}")
        unknown = [c for c in meta["channels"] if c not in DENSE_CHANNELS + GUIDE_CHANNELS]
        if unknown:
            raise MapfEnvError(f"{path}: expected channels from "
                               f"{list(DENSE_CHANNELS + GUIDE_CHANNELS)}, found "
                               f"{unknown}")
        return cls(layers, int(meta["radius"]), tuple(meta["channels"]))


class LearnedPolicy:
    """Drive every agent with one shared :class:`MLPScorer` (module docstring).

    Args:
        scorer: the model.
        deterministic: argmax instead of sampling in :meth:`act`.
        temperature: sampling temperature of :meth:`act`.
        seed: fixed sampling seed; None uses each episode's seed from :meth:`reset`.
        name: label in records and plots.
    """

    needs_observations = False

    def __init__(self, scorer: MLPScorer, *, deterministic: bool = False,
                 temperature: float = 1.0, seed: int | None = None,
                 name: str = "learned:shield=none") -> None:
        if not float(temperature) > 0:
            raise MapfEnvError(f"expected a positive temperature, found {temperature!r}")
        self.scorer = scorer
        self.deterministic = bool(deterministic)
        self.temperature = float(temperature)
        self.seed = seed
        self.name = name
        self.last_info = None
        self.last_score_s = 0.0
        self._rng = np.random.default_rng(seed)
        self._observer: DenseObserver | None = None

    def observer(self, env: Any) -> DenseObserver:
        grid = env.unwrapped.grid
        if self._observer is None or self._observer.grid is not grid:
            self._observer = DenseObserver(grid, self.scorer.radius, self.scorer.channels)
        return self._observer

    def reset(self, env: Any, seed: int | None = None) -> None:
        chosen = self.seed if self.seed is not None else seed
        self._rng = np.random.default_rng(chosen)
        self.observer(env).reset()

    def prepare(self, env: Any) -> None:
        """Fill the dense window's distance rows for the env's current goals (per-episode
        setup that depends on no decision; no move changes)."""
        self.observer(env).distances(env.unwrapped.goals)

    def windows(self, env: Any, agents: list[str]) -> np.ndarray:
        """The dense windows ``(B, C, S, S)`` of ``agents`` in the env's current state."""
        base = env.unwrapped
        rows = np.fromiter((base.agent_index(a) for a in agents), dtype=np.int64,
                           count=len(agents))
        return self.observer(env).observe(base.positions, base.goals, base.present, rows=rows,
                                          step=base.num_steps)

    def action_scores(self, env: Any, observations: dict[str, Any]) -> np.ndarray:
        """``(B, 5)`` scores of the agents in ``observations``, ``-inf`` on blocked moves."""
        t0 = time.perf_counter()
        agents = list(observations)
        base = env.unwrapped
        scores = self.scorer.scores(self.windows(env, agents)).astype(np.float64)
        rows = np.fromiter((base.agent_index(a) for a in agents), dtype=np.int64,
                           count=len(agents))
        blocked = base.grid.neighbors[base.positions[rows]] < 0
        blocked[:, 0] = False
        scores[blocked] = -np.inf
        self.last_score_s = time.perf_counter() - t0
        return scores

    def choose(self, scores: np.ndarray) -> np.ndarray:
        """Per-agent decoding of ``(B, 5)`` scores (argmax or a sample)."""
        if self.deterministic:
            return scores.argmax(axis=1)
        z = scores / self.temperature
        z = z - z.max(axis=1, keepdims=True)
        p = np.exp(z)
        p /= p.sum(axis=1, keepdims=True)
        u = self._rng.random((scores.shape[0], 1))
        return np.minimum((p.cumsum(axis=1) < u).sum(axis=1), scores.shape[1] - 1)

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        agents = list(observations)
        if not agents:
            return {}
        chosen = self.choose(self.action_scores(env, observations))
        return dict(zip(agents, chosen.tolist(), strict=True))


def load_learned(path: str | Path | None = None, **options: Any) -> LearnedPolicy:
    """The unshielded :class:`LearnedPolicy` of the dense model at ``path`` (default: the
    bundled dense model, :func:`bundled_dense_path`)."""
    return LearnedPolicy(MLPScorer.load(path or bundled_dense_path()), **options)


def env_agents(env: Any) -> list[str]:
    """The agents on the map, in the order of ``env.unwrapped.instance()``."""
    return instance_agents(env, env.unwrapped.instance())
