"""The templates of the PettingZoo env's ``infos`` entries (:class:`InfoTables`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mapf_env.types import NUM_ACTIONS


class InfoTables:
    """What an ``infos`` entry can hold, built once per env.

    An entry is a function of the agent's cell only through its action mask, and a cell's mask
    is one of ``2**5`` patterns (bit ``a`` set where action ``a`` stays on a free cell), so
    there are ``2**5 * 16`` possible entries: one template each, indexed by the key of
    :func:`mapf_env.envs.kernels.info_keys_kernel` (``16 * pattern + 8 * visited + 4 *
    at_goal + 2 * collided + invalid``, ``visited`` the checkpoints visited, 0 or 1 with one
    checkpoint per agent; with several, ``goal_index`` and ``checkpoints_visited`` are set per
    agent).
    Every step hands out copies of the templates: a copy is about 3x cheaper than building a
    dict, and 256 templates (with 32 shared, read-only masks) stay in cache where one per cell
    would not.
    """

    __slots__ = ("cell_pattern", "masks", "templates")

    def __init__(self, static_masks: np.ndarray, with_mask: bool = True) -> None:
        bits = np.int64(1) << np.arange(NUM_ACTIONS, dtype=np.int64)
        self.cell_pattern = (static_masks.astype(np.int64) * bits).sum(axis=1)
        table = ((np.arange(1 << NUM_ACTIONS)[:, None] & bits) > 0).astype(np.int8)
        table.setflags(write=False)
        self.masks: list[np.ndarray] = list(table)
        self.templates: list[dict[str, Any]] = [
            {"at_goal": bool(flags & 4), "collisions": (flags >> 1) & 1,
             "invalid_action": bool(flags & 1), "action_mask": self.masks[pattern],
             "goal_index": 0, "checkpoints_visited": (flags >> 3) & 1}
            for pattern in range(1 << NUM_ACTIONS) for flags in range(16)]
        if not with_mask:   # info_action_mask=False
            for template in self.templates:
                del template["action_mask"]
