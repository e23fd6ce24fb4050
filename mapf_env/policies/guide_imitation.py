"""A model that imitates the guided PIBT shield, run without a shield (an experiment, issue 11).

The teacher is ``pibt:guide=true:guide_release=16`` (:class:`~mapf_env.policies.guide.GuidePIBTPolicy`):
conflict-free joint moves, guide paths followed first. The student is one small MLP per agent
(:class:`~mapf_env.policies.learned.MLPScorer`) that reads

* the dense window (:mod:`mapf_env.envs.dense`, the shipped model's eight channels), and
* three policy-side guide channels (:data:`~mapf_env.policies.learned.GUIDE_CHANNELS`), built
  here from the policy's own :class:`~mapf_env.policies.guide.GuidePaths` (planned centrally at
  the first step, as in the shield; the env is unchanged):

  * ``guide_self``: 1 on the window cell of the agent's own guide move (none when it is off
    its path, at its end, or released);
  * ``guide_next``: per window cell, how many *other* agents have their guide move into it
    (the neighbours' intentions);
  * ``priority_above``: 1 where an agent with a higher PIBT priority than this one stands
    (priorities as PIBT's: +1 per step off the goal, reset on it).

:class:`GuideImitationPolicy` decides each agent's move from its scores alone (argmax by
default, or a sample); nothing checks the joint move: the env's step rule stops conflicting
moves. With ``rule="yield"`` the follower's decentralized yield rule
(:func:`~mapf_env.policies.guide_follow.yield_rule`) adjusts the model's moves instead.
Sampling (``deterministic=False``, temperature 1; the policy's own seeded generator, one
independent draw per agent) is what the yield rule needs: with argmax moves the same state
gives the same moves, and the two-way jams and 2 x 2 rotations it leaves then repeat until the
episode ends. Measured in docs/rl.md ("A model that imitates the guided shield", session 6:
POGEMA shared file, 128 agents, 0.992 sampled against 0.91 argmax).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from mapf_env.envs.dense import DENSE_CHANNELS, DenseObserver
from mapf_env.errors import MapfEnvError
from mapf_env.policies.guide import GuidePIBTPolicy
from mapf_env.policies.learned import GUIDE_CHANNELS, MLPScorer

__all__ = ["GuideImitationPolicy", "guide_windows", "observe_features"]


def guide_windows(grid: Any, radius: int, cells: np.ndarray, guide_next: np.ndarray,
                  priorities: np.ndarray) -> np.ndarray:
    """``(B, 3, S, S)`` float32: the :data:`GUIDE_CHANNELS` of every agent (module docstring).

    ``cells``: each agent's cell; ``guide_next``: its guide move's target cell, -1 where it has
    none; ``priorities``: its priority this step.
    """
    h, w, r = grid.height, grid.width, int(radius)
    s = 2 * r + 1
    n = cells.shape[0]
    rr, cc = np.divmod(np.asarray(cells, dtype=np.int64), w)
    dy = np.arange(-r, r + 1)
    wy = rr[:, None] + dy[None, :] + r          # rows in the padded map, (B, S)
    wx = cc[:, None] + dy[None, :] + r
    has = guide_next >= 0
    counts = np.zeros((h + 2 * r) * (w + 2 * r), dtype=np.float32)
    ny, nx = np.divmod(guide_next[has], w)
    np.add.at(counts, (ny + r) * (w + 2 * r) + nx + r, 1.0)
    counts = counts.reshape(h + 2 * r, w + 2 * r)
    prio = np.full((h + 2 * r, w + 2 * r), -np.inf, dtype=np.float64)
    prio[rr + r, cc + r] = priorities
    out = np.zeros((n, 3, s, s), dtype=np.float32)
    out[:, 1] = counts[wy[:, :, None], wx[:, None, :]]
    out[:, 2] = prio[wy[:, :, None], wx[:, None, :]] > np.asarray(priorities)[:, None, None]
    own = np.flatnonzero(has)
    oy, ox = np.divmod(guide_next[own], w)
    ky, kx = oy - rr[own] + r, ox - cc[own] + r
    out[own, 0, ky, kx] = 1.0
    out[own, 1, ky, kx] -= 1.0                  # the agent's own intention is not a neighbour's
    return out


def observe_features(observer: DenseObserver, env: Any, agents: list[str], guide: Any,
                     rows: np.ndarray, cells: np.ndarray, priorities: np.ndarray) -> np.ndarray:
    """``(B, C, S, S)`` float32: ``observer``'s dense windows of ``agents`` then the guide
    channels from ``guide`` (:class:`~mapf_env.policies.guide.GuidePaths`; ``rows`` its rows of
    ``agents``, ``cells`` their cells, ``priorities`` this step's). The teacher's recording
    (:mod:`mapf_env.rl.guide_imitation`) and the student call this same function."""
    base = env.unwrapped
    dense_rows = np.fromiter((base.agent_index(a) for a in agents), dtype=np.int64,
                             count=len(agents))
    dense = observer.observe(base.positions, base.goals, base.present, rows=dense_rows,
                             step=base.num_steps)
    neighbors = base.grid.neighbors
    moves = guide.moves(neighbors, rows, cells)
    nxt = np.where(moves >= 0, neighbors[cells, np.maximum(moves, 0)], -1)
    extra = guide_windows(base.grid, observer.radius, cells, nxt, priorities)
    return np.concatenate([dense, extra], axis=1)


class GuideImitationPolicy(GuidePIBTPolicy):
    """The student of the module docstring, unshielded.

    Args:
        scorer: an :class:`MLPScorer` whose channels are dense channels followed by
            :data:`GUIDE_CHANNELS`; None: the teacher itself (PIBT's moves, features recorded).
        label: also compute the teacher's moves in the visited states (DAgger).
        radius: the window radius without a scorer.
        deterministic: argmax (default) instead of a sample of ``softmax(scores / temperature)``.
        rule: ``"none"`` (the model's moves as they are) or ``"yield"``.
        sample_after: with ``deterministic=False``, 0 (default): every agent samples every
            step; K > 0: only agents that have gone K steps without a new minimum distance to
            their goal sample, the others take the argmax (an experiment, docs/rl.md).
        release_after, margin: the guide paths' release and margin (the teacher's: 16, 10).
        seed: guide-order and sampling seed; None takes the episode's.
    """

    def __init__(self, scorer: MLPScorer | None, *, deterministic: bool = True,
                 temperature: float = 1.0, rule: str = "none", release_after: int = 16,
                 margin: int = 10, seed: int | None = None, name: str | None = None,
                 label: bool = False, radius: int = 4, sample_after: int = 0) -> None:
        k = len(GUIDE_CHANNELS)
        channels = (*DENSE_CHANNELS, *GUIDE_CHANNELS) if scorer is None else scorer.channels
        if channels[-k:] != GUIDE_CHANNELS or any(c not in DENSE_CHANNELS for c in channels[:-k]):
            raise MapfEnvError(f"expected a model with dense channels then {list(GUIDE_CHANNELS)}, "
                               f"found {list(channels)}")
        if rule not in ("none", "yield"):
            raise MapfEnvError(f"expected rule none or yield, found {rule!r}")
        super().__init__(seed=seed, margin=margin, release_after=release_after,
                         name=name or f"learned:shield=none:imitate=guide:rule={rule}")
        self.scorer = scorer
        self.channels = tuple(channels)
        self.radius = int(radius if scorer is None else scorer.radius)
        self.label = bool(label or scorer is None)
        self.last_labels: np.ndarray | None = None
        self.last_features: np.ndarray | None = None
        self.deterministic = bool(deterministic)
        self.temperature = float(temperature)
        self.rule = rule
        self.sample_after = int(sample_after)
        self._best = np.zeros(0, dtype=np.int64)      # per row: least distance so far
        self._stuck = np.zeros(0, dtype=np.int64)     # per row: steps since it fell
        self._observer: DenseObserver | None = None
        #: seconds of the last :meth:`act`: ``features_s`` (windows and guide channels),
        #: ``scores_s`` (the network), ``rule_s`` (argmax or sample, then the rule)
        self.last_timing: dict[str, float] = {}

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        self._best = np.zeros(0, dtype=np.int64)
        self._observer = DenseObserver(env.unwrapped.grid, self.radius,
                                       self.channels[:-len(GUIDE_CHANNELS)])

    def features(self, env: Any, agents: list[str], rows: np.ndarray, cells: np.ndarray,
                 priorities: np.ndarray) -> np.ndarray:
        """``(B, C, S, S)``: dense windows then guide channels of ``agents`` (this step's
        guide state: call after :meth:`_rank` and :meth:`_step_priorities`)."""
        base = env.unwrapped
        if self._observer is None or self._observer.grid is not base.grid:
            self._observer = DenseObserver(base.grid, self.radius,
                                           self.channels[:-len(GUIDE_CHANNELS)])
        assert self.guide is not None
        return observe_features(self._observer, env, agents, self.guide, rows, cells, priorities)

    def _count_stuck(self, rows: np.ndarray, togo: np.ndarray) -> None:
        """Steps since each agent last reached a new minimum distance (0 on its goal)."""
        if self.sample_after <= 0:
            return
        if self._best.shape[0] != len(self._agents):   # first step of an episode
            self._best = np.full(len(self._agents), np.iinfo(np.int64).max, dtype=np.int64)
            self._stuck = np.zeros(len(self._agents), dtype=np.int64)
        togo = np.asarray(togo, dtype=np.int64)
        better = (togo < self._best[rows]) | (togo == 0)
        self._best[rows] = np.minimum(self._best[rows], togo)
        self._stuck[rows] = np.where(better, 0, self._stuck[rows] + 1)

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        """The model's moves (module docstring). With ``label=True`` the teacher's moves in
        the same state are computed too (:attr:`last_labels`, :attr:`last_features`: DAgger's
        labels); they never change the returned moves."""
        if self.label:
            teacher = GuidePIBTPolicy.act(self, env, observations)   # _rank, priorities, PIBT
            instance, agents, rows = self._live(env)
            cells = np.asarray(instance.starts, dtype=np.int64)
            priorities = self._priorities[rows]
            self.last_labels = np.array([teacher[a] for a in agents], dtype=np.int64)
        else:
            instance, agents, rows = self._live(env)
            cells = np.asarray(instance.starts, dtype=np.int64)
            _, dist, drows = self._rank(rows, cells, instance.goals)
            self._count_stuck(rows, dist.lookup(drows, cells))
            priorities = self._step_priorities(rows, cells == instance.goals)
        if not agents:
            return dict.fromkeys(observations, 0)
        t0 = time.perf_counter()
        x = self.features(env, agents, rows, cells, priorities)
        t1 = time.perf_counter()
        self.last_features, self.last_cells, self.last_goals = x, cells, instance.goals
        if self.scorer is None:
            return teacher
        scores = self.scorer.scores(x).astype(np.float64)
        t2 = time.perf_counter()
        neighbors = self._grid.neighbors
        blocked = neighbors[cells] < 0
        blocked[:, 0] = False
        scores[blocked] = -np.inf
        if self.deterministic:
            act = scores.argmax(axis=1).astype(np.int64)
        else:
            z = scores / self.temperature
            p = np.exp(z - z.max(axis=1, keepdims=True))
            p /= p.sum(axis=1, keepdims=True)
            u = self._rng.random((p.shape[0], 1))
            act = np.minimum((p.cumsum(axis=1) < u).sum(axis=1), 4).astype(np.int64)
            keep = blocked[np.arange(act.shape[0]), act]   # a rounding tail past the last move
            if self.sample_after > 0:
                keep |= self._stuck[rows] < self.sample_after
            act[keep] = scores[keep].argmax(axis=1)
        if self.rule == "yield":
            from mapf_env.policies.guide_follow import yield_rule

            ranked = priorities + 1e-6 * rows / max(1, len(self._agents))
            act = yield_rule(neighbors, cells, scores, act, ranked)
        self.last_timing = {"features_s": t1 - t0, "scores_s": t2 - t1,
                            "rule_s": time.perf_counter() - t2}
        values = act.tolist()
        row = {agent: i for i, agent in enumerate(agents)}
        return {agent: values[row[agent]] if agent in row else 0 for agent in observations}
