"""Dense demonstrations on disk: int8 windows, the expert's moves, the allowed-move masks.

Windows are stored as int8: every channel is a multiple of ``1 / scale`` (``2r`` for
cost-to-go, 32 for ``neighbour_togo``, 8 for ``stalled``, 1 otherwise), so a sample costs
``C * S * S`` bytes. :mod:`mapf_env.rl.dense_imitation` records and fits them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mapf_env.errors import DatasetError


def scales_of(channels: tuple[str, ...], radius: int) -> np.ndarray:
    table = {"cost_to_go": 2.0 * radius, "neighbour_togo": 32.0, "stalled": 8.0}
    return np.array([table.get(c, 1.0) for c in channels], dtype=np.float32)



@dataclass
class DenseDataset:
    """Samples of :func:`record`: int8 windows ``(M, C, S, S)``, moves, masks, and ``meta``."""

    windows: np.ndarray
    actions: np.ndarray
    masks: np.ndarray
    scale: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, windows=self.windows, actions=self.actions, masks=self.masks,
                                scale=self.scale, meta=np.array(json.dumps(self.meta)))
        return path

    @classmethod
    def load(cls, path: str | Path) -> DenseDataset:
        try:
            with np.load(path, allow_pickle=False) as d:
                return cls(d["windows"], d["actions"], d["masks"], d["scale"],
                           json.loads(str(d["meta"])))
        except (OSError, KeyError, ValueError) as exc:
            raise DatasetError(f"{path}: expected a dense demonstrations .npz, found an "
                               f"unreadable file ({exc})") from exc

    @classmethod
    def concatenate(cls, parts: list[DenseDataset]) -> DenseDataset:
        if not parts:
            raise DatasetError("expected at least one dataset to concatenate, found none")
        return cls(np.concatenate([p.windows for p in parts]),
                   np.concatenate([p.actions for p in parts]),
                   np.concatenate([p.masks for p in parts]), parts[0].scale,
                   {"parts": [p.meta for p in parts]})


def moves_of(neighbors: np.ndarray, cells: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """The action taking each agent from ``cells`` to ``nxt`` (0 where it stays)."""
    table = neighbors[cells]
    hit = table == nxt[:, None]
    hit[:, 0] = False
    return np.where(hit.any(axis=1), hit.argmax(axis=1), 0)
