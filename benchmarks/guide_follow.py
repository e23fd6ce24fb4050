"""Unshielded guide-path followers on VALIDATION instances: does SUO guidance alone (no PIBT
shield) solve POGEMA's one-shot warehouse at density?

Each agent has a guide path (lacam3's scatter, :class:`mapf_env.policies.guide.GuidePaths`,
planned centrally at the first step, as ``pibt:guide=true``). Every step, each agent *intends*
its guide move when it stands on its path (else its distance-greedy move, PIBT's seeded
tie-breaking noise below the distance). Then one of these rules, and the env's step rule
resolves whatever conflicts remain (claimants wait, a blocked chain waits):

* ``none``: the intended moves as they are (the pure follower);
* ``vertex``: of agents that intend the same cell only the one with the highest priority keeps
  its move, the others wait (the env would stop them all). Priority: PIBT's (+1 per step off
  the goal, reset on it, initial distance / cells), ties broken by agent index;
* ``local``: ``vertex``, plus a one-level yield: an agent that would swap cells with a
  higher-priority agent, or that waits (e.g. on its goal) on a cell a higher-priority agent
  intends, steps to its best free neighbour cell (no agent on it, no other agent intends it),
  else waits. The rules run in priority order, each agent seeing the higher-priority agents'
  *final* moves (sequential: a one-level shield, not a decentralized rule);
* ``yield``: the same rules decided by every agent at once from the others' *intended* moves
  and priorities only (all within distance 2: what a radius-2 window shows if the neighbours'
  intended moves and priorities are observable; decentralized, no sequential resolution); of a
  head-on pair the lower one steps aside, or, boxed in, the higher one does.

Spec ``follow:rule=none|vertex|local|yield`` with options ``release=R`` (the guide release after
R steps without progress; default 16, the shipped shield's; 0 never), ``jitter=P`` (an agent
whose guide is released and whose move is a wait takes a random free neighbour cell with
probability P; default 0), ``off=model`` (an agent without a guide move takes the bundled
model's sampled move, as ``learned:shield=none``, instead of its greedy move) and ``temp=T``
(that sampling's temperature). Any other spec goes to ``make_policy``. Instances as
``benchmarks/learned_guide.py`` (POGEMA 1.4.0 draws with seeds 1000 + k, experiment marking, 128
steps). CSR: share of episodes solved; ISR: mean share of agents on their goals at the end.

    python benchmarks/guide_follow.py pogema --agents 32,64,128 --seeds 0-31 \\
        --policies follow:rule=none,follow:rule=vertex,follow:rule=local,learned:shield=none
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learned_guide import _ints, episodes  # noqa: E402

from mapf_env.evaluation import run_episode  # noqa: E402
from mapf_env.planners.pibt import update_priorities  # noqa: E402
from mapf_env.policies import make_policy  # noqa: E402
from mapf_env.policies.base import instance_agents  # noqa: E402
from mapf_env.policies.guide import GuidePIBTPolicy  # noqa: E402

RULES = ("none", "vertex", "local", "yield")


class GuideFollower(GuidePIBTPolicy):
    """The guide move (else the greedy move) of every agent, then ``rule`` (module docstring),
    no shield."""

    def __init__(self, *, rule: str = "none", release_after: int = 16,
                 seed: int | None = None, model: Any = None, jitter: float = 0.0) -> None:
        super().__init__(seed=seed, release_after=release_after,
                         name=f"follow:rule={rule}:release={release_after}")
        if rule not in RULES:
            raise ValueError(f"expected rule among {RULES}, found {rule!r}")
        self.rule = rule
        self.model = model   # a LearnedPolicy for the agents off their guide paths, or None
        self.jitter = float(jitter)

    def reset(self, env: Any, seed: int | None = None) -> None:
        super().reset(env, seed)
        if self.model is not None:
            self.model.reset(env, seed)

    def act(self, env: Any, observations: dict[str, Any]) -> dict[str, int]:
        instance = env.unwrapped.instance()
        if self._grid is None or instance.grid is not self._grid:
            self._setup(env, instance)
        agents = instance_agents(env, instance)
        rows = np.fromiter((self._index[a] for a in agents), dtype=np.int32, count=len(agents))
        cells = np.asarray(instance.starts, dtype=np.int64)
        prefs, _, _ = self._rank(rows, cells, instance.goals)
        priorities = self._priorities[rows]
        update_priorities(priorities, cells == instance.goals)
        self._priorities[rows] = priorities
        act = prefs.argmax(axis=1).astype(np.int64)
        if self.model is not None:
            assert self.guide is not None
            off = self.guide.moves(self._grid.neighbors, rows, cells) < 0
            if off.any():
                scores = self.model.action_scores(env, dict.fromkeys(agents))
                act[off] = self.model.choose(scores[off])
        # ties (equal distances at the start, equal time off the goal) broken by agent index:
        # two tied agents head-on would each wait for the other forever
        priorities = priorities + 1e-6 * rows / max(1, len(self._agents))
        if self.rule in ("vertex", "local"):
            act = _local_rule(self._grid.neighbors, cells, prefs, act, priorities,
                              yield_moves=self.rule == "local")
        elif self.rule == "yield":
            act = _yield_rule(self._grid.neighbors, cells, prefs, act, priorities)
        if self.jitter > 0:
            assert self.guide is not None
            act = _jitter(self._grid.neighbors, cells, act, self.guide.released[rows],
                          self.jitter, self._rng)
        values = act.tolist()
        row = {agent: i for i, agent in enumerate(agents)}
        return {agent: values[row[agent]] if agent in row else 0 for agent in observations}


def _local_rule(neighbors: np.ndarray, cells: np.ndarray, prefs: np.ndarray, act: np.ndarray,
                priorities: np.ndarray, *, yield_moves: bool) -> np.ndarray:
    """The ``vertex`` / ``local`` rules of the module docstring, in priority order."""
    act = act.copy()
    target = neighbors[cells, act].astype(np.int64)
    here = np.full(neighbors.shape[0], -1, dtype=np.int64)
    here[cells] = np.arange(cells.shape[0])
    claimed = np.full(neighbors.shape[0], -1, dtype=np.int64)   # who keeps a move into it
    for i in np.argsort(-priorities, kind="stable"):
        if act[i] != 0 and claimed[target[i]] >= 0:   # vertex: a higher priority has it
            act[i], target[i] = 0, cells[i]
        if yield_moves:
            c = cells[i]
            j = here[target[i]] if act[i] != 0 else -1
            swapped = j >= 0 and target[j] == c and priorities[j] > priorities[i]
            pushed = act[i] == 0 and claimed[c] >= 0
            if swapped or pushed:   # step aside to the best free neighbour cell, else wait
                act[i], target[i] = 0, c
                best = -np.inf
                for a in range(1, neighbors.shape[1]):
                    d = neighbors[c, a]
                    if d < 0 or here[d] >= 0 or claimed[d] >= 0 or not prefs[i, a] > best:
                        continue
                    if np.any((target == d) & (np.arange(target.shape[0]) != i)):
                        continue
                    best, act[i], target[i] = prefs[i, a], a, d
        if act[i] != 0:
            claimed[target[i]] = i
    return act


def _yield_rule(neighbors: np.ndarray, cells: np.ndarray, prefs: np.ndarray, act: np.ndarray,
                priorities: np.ndarray) -> np.ndarray:
    """The ``yield`` rule: every agent decides at once from the intended moves ``act``."""
    n = cells.shape[0]
    target = neighbors[cells, act].astype(np.int64)
    here = np.full(neighbors.shape[0], -1, dtype=np.int64)
    here[cells] = np.arange(n)
    intended = np.zeros(neighbors.shape[0], dtype=bool)
    intended[target[act != 0]] = True
    # the highest priority among the movers into each cell, and among those into my cell
    top = np.full(neighbors.shape[0], -np.inf)
    movers = np.flatnonzero(act != 0)
    np.maximum.at(top, target[movers], priorities[movers])
    out = act.copy()
    lose = (act != 0) & (top[target] > priorities)   # vertex: a higher priority wants it
    out[lose] = 0
    j = here[target]
    swap = (act != 0) & (j >= 0) & (target[np.maximum(j, 0)] == cells) \
        & (priorities[np.maximum(j, 0)] > priorities)
    pushed = (act == 0) & (top[cells] > priorities)

    def aside(i: int) -> int:   # the best free, unwanted neighbour cell's move, 0 if none
        free = [(prefs[i, a], a) for a in range(1, neighbors.shape[1])
                if (d := neighbors[cells[i], a]) >= 0 and here[d] < 0 and not intended[d]]
        return max(free)[1] if free else 0

    for i in np.flatnonzero(swap | pushed):
        out[i] = aside(i)
        if swap[i] and out[i] == 0:   # the lower one is boxed in: the higher one steps aside
            out[j[i]] = aside(int(j[i]))
    return out


def _jitter(neighbors: np.ndarray, cells: np.ndarray, act: np.ndarray, released: np.ndarray,
            p: float, rng: np.random.Generator) -> np.ndarray:
    """Released agents that wait take a random unoccupied neighbour cell with probability p."""
    out = act.copy()
    here = np.zeros(neighbors.shape[0], dtype=bool)
    here[cells] = True
    for i in np.flatnonzero(released & (act == 0) & (rng.random(act.shape[0]) < p)):
        free = [a for a in range(1, neighbors.shape[1])
                if (d := neighbors[cells[i], a]) >= 0 and not here[d]]
        if free:
            out[i] = free[int(rng.integers(len(free)))]
    return out


def build(spec: str, seed: int):
    if not spec.startswith("follow"):
        return make_policy(spec, seed=seed)
    opts = dict(part.split("=", 1) for part in spec.split(":")[1:])
    model = (make_policy(f"learned:shield=none:temperature={opts.get('temp', 1.0)}", seed=seed)
             if opts.get("off") == "model" else None)
    return GuideFollower(rule=opts.get("rule", "none"),
                         release_after=int(opts.get("release", 16)), seed=seed, model=model,
                         jitter=float(opts.get("jitter", 0.0)))


def run_one(make_env, spec: str, seed: int, inst) -> dict:
    env = make_env()
    pol = build(spec, seed)
    original = env.reset
    env.reset = lambda seed=None, options=None: original(seed=seed, options={"instance": inst})
    rec = run_episode(env, pol, seed=seed)
    on_goal = float(np.mean(env.unwrapped.at_goal))
    env.close()
    return {"success": bool(rec.success), "isr": float(on_goal), "soc": rec.sum_of_costs,
            "lb": rec.lower_bound_soc}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("suite", choices=("pogema",))
    p.add_argument("--agents", type=_ints, default=[32, 64, 128])
    p.add_argument("--seeds", type=_ints, default=list(range(32)))
    p.add_argument("--policies", default="follow:rule=none,follow:rule=vertex,"
                                         "follow:rule=local")
    args = p.parse_args(argv)
    specs = args.policies.split(",")
    rows: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for n in args.agents:
        for label, seed, make_env, inst in episodes(args.suite, n, args.seeds):
            for spec in specs:
                t0 = time.perf_counter()
                r = run_one(make_env, spec, seed, inst)
                rows[(spec, n)].append(r)
                print(f"{spec:36s} N={n:4d} {label:12s} success={int(r['success'])} "
                      f"isr={r['isr']:.3f} wall={time.perf_counter() - t0:.1f}s", flush=True)
    print(f"\n{args.suite} validation (draws 1000+k), seeds {args.seeds[0]}-{args.seeds[-1]}, "
          "unshielded\n")
    print("| policy | N | episodes | CSR | ISR | soc/lb (solved) |")
    print("|---|---:|---:|---:|---:|---:|")
    for n in args.agents:
        for spec in specs:
            rs = rows[(spec, n)]
            ok = [r["soc"] / r["lb"] for r in rs if r["success"]]
            print(f"| {spec} | {n} | {len(rs)} | {np.mean([r['success'] for r in rs]):.2f} | "
                  f"{np.mean([r['isr'] for r in rs]):.3f} | "
                  f"{np.mean(ok) if ok else float('nan'):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
