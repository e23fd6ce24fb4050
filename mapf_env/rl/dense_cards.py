"""Model cards of trained dense models: shipping a model into the package, and the entry a
continued model (``--init``) keeps about its parent."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def parent_entry(path: str | Path) -> dict[str, Any]:
    """What the card of a continued model says about the model it continued from."""
    import hashlib

    from mapf_env.policies.learned import card_path

    path = Path(path)
    entry: dict[str, Any] = {"file": str(path),
                             "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    if card_path(path).is_file():
        card = json.loads(card_path(path).read_text())
        entry.update({k: card.get(k) for k in ("command", "seed", "commit", "wall_time_s")})
        entry["samples"] = card.get("data", {}).get("samples")
    return entry


def ship(model: str | Path, results: dict[str, Any] | None = None,
         dest: str | Path | None = None) -> Path:
    """Copy a trained model and its card to the bundled location, adding the file's sha256 and
    ``results``. Default ``dest``: the bundled file of the model's kind (the card's ``kind``):
    ``guide-imitation`` -> the shipped model (:func:`~mapf_env.policies.learned.bundled_model_path`,
    what ``learned`` runs), else the dense model
    (:func:`~mapf_env.policies.learned.bundled_dense_path`)."""
    import hashlib
    import shutil

    from mapf_env.policies.learned import bundled_dense_path, bundled_model_path, card_path

    src = Path(model)
    card = json.loads(card_path(src).read_text())
    if dest is None:
        dest = bundled_model_path() if card.get("kind") == "guide-imitation" \
            else bundled_dense_path()
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    card["model"]["file"] = dest.name
    card["model"]["sha256"] = hashlib.sha256(dest.read_bytes()).hexdigest()
    if results is not None:
        card["results"] = results
    card_path(dest).write_text(json.dumps(card, indent=2) + "\n")
    return dest
