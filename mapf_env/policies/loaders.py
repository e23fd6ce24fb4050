"""A registry of model loaders: how a saved learned policy (a file) becomes a policy object.

The policies layer does not know any learning library. A package that can load models registers
a loader for a file suffix, either at import (``mapf_env.rl`` registers ``.zip`` for
stable-baselines3 models) or, without being imported, as an entry point of the group
``mapf_env.model_loaders`` (name: the suffix without its dot, value: ``module:function``), which
is read the first time a suffix has no loader. ``mapf_env`` declares its own ``.zip`` loader
there, so ``make_policy("model.zip")`` works in any install with the ``rl`` extra.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

from mapf_env.errors import MapfEnvError

__all__ = ["ENTRY_POINT_GROUP", "ModelLoader", "load_model_policy", "model_loaders",
           "register_model_loader"]

#: Entry-point group read for loaders of suffixes nobody registered in this process.
ENTRY_POINT_GROUP = "mapf_env.model_loaders"

#: A loader takes the model file's path and returns a policy.
ModelLoader = Callable[[Path], Any]

_LOADERS: dict[str, ModelLoader] = {}
_LOCK = threading.Lock()
_SCANNED = False


def _suffix(suffix: str) -> str:
    suffix = str(suffix).lower()
    return suffix if suffix.startswith(".") else "." + suffix


def register_model_loader(suffix: str, loader: ModelLoader, *, replace: bool = True) -> None:
    """Load files ending in ``suffix`` (``".zip"``) with ``loader(path) -> policy``.

    ``replace=False`` keeps a loader already registered for the suffix."""
    with _LOCK:
        key = _suffix(suffix)
        if replace or key not in _LOADERS:
            _LOADERS[key] = loader


def _scan_entry_points() -> None:
    global _SCANNED
    if _SCANNED:
        return
    _SCANNED = True
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        register_model_loader(entry.name, _deferred(entry), replace=False)


def _deferred(entry: metadata.EntryPoint) -> ModelLoader:
    def load(path: Path) -> Any:
        return entry.load()(path)
    return load


def model_loaders() -> dict[str, ModelLoader]:
    """The registered loaders by suffix (entry points included; a copy)."""
    _scan_entry_points()
    with _LOCK:
        return dict(_LOADERS)


def load_model_policy(path: str | Path) -> Any:
    """The learned policy saved at ``path``, by the loader registered for its suffix.

    Raises:
        MapfEnvError: no such file, or no loader for its suffix.
    """
    path = Path(path)
    if not path.is_file():
        raise MapfEnvError(f"expected a saved model file at {path}, found no such file")
    loaders = model_loaders()
    loader = loaders.get(path.suffix.lower())
    if loader is None:
        raise MapfEnvError(
            f"expected a model file type with a registered loader ({sorted(loaders) or 'none'}), "
            f"found {path.name}; .zip models need the rl extra (pip install 'mapf_env[rl]')")
    return loader(path)
