"""Conflict-based search (Sharon et al. 2015) with the ICBS improvements, optimal for sum of costs.

The high level is a best-first search over a constraint tree (CT). A CT node holds constraints
and one path per agent; its cost is the sum of the paths' costs (package definition: an agent's
cost is the time it reaches its goal for the last time). A node without conflicts is a solution;
otherwise one conflict is split into two children, each adding constraints and replanning the
affected agents with space-time A* (:mod:`mapf_env.planners.astar`).

Improvements (Boyarski et al. 2015, "ICBS"; Li et al. 2019/2021, "CBSH2-RTC"), each an option:

* conflict prioritisation (``prioritize_conflicts``): conflicts are classified with MDDs
  (:mod:`mapf_env.planners.mdd`) and split cardinal first, then semi-cardinal, then non-cardinal;
* bypassing (``bypass``): a child with the parent's cost and fewer conflicts gives its path to the
  parent instead of being added to the tree;
* low-level tie-breaking by a conflict-avoidance table of the other agents' paths (always on);
* admissible high-level heuristics (``heuristic="cg" | "dg" | "wdg"``; :mod:`.cg`, :mod:`.dg`,
  :mod:`.wdg`), evaluated lazily when a node is first popped;
* conflict reasoning (``reasoning=("target", "corridor", "corridor_target", "rectangle")``;
  :mod:`.target`, :mod:`.corridor`, :mod:`.corridor_target`, :mod:`.rectangle`) and
  ``disjoint_splitting``: they only change the constraints of a conflict's two branches.

The default configuration (the fastest measured one) is the DG heuristic with all four
reasoning techniques and disjoint splitting; ``heuristic="none", reasoning=(),
disjoint_splitting=False`` is ICBS.

The search itself is :class:`~mapf_env.planners.cbs.search.CBSSearch` over the parts of this
package (:mod:`mapf_env.planners.cbs`).

Termination: CBS explores the CT until a conflict-free node is popped. On an unsolvable instance
this never happens, so before searching, instances small enough are checked exactly for
solvability (:func:`~mapf_env.planners.feasibility.joint_solvable`, ``feasibility_states``);
larger unsolvable instances end at the time limit (``"timeout"``) or at ``max_nodes``
(``"node_limit"``). ``"infeasible"`` is returned only when unsolvability is proven: by that check,
or when the CT runs out of nodes (possible with range constraints).

Determinism: no step of the search is random; ``seed`` is accepted for the planner protocol and
ignored. Ties are broken by node generation order (the newest node first).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import Deadline, PlannerStats, PlanResult, Status
from mapf_env.planners.cbs.context import HEURISTICS, REASONING, SearchOptions, parse_reasoning
from mapf_env.planners.cbs.search import CBSSearch


class CBS:
    """Optimal conflict-based search for sum of costs.

    The defaults are the fastest configuration measured on the warehouse benchmark (DG heuristic,
    target, corridor, corridor-target and rectangle reasoning, disjoint splitting; see
    ``docs/planners.md``).
    ``CBS(heuristic="none", reasoning=(), disjoint_splitting=False)`` is ICBS (prioritised
    conflicts and bypassing); with ``prioritize_conflicts=False, bypass=False`` too, plain CBS.

    Args:
        heuristic: high-level heuristic: ``"none"``, ``"cg"`` (cardinal conflict graph),
            ``"dg"`` (pairwise dependency graph) or ``"wdg"`` (weighted dependency graph).
        prioritize_conflicts: split cardinal conflicts first (MDD classification, ICBS).
        bypass: adopt a child's equal-cost path with fewer conflicts (ICBS).
        reasoning: the conflict-reasoning techniques, any of ``"target"`` (target conflicts
            split by the finished agent's path length), ``"corridor"`` (head-on conflicts in a
            corridor split by range constraints at its ends), ``"corridor_target"`` (an agent
            passing another one's goal inside a corridor, split by a length constraint at the
            first time the passing is possible) and ``"rectangle"`` (crossing agents split by
            barrier constraints); a sequence, or one string joined by ``+``, or ``"all"`` (the
            default) or ``"none"``.
        disjoint_splitting: split with a positive and a negative constraint of one agent.
        max_nodes: limit on generated CT nodes (status ``"node_limit"`` when reached): the
            limit that tests decide by, instead of the wall clock.
        wdg_nodes: CT node budget of each two-agent search of the ``wdg`` heuristic.
        feasibility_states: largest joint configuration count of the exact solvability check
            (0 disables it).
    """

    name = "cbs"

    def __init__(self, *, heuristic: str = "dg", prioritize_conflicts: bool = True,
                 bypass: bool = True, reasoning: Any = REASONING,
                 disjoint_splitting: bool = True, max_nodes: int = 1_000_000,
                 wdg_nodes: int = 64, feasibility_states: int = 1 << 20) -> None:
        heuristic = str(heuristic).lower()
        if heuristic not in HEURISTICS:
            raise PlannerError(f"expected heuristic in {HEURISTICS}, found {heuristic!r}")
        if int(max_nodes) < 1:
            raise PlannerError(f"expected max_nodes >= 1, found {max_nodes}")
        self.config = SearchOptions(
            heuristic=heuristic, prioritize_conflicts=bool(prioritize_conflicts),
            bypass=bool(bypass), reasoning=parse_reasoning(reasoning),
            disjoint_splitting=bool(disjoint_splitting), max_nodes=int(max_nodes),
            wdg_nodes=int(wdg_nodes), feasibility_states=int(feasibility_states))

    def __getattr__(self, name: str) -> Any:
        # the options read as attributes: planner.heuristic, planner.reasoning, ...
        config = self.__dict__.get("config")
        if config is not None and name in SearchOptions.__dataclass_fields__:
            return getattr(config, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def options(self) -> dict[str, Any]:
        """The configuration as keyword arguments."""
        return asdict(self.config)

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options().items())
        return f"CBS({opts})"

    def solve(self, instance: Instance, *, time_limit: float = 60.0,
              seed: int | None = None) -> PlanResult:
        """Solve ``instance`` optimally within ``time_limit`` seconds (``seed`` is unused)."""
        del seed
        deadline = Deadline(time_limit)
        stats = PlannerStats(algorithm=self.name)
        status: Status
        status, paths = CBSSearch(self.config, instance, deadline, stats).run()
        # lists, not tuples: the stats survive a JSON round trip (records.read_csv) unchanged
        stats.extra["options"] = {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in self.options().items()}
        stats.runtime_s = deadline.elapsed()
        if status == "solved":
            costs = [len(p) - 1 for p in paths]
            stats.sum_of_costs = int(sum(costs))
            stats.makespan = int(max(costs, default=0))
        return PlanResult(status, paths if status == "solved" else [], stats)
