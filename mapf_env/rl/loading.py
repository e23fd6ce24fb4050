"""The ``.zip`` model loader that ``mapf_env.rl`` registers with :mod:`mapf_env.policies.loaders`.

This module imports neither torch nor stable-baselines3, so the entry point
(``mapf_env.model_loaders``: ``zip``) and the CLI can name it in any install; the rl extra is
needed only when a model is loaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mapf_env.errors import MapfEnvError
from mapf_env.policies.loaders import register_model_loader

__all__ = ["load_sb3_policy", "register"]


def load_sb3_policy(path: str | Path) -> Any:
    """``mapf_env.rl.SB3Policy.load(path)``, or a clear error where the rl extra is missing."""
    path = Path(path)
    try:
        from mapf_env.rl.policy import SB3Policy
    except ImportError as exc:
        raise MapfEnvError(
            f"--policy {path.name}: a saved model requires the rl extra "
            f"(pip install 'mapf_env[rl]') ({exc})") from exc
    return SB3Policy.load(path)


def register() -> None:
    """Register :func:`load_sb3_policy` for ``.zip`` files (idempotent)."""
    register_model_loader(".zip", load_sb3_policy)
