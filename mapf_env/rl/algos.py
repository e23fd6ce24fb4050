"""The training algorithms ``mapf-env train --algo`` offers (a torch-free module, so that building
the CLI parser does not import torch)."""

from __future__ import annotations

#: ``ppo``, ``maskable-ppo`` (sb3-contrib), ``bc`` (behaviour cloning of PBS), ``bc+ppo``.
ALGOS: tuple[str, ...] = ("ppo", "maskable-ppo", "bc", "bc+ppo")

__all__ = ["ALGOS"]
