"""Shared vocabulary: the action set and its move table.

Actions follow POGEMA's order: ``0`` wait, ``1`` up (row - 1), ``2`` down (row + 1),
``3`` left (col - 1), ``4`` right (col + 1). Column ``a`` of :attr:`GridMap.neighbors` is the
cell reached by action ``a``.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any, Protocol

import numpy as np


class Action(IntEnum):
    WAIT = 0
    UP = 1
    DOWN = 2
    LEFT = 3
    RIGHT = 4


NUM_ACTIONS = 5

#: (d_row, d_col) per action, indexed by :class:`Action`.
MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int32)
MOVES.setflags(write=False)

#: Sentinel distance for cells that cannot reach (or be reached from) a goal.
UNREACHABLE = np.int32(2**30)

#: Sentinel for "no cell" in flat-id arrays.
NO_CELL = np.int32(-1)


class EnvLike(Protocol):
    """What policies, the evaluator and the trajectory log use of an env: PettingZoo's parallel
    API, and ``unwrapped``, the :class:`~mapf_env.envs.MAPFParallelEnv` underneath any wrappers
    (its ``instance()`` is the current state as an :class:`~mapf_env.core.Instance`; typed
    ``Any`` because PettingZoo types ``unwrapped`` as a plain ``ParallelEnv``)."""

    @property
    def agents(self) -> list[str]: ...

    @property
    def unwrapped(self) -> Any: ...

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None,
              ) -> tuple[dict[str, Any], dict[str, Any]]: ...

    def step(self, actions: dict[str, int]) -> tuple[dict[str, Any], dict[str, float],
                                                     dict[str, bool], dict[str, bool],
                                                     dict[str, Any]]: ...

    def close(self) -> None: ...
