"""LaCAM* (Okumura, AAAI 2023 and IJCAI 2023; lacam3, AAMAS 2024): search over configurations
with PIBT as the successor generator.

High level: a depth-first search over configurations (all agents' cells at one time step). Each
high-level node keeps a *constraint tree* (the low level): a breadth-first queue of constraint
sets "agent ``order[0]`` goes to ``v0``, agent ``order[1]`` to ``v1``, ...", each agent's options
being its cell and its neighbours. Expanding a node pops its next constraint set and asks PIBT
(:func:`mapf_env.planners.pibt.pibt_step` with the constraints as preset moves, distance-greedy
preferences with seeded noise, lacam3's swap operation when ``swap=True``) for a successor
configuration that satisfies it. The first, empty constraint set gives PIBT's own choice, so the
search follows PIBT while PIBT makes progress and backtracks through the constraint trees when it
does not. With ``scatter=True`` (default) every agent first gets a guide path (SUO,
:mod:`mapf_env.planners.scatter`, at most half of the time limit), and PIBT prefers the guide
path's next cell wherever the agent stands on it; this is lacam3's main lever on solution cost
(first-solution SOC on warehouse-10-20-10-2-1 at N = 300: about 53,000 without, 32,500 with).

* **Complete.** A node is dropped only when its constraint tree is exhausted, i.e. when every
  successor configuration was generated. So the search ends with ``"infeasible"`` exactly when
  no configuration reachable from the start is the goal configuration: a proof (``stats.extra
  ["proof"]``); on all but tiny instances this takes longer than any time limit.
* **Cost.** The search optimises the *sum of loss* (SOL, lacam3's cost): a transition costs the
  number of agents that are not on their goal both before and after it; ``h`` is the sum of
  distances to the goals. SOL never exceeds the package's sum of costs (SOC: each agent's last
  arrival; DESIGN.md), and equals it unless an agent leaves its goal again. The returned paths'
  SOC is what ``stats.sum_of_costs`` reports (trailing waits stripped).
* **Anytime** (``anytime=True``): after the first solution the search goes on until the time
  limit: rewiring known configurations (Dijkstra over the explored graph) lowers ``g`` values,
  nodes with ``f >= `` the goal's ``g`` are pruned, and with a small probability a random open
  node, or the start, is expanded instead of the top (lacam3's random insertion). The better-SOC
  path of the first and the final solutions is returned; ``stats.extra`` holds the first
  solution's time and SOC. If the open list empties, the final solution has optimal SOL
  (``stats.extra["sol_optimal"]``), not necessarily optimal SOC.
* **Statuses.** ``"solved"``, ``"infeasible"`` (exhausted without a goal), ``"timeout"`` (time
  limit without a solution), ``"node_limit"`` (``max_nodes`` high-level nodes without one).
  A deadline is checked every iteration, so the call returns within one PIBT call of it.

Stats: ``hl_generated`` high-level nodes, ``hl_expanded`` iterations, ``ll_generated``
constraint nodes, ``ll_calls`` PIBT calls.

Data layout: configurations and priorities live in growable ``(nodes, N)`` arrays; the explored
set is a dict keyed by the configuration's bytes (exact; CPython hashes them in C). Hot parts
(PIBT, edge costs, heuristic) are numba kernels; the search loop stays in Python (a profile at
N = 450 on the warehouse spends most of the time inside PIBT and the preference kernel).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult
from mapf_env.planners.lacam_tree import SearchTree, child_priorities, edge_cost, heuristic
from mapf_env.planners.lns import LNSRefiner
from mapf_env.planners.pibt import PIBTScratch, greedy_preferences, pibt_step
from mapf_env.planners.scatter import Scatter

__all__ = ["LaCAM"]

RANDOM_INSERT_INIT = 0.001  # known successor: push the start instead (lacam3 CLI default)
RANDOM_PICK = 0.01          # after a solution: expand a random open node (lacam3 default)
LNS_SHARE = 4.0             # anytime: seconds of LNS per second of LaCAM* search
POLISH_MAX_AGENTS = 500     # first-solution mode: LNS polish only up to this many agents
POLISH_PATIENCE = 8         # ... and it stops after this many rejected steps in a row (at
                            # N = 100 the guide paths leave little to improve: 30 % less time)
WIDE_MAX_AGENTS = 1000      # guide paths: margin 30, weight 12 up to this many agents


class LaCAM:
    """LaCAM* with a PIBT (swap) configuration generator.

    Args:
        anytime: go on refining after the first solution until the time limit (default False:
            stop at the first solution, as an expert in the env loop wants).
        swap: lacam3's swap operation inside PIBT (default True).
        scatter: guide paths (SUO) that PIBT prefers (default True).
        scatter_margin: guide paths are at most this much longer than shortest (None: 30 up
            to :data:`WIDE_MAX_AGENTS` agents, which ``scatter_weight`` makes pay off, and
            lacam3's 10 above, where the wider searches would cost seconds).
        scatter_weight: each guide-path search minimises ``length + scatter_weight x
            collisions`` (None: 12 up to :data:`WIDE_MAX_AGENTS` agents, a detour of up to 12
            moves to avoid one predicted collision, and 0 above); 0 is lacam3's order, fewest
            collisions first and then length, which with a wide margin buys long detours
            against single collisions.
        scatter_best: keep the guide paths of the pass with the fewest collisions (then the
            shortest), and once a pass is collision-free go on while passes shorten the paths
            (default True; False: lacam3's, the last pass).
        scatter_gain: guide-path passes stop once a pass lowers the collision count by less
            than this fraction (0: lacam3's rule, while it falls at all).
        scatter_deep: guide-path search ties go deeper first (None: above 1,000 agents, where
            it saves about 40 % of the guide-path time; :mod:`mapf_env.planners.scatter`).
        scatter_share: the guide paths stop after this share of the remaining time (None:
            lacam3's half up to 1,000 agents, a third above, where the search itself needs
            seconds: about 3 s CPU at 4,000 agents).
        pibt_num: PIBT runs per successor, the best by ``edge cost + h`` kept (lacam3: 10, in
            threads; here sequential).
        refine: in anytime mode, interleave LNS (:mod:`mapf_env.planners.lns`) with the
            LaCAM* search (default True; lacam3's refiners).
        polish: first-solution mode only: up to this many LNS steps on the first solution
            before it is returned, fewer once 8 in a row were rejected (default 40; 0 returns
            the search's solution as found). The SOC never
            rises; ``stats.extra["first_sum_of_costs"]`` keeps the search's own SOC. Skipped
            above :data:`POLISH_MAX_AGENTS` agents (LNS's int32 distance tables and SIPP steps
            grow with N) and when the time limit is reached.
        max_nodes: high-level node budget (None: unlimited).
        preferences: ``f(grid, cells, goals) -> (N, 5)`` move scores (higher first, ``-inf``
            forbidden, all <= 0 so that guide paths still come first) that PIBT uses instead
            of distance with seeded noise, e.g. a learned model's (None: distance, default).

    Deterministic for a given ``seed`` (tie-breaking noise, constraint order, random
    insertion), up to where the time limit cuts the search.
    """

    name = "lacam"

    def __init__(self, *, anytime: bool = False, swap: bool = True, scatter: bool = True,
                 scatter_margin: int | None = None, scatter_weight: int | None = None,
                 scatter_best: bool = True,
                 scatter_gain: float = 0.05,
                 scatter_deep: bool | None = None, scatter_share: float | None = None,
                 pibt_num: int = 1, refine: bool = True,
                 polish: int = 40, max_nodes: int | None = None,
                 preferences: Callable[..., np.ndarray] | None = None) -> None:
        if max_nodes is not None and int(max_nodes) < 1:
            raise PlannerError(f"expected max_nodes >= 1 or None, found {max_nodes}")
        if int(pibt_num) < 1:
            raise PlannerError(f"expected pibt_num >= 1, found {pibt_num}")
        if scatter_margin is not None and int(scatter_margin) < 0:
            raise PlannerError(f"expected scatter_margin >= 0, found {scatter_margin}")
        if scatter_weight is not None and int(scatter_weight) < 0:
            raise PlannerError(f"expected scatter_weight >= 0, found {scatter_weight}")
        self.scatter_weight = None if scatter_weight is None else int(scatter_weight)
        self.scatter_best = bool(scatter_best)
        self.anytime = bool(anytime)
        self.swap = bool(swap)
        self.scatter = bool(scatter)
        self.scatter_margin = None if scatter_margin is None else int(scatter_margin)
        if not 0.0 <= float(scatter_gain) < 1.0:
            raise PlannerError(f"expected 0 <= scatter_gain < 1, found {scatter_gain}")
        self.scatter_gain = float(scatter_gain)
        self.scatter_deep = None if scatter_deep is None else bool(scatter_deep)
        if scatter_share is not None and not 0.0 < float(scatter_share) <= 1.0:
            raise PlannerError(f"expected 0 < scatter_share <= 1, found {scatter_share}")
        self.scatter_share = None if scatter_share is None else float(scatter_share)
        self.pibt_num = int(pibt_num)
        self.refine = bool(refine)
        if int(polish) < 0:
            raise PlannerError(f"expected polish >= 0 LNS steps, found {polish}")
        self.polish = int(polish)
        self.max_nodes = None if max_nodes is None else int(max_nodes)
        self.preferences = preferences

    def __repr__(self) -> str:
        return (f"LaCAM(anytime={self.anytime}, swap={self.swap}, scatter={self.scatter}, "
                f"scatter_margin={self.scatter_margin}, scatter_weight={self.scatter_weight}, "
                f"scatter_best={self.scatter_best}, scatter_gain={self.scatter_gain}, "
                f"scatter_deep={self.scatter_deep}, "
                f"scatter_share={self.scatter_share}, "
                f"pibt_num={self.pibt_num}, polish={self.polish}, max_nodes={self.max_nodes})")

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Search (module docstring for statuses and costs)."""
        if not time_limit > 0:
            raise PlannerError(f"expected time_limit > 0 seconds, found {time_limit}")
        deadline = Deadline(time_limit)
        stats = PlannerStats(algorithm="lacam")
        search = _Search(instance, self, np.random.default_rng(seed), deadline, stats)
        status, goal = search.run()
        stats.runtime_s = deadline.elapsed()
        stats.hl_generated = len(search.tree)
        if goal < 0:
            if status == "infeasible":
                stats.extra["proof"] = "every reachable configuration was explored"
            return PlanResult(status, [], stats)  # type: ignore[arg-type]
        if goal != search.first_goal or search.tree.g[goal] < search.first_sol:
            search.consider(search.paths(goal))  # the search improved the first goal path
        if not self.anytime and self.polish > 0 and search.n <= POLISH_MAX_AGENTS:
            search.polish(self.polish)
            stats.runtime_s = deadline.elapsed()
        paths = search.best_paths
        soc = search.best_soc
        if search.refiner is not None:
            stats.extra["lns_steps"] = search.refiner.steps
            stats.extra["lns_accepted"] = search.refiner.accepted
            stats.phase_s["lns"] = search.lns_time
        stats.sum_of_costs = soc
        stats.makespan = int(max((len(p) - 1 for p in paths), default=0))
        stats.extra["sum_of_loss"] = int(search.tree.g[goal])
        return PlanResult("solved", paths, stats)


def _soc(paths: list[np.ndarray]) -> int:
    return int(sum(len(p) - 1 for p in paths))


class _Search:
    """One LaCAM* run (kept off the planner object, which stays reusable and thread-safe)."""

    def __init__(self, instance: Instance, planner: LaCAM, rng: np.random.Generator,
                 deadline: Deadline, stats: PlannerStats) -> None:
        self.instance = instance
        self.planner = planner
        self.rng = rng
        self.deadline = deadline
        self.stats = stats
        self.n = instance.num_agents
        self.goals = instance.goals
        self.dist = instance.goal_distances().table  # compact rows (uint16 on these maps)
        self.neighbors = instance.grid.neighbors
        self.tree = SearchTree(self.n)
        self.explored: dict[bytes, int] = {}
        self.open: list[int] = []  # the end of the list is the front of lacam3's deque
        self.goal = -1
        self.first_paths: list[np.ndarray] | None = None
        self.best_paths: list[np.ndarray] = []
        self.best_soc = -1
        self.refiner: LNSRefiner | None = None
        self.lns_time = 0.0
        self.first_time = 0.0
        self.goal_g_seen = 0
        self.first_goal = -1
        self.first_sol = 0
        self.scratch = PIBTScratch(self.neighbors.shape[0], self.n)
        self.prefs = np.empty((self.n, 5), dtype=np.float64)
        self.preset = np.empty(self.n, dtype=np.int32)
        self.child_prios = np.empty(self.n, dtype=np.float64)
        stats.lower_bound = int(instance.shortest_path_lengths().sum())
        self.scatter: Scatter | None = None
        if planner.scatter and self.n > 0:
            # like lacam3: guide paths may take at most half of the time left (a third above
            # 1,000 agents, unless scatter_share says otherwise)
            share = planner.scatter_share
            if share is None:
                share = 0.5 if self.n <= 1000 else 1.0 / 3.0
            budget = Deadline(max(1e-6, deadline.remaining() * share))
            wide = self.n <= WIDE_MAX_AGENTS
            margin = planner.scatter_margin
            if margin is None:
                margin = 30 if wide else 10
            weight = planner.scatter_weight
            if weight is None:
                weight = 12 if wide else 0
            self.scatter = Scatter(self.neighbors, self.dist, instance.starts, self.goals,
                                   margin=margin, rng=rng, deadline=budget,
                                   min_gain=planner.scatter_gain,
                                   deeper_first=(self.n > 1000 if planner.scatter_deep is None
                                                 else planner.scatter_deep),
                                   keep_best=planner.scatter_best,
                                   collision_weight=weight)
            stats.phase_s["scatter"] = budget.elapsed()
            stats.extra["scatter_collisions"] = self.scatter.collisions
            stats.extra["scatter_passes"] = self.scatter.passes

    # -- search --------------------------------------------------------------------------------
    def run(self) -> tuple[str, int]:
        tree, stats, rng = self.tree, self.stats, self.rng
        starts = self.instance.starts
        prios = self.dist[np.arange(self.n), starts] / float(max(1, self.neighbors.shape[0]))
        root = tree.add(starts, prios, -1, 0, heuristic(starts, self.dist))
        self.explored[starts.tobytes()] = root
        self.open.append(root)
        goals_key = self.goals.tobytes()
        max_nodes = self.planner.max_nodes
        while self.open:
            if self.deadline.expired():
                return ("solved" if self.goal >= 0 else "timeout"), self.goal
            if self.refiner is not None and self.lns_time <= LNS_SHARE * (
                    self.deadline.elapsed() - self.first_time - self.lns_time):
                self._refine()
                continue
            if max_nodes is not None and len(tree) >= max_nodes and self.goal < 0:
                return "node_limit", -1
            stats.hl_expanded += 1
            front = True
            node = self.open[-1]
            if self.goal >= 0 and rng.random() < RANDOM_PICK:
                node = self.open[int(rng.integers(len(self.open)))]
                front = False
            if self.goal >= 0 and tree.f(node) >= tree.g[self.goal]:
                if front:
                    self.open.pop()
                continue
            if self.goal < 0 and tree.configs[node].tobytes() == goals_key:
                self._found(node)
                if not self.planner.anytime:
                    return "solved", node
                continue
            constraint = self._next_constraint(node)
            if constraint is None:
                if front:
                    self.open.pop()
                continue
            successor = self._generate(node, constraint)
            if successor is None:
                continue
            key = successor.tobytes()
            known = self.explored.get(key)
            if known is not None:
                self._rewrite(node, known)
                self.open.append(known if rng.random() >= RANDOM_INSERT_INIT else root)
            else:
                self.open.append(self._create(successor, node))
        if self.goal >= 0:
            stats.extra["sol_optimal"] = True
            return "solved", self.goal
        return "infeasible", -1

    def _found(self, node: int) -> None:
        self.goal = node
        self.first_paths = self.paths(node)
        self.first_time = self.deadline.elapsed()
        self.stats.extra["first_solution_s"] = self.first_time
        self.stats.extra["first_sum_of_costs"] = _soc(self.first_paths)
        self.stats.extra["first_sum_of_loss"] = int(self.tree.g[node])
        self.goal_g_seen = self.first_sol = self.tree.g[node]
        self.first_goal = node
        self.consider(self.first_paths)
        if self.planner.anytime and self.planner.refine and self.n > 0:
            self.refiner = LNSRefiner(self.instance, self.first_paths, self.rng)

    def consider(self, paths: list[np.ndarray]) -> bool:
        """Keep ``paths`` if their SOC beats the best so far."""
        soc = _soc(paths)
        if self.best_soc < 0 or soc < self.best_soc:
            self.best_paths, self.best_soc = paths, soc
            return True
        return False

    def polish(self, steps: int) -> None:
        """First-solution mode: up to ``steps`` LNS steps on the best solution (stopping at the
        time limit, or after :data:`POLISH_PATIENCE` rejected steps in a row); the result
        replaces it only when its SOC is lower."""
        t0 = self.deadline.elapsed()
        refiner = LNSRefiner(self.instance, self.best_paths, self.rng)
        fails = 0
        for _ in range(steps):
            if self.deadline.expired() or fails >= POLISH_PATIENCE:
                break
            fails = 0 if refiner.step(self.deadline.end) else fails + 1
        self.consider(list(refiner.paths))
        self.stats.extra["polish_steps"] = refiner.steps
        self.stats.extra["polish_accepted"] = refiner.accepted
        self.stats.phase_s["polish"] = self.deadline.elapsed() - t0

    def _refine(self) -> None:
        """One LNS step on the best solution (anytime mode); an improvement also enters the
        LaCAM* search as a chain of configurations (lacam3's ``apply_new_solution``), and a
        cheaper goal path found by the search restarts LNS from it."""
        assert self.refiner is not None
        t0 = self.deadline.elapsed()
        tree = self.tree
        if tree.g[self.goal] < self.goal_g_seen:
            self.goal_g_seen = tree.g[self.goal]
            if self.consider(self.paths(self.goal)):
                self.refiner.reset(self.best_paths)
        if self.refiner.step(self.deadline.end) and self.consider(list(self.refiner.paths)):
            self._feed(self.best_paths)
        self.lns_time += self.deadline.elapsed() - t0

    def _feed(self, paths: list[np.ndarray]) -> None:
        horizon = max(len(p) for p in paths)
        configs = np.empty((horizon, self.n), dtype=np.int32)
        for i, path in enumerate(paths):
            configs[: len(path), i] = path
            configs[len(path):, i] = path[-1]
        prev = self.explored[configs[0].tobytes()]
        for t in range(1, horizon):
            cfg = configs[t]
            known = self.explored.get(cfg.tobytes())
            if known is not None:
                self._rewrite(prev, known)
                prev = known
            else:
                prev = self._create(cfg.copy(), prev)
                self.open.append(prev)

    def _create(self, cfg: np.ndarray, parent: int) -> int:
        tree = self.tree
        child_priorities(tree.prios[parent], cfg, self.dist, self.child_prios)
        g = tree.g[parent] + edge_cost(tree.configs[parent], cfg, self.goals)
        k = tree.add(cfg, self.child_prios, parent, g, heuristic(cfg, self.dist))
        self.explored[cfg.tobytes()] = k
        return k

    def _next_constraint(self, node: int) -> tuple[tuple, tuple] | None:
        """Pop the node's next constraint set and queue its children (the next agent in the
        node's priority order, each of its options, in random order)."""
        queue = self.tree.ll[node]
        if not queue:
            return None
        who, where = queue.popleft()
        depth = len(who)
        if depth < self.n:
            agent = int(self._order(node)[depth])
            row = self.neighbors[self.tree.configs[node, agent]]
            options = row[row >= 0]  # the wait column is the cell itself
            who_next = (*who, agent)
            for cell in self.rng.permutation(options).tolist():
                queue.append((who_next, (*where, cell)))
            self.stats.ll_generated += int(options.shape[0])
        return who, where

    def _order(self, node: int) -> np.ndarray:
        """The node's agents by decreasing priority, ties by id (constraint order and PIBT's
        order; computed once per node)."""
        order = self.tree.order[node]
        if order is None:
            order = np.argsort(-self.tree.prios[node], kind="stable")
            self.tree.order[node] = order
        return order

    def _generate(self, node: int, constraint: tuple[tuple, tuple]) -> np.ndarray | None:
        """PIBT's successor of ``node`` under the constraint (None when PIBT fails). With
        ``pibt_num = k > 1``, k PIBT runs with different tie-breaking noise, keeping the
        successor of least ``edge cost + h`` (lacam3's Monte-Carlo configuration generation)."""
        tree = self.tree
        cfg = tree.configs[node]
        who, where = constraint
        self.preset.fill(-1)
        if who:
            self.preset[list(who)] = where
        best, best_f = None, 0
        for _ in range(self.planner.pibt_num):
            if self.planner.preferences is None:
                greedy_preferences(self.neighbors, cfg, self.dist, rng=self.rng, out=self.prefs)
            else:  # copied: the guide paths below write into the array
                self.prefs[:] = self.planner.preferences(self.instance.grid, cfg, self.goals)
            if self.scatter is not None:
                self.scatter.apply(cfg, self.neighbors, self.prefs)
            out = np.empty(self.n, dtype=np.int32)
            self.stats.ll_calls += 1
            _, ok = pibt_step(self.neighbors, cfg, self.prefs, tree.prios[node],
                              swap=self.planner.swap, goal_dist=self.dist, preset=self.preset,
                              scratch=self.scratch, out=out, order=self._order(node))
            if not ok:
                continue
            if self.planner.pibt_num == 1:
                return out
            f = edge_cost(cfg, out, self.goals) + heuristic(out, self.dist)
            if best is None or f < best_f:
                best, best_f = out, f
        return best

    def _rewrite(self, src: int, dst: int) -> None:
        """Link ``src -> dst`` and propagate lower g values (lacam3's Dijkstra by queue)."""
        tree = self.tree
        tree.neighbors[src].add(dst)
        queue = deque([src])
        while queue:
            a = queue.popleft()
            for b in tree.neighbors[a]:
                g = tree.g[a] + edge_cost(tree.configs[a], tree.configs[b], self.goals)
                if g < tree.g[b]:
                    tree.g[b] = g
                    tree.parent[b] = a
                    queue.append(b)
                    if self.goal >= 0 and tree.f(b) < tree.g[self.goal]:
                        self.open.append(b)

    def paths(self, node: int) -> list[np.ndarray]:
        """Per-agent paths from the start to ``node`` along parents, trailing waits cut."""
        chain = []
        while node >= 0:
            chain.append(node)
            node = self.tree.parent[node]
        configs = self.tree.configs[np.array(chain[::-1], dtype=np.int64)]
        moved = configs != configs[-1]  # (T, N): where each agent is not at its final cell
        horizon = configs.shape[0]
        last = np.where(moved.any(axis=0), horizon - 1 - np.argmax(moved[::-1], axis=0), -1)
        return [configs[: last[i] + 2, i].copy() for i in range(self.n)]
