"""Unshielded guide-path followers: lacam3's guide paths without PIBT (``pibt:guide=true:shield=none``).

The question this answers (docs/rl.md, "Unshielded guide-path followers"): how far do guide
paths (:class:`mapf_env.policies.guide.GuidePaths`, planned centrally for all agents at the
first step) carry a policy that has no collision shield? Each step every agent *intends* its
guide move when it stands on its guide path (else its distance-greedy move, PIBT's seeded
tie-breaking noise below the distance); then one rule adjusts the intended moves and the
env's step rule resolves whatever conflicts remain (claimants of one cell all wait, a blocked
chain waits).

Rules (pinned by ``tests/test_guide_follow.py``); *priority* is PIBT's (+1 per step off the
goal, reset on it, initial distance / cells), ties broken by agent index:

* ``none``: the intended moves as they are (the pure follower);
* ``vertex``: of agents that intend the same cell only the highest priority keeps its move, the
  others wait;
* ``local``: ``vertex``, plus a one-level yield: an agent that would swap cells with a
  higher-priority agent, or that waits (e.g. on its goal) on a cell a higher-priority agent
  intends, steps to its best free neighbour cell (no agent on it, no agent intends it), else
  waits. Agents decide in priority order, each seeing the higher ones' *final* moves:
  sequential, so a one-level shield, not a decentralized rule;
* ``yield`` (default): the rules of ``local`` decided by every agent at once from the others'
  *intended* moves and priorities only, all within distance 2 of it (what a radius-2 window
  shows if the neighbours' intended moves and priorities are observable: decentralized). Of a
  head-on pair the lower one steps aside, or, boxed in, the higher one does.

``jitter = P`` (default 0): an agent whose guide move is released (``release_after``) and whose
move is a wait takes a uniformly random neighbour cell without an agent, with probability P
(a random escape from the multi-agent jams that a one-level rule cannot untie).

Information: every agent needs its own guide path (central planning at reset) and, for
``vertex``/``local``/``yield``, the intended moves and priorities of the agents within distance
2. None of the joint moves is checked for conflicts by the policy: the env's step rule stops
the conflicting ones, so episodes can deadlock (measured in docs/rl.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mapf_env.errors import MapfEnvError
from mapf_env.policies.guide import GuidePIBTPolicy

__all__ = ["FOLLOW_RULES", "GuideFollowerPolicy", "jitter_moves", "local_rule", "yield_rule"]

#: The rules of the module docstring.
FOLLOW_RULES = ("none", "vertex", "local", "yield")


class GuideFollowerPolicy(GuidePIBTPolicy):
    """Guide moves (else greedy moves) adjusted by ``rule``, no shield (module docstring).

    Args:
        rule: one of :data:`FOLLOW_RULES`.
        release_after: the guide release (:class:`~mapf_env.policies.guide.GuidePaths`).
        jitter: the random escape's probability.
        margin: guide paths at most this much longer than shortest.
        seed: tie-breaking, guide-order and jitter seed; None takes the episode's.
        off_path: a policy with ``action_scores`` and ``choose`` (e.g. the unshielded
            :class:`~mapf_env.policies.learned.LearnedPolicy`) that picks the moves of agents
            without a guide move instead of the greedy move (benchmarks/guide_follow.py).
    """

    def __init__(self, *, rule: str = "yield", release_after: int = 16, jitter: float = 0.0,
                 margin: int = 10, seed: int | None = None, name: str | None = None,
                 off_path: Any = None) -> None:
        if rule not in FOLLOW_RULES:
            raise MapfEnvError(f"expected a follower rule among {list(FOLLOW_RULES)}, "
                               f"found {rule!r}")
        if not 0.0 <= float(jitter) <= 1.0:
            raise MapfEnvError(f"expected a jitter probability in [0, 1], found {jitter!r}")
        super().__init__(seed=seed, margin=margin, release_after=release_after,
                         name=name or f"pibt:guide=true:shield=none:rule={rule}")
        self.rule = rule
        self.jitter = float(jitter)
        self.off_path = off_path

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        if self.off_path is not None:
            self.off_path.reset(env, seed)

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        instance, agents, rows = self._live(env)
        cells = np.asarray(instance.starts, dtype=np.int64)
        prefs, _, _ = self._rank(rows, cells, instance.goals)
        priorities = self._step_priorities(rows, cells == instance.goals)
        neighbors = self._grid.neighbors
        assert self.guide is not None
        act = prefs.argmax(axis=1).astype(np.int64)
        if self.off_path is not None:
            off = self.guide.moves(neighbors, rows, cells) < 0
            if off.any():
                scores = self.off_path.action_scores(env, dict.fromkeys(agents))
                act[off] = self.off_path.choose(scores[off])
        # two tied agents head-on would each wait for the other forever
        ranked = priorities + 1e-6 * rows / max(1, len(self._agents))
        if self.rule in ("vertex", "local"):
            act = local_rule(neighbors, cells, prefs, act, ranked,
                             yield_moves=self.rule == "local")
        elif self.rule == "yield":
            act = yield_rule(neighbors, cells, prefs, act, ranked)
        if self.jitter > 0:
            act = jitter_moves(neighbors, cells, act, self.guide.released[rows], self.jitter,
                               self._rng)
        values = act.tolist()
        row = {agent: i for i, agent in enumerate(agents)}
        return {agent: values[row[agent]] if agent in row else 0 for agent in observations}


def _aside(neighbors: np.ndarray, cell: int, prefs: np.ndarray, here: np.ndarray,
           wanted: np.ndarray) -> int:
    """The best-preferred move into a neighbour cell with no agent (``here < 0``) that nobody
    wants; 0 (wait) when there is none."""
    best, move = -np.inf, 0
    for a in range(1, neighbors.shape[1]):
        d = neighbors[cell, a]
        if d >= 0 and here[d] < 0 and not wanted[d] and prefs[a] > best:
            best, move = prefs[a], a
    return move


def local_rule(neighbors: np.ndarray, cells: np.ndarray, prefs: np.ndarray, act: np.ndarray,
               priorities: np.ndarray, *, yield_moves: bool) -> np.ndarray:
    """``vertex`` (``yield_moves`` False) or ``local`` (True): agents in priority order, each
    seeing the final moves of the higher ones (module docstring). Returns the new actions."""
    act = act.copy()
    target = neighbors[cells, act].astype(np.int64)
    here = np.full(neighbors.shape[0], -1, dtype=np.int64)
    here[cells] = np.arange(cells.shape[0])
    claimed = np.full(neighbors.shape[0], -1, dtype=np.int64)   # who keeps a move into it
    for i in np.argsort(-priorities, kind="stable"):
        if act[i] != 0 and claimed[target[i]] >= 0:   # a higher priority has that cell
            act[i], target[i] = 0, cells[i]
        if yield_moves:
            c = cells[i]
            j = here[target[i]] if act[i] != 0 else -1
            swapped = j >= 0 and target[j] == c and priorities[j] > priorities[i]
            pushed = act[i] == 0 and claimed[c] >= 0
            if swapped or pushed:
                wanted = np.zeros(neighbors.shape[0], dtype=bool)
                others = np.flatnonzero((act != 0) & (np.arange(act.shape[0]) != i))
                wanted[target[others]] = True
                act[i] = _aside(neighbors, c, prefs[i], here, wanted)
                target[i] = neighbors[c, act[i]]
        if act[i] != 0:
            claimed[target[i]] = i
    return act


def yield_rule(neighbors: np.ndarray, cells: np.ndarray, prefs: np.ndarray, act: np.ndarray,
               priorities: np.ndarray) -> np.ndarray:
    """``yield``: every agent decides at once from the intended moves ``act`` and the
    priorities (module docstring). Returns the new actions."""
    n = cells.shape[0]
    target = neighbors[cells, act].astype(np.int64)
    here = np.full(neighbors.shape[0], -1, dtype=np.int64)
    here[cells] = np.arange(n)
    movers = np.flatnonzero(act != 0)
    wanted = np.zeros(neighbors.shape[0], dtype=bool)
    wanted[target[movers]] = True
    top = np.full(neighbors.shape[0], -np.inf)   # the highest priority that wants each cell
    np.maximum.at(top, target[movers], priorities[movers])
    out = act.copy()
    out[(act != 0) & (top[target] > priorities)] = 0   # vertex: a higher priority wants it
    j = np.maximum(here[target], 0)
    swap = (act != 0) & (here[target] >= 0) & (target[j] == cells) & (priorities[j] > priorities)
    pushed = (act == 0) & (top[cells] > priorities)
    for i in np.flatnonzero(swap | pushed):
        out[i] = _aside(neighbors, int(cells[i]), prefs[i], here, wanted)
        if swap[i] and out[i] == 0:   # boxed in: the higher one of the pair steps aside
            out[j[i]] = _aside(neighbors, int(cells[j[i]]), prefs[j[i]], here, wanted)
    return out


def jitter_moves(neighbors: np.ndarray, cells: np.ndarray, act: np.ndarray,
                 released: np.ndarray, p: float, rng: np.random.Generator) -> np.ndarray:
    """Released agents that wait take a random neighbour cell without an agent, with
    probability ``p`` (module docstring)."""
    out = act.copy()
    here = np.zeros(neighbors.shape[0], dtype=bool)
    here[cells] = True
    for i in np.flatnonzero(released & (act == 0) & (rng.random(act.shape[0]) < p)):
        free = [a for a in range(1, neighbors.shape[1])
                if neighbors[cells[i], a] >= 0 and not here[neighbors[cells[i], a]]]
        if free:
            out[i] = free[int(rng.integers(len(free)))]
    return out
