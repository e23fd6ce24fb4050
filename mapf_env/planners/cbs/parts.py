"""Building a search's parts from their names: the heuristic and the reasoner chain.

The reasoners are tried in a fixed order, whatever order ``reasoning`` names them in:
corridor-target, corridor, target, rectangle. The corridor rules come first because they split
a whole corridor's worth of the conflicts that target reasoning would split one time step at a
time; the first technique that applies to a conflict splits it.
"""

from __future__ import annotations

from mapf_env.errors import PlannerError
from mapf_env.planners.cbs.cg import CardinalGraphHeuristic
from mapf_env.planners.cbs.context import SearchContext
from mapf_env.planners.cbs.corridor import CorridorMap, CorridorReasoner
from mapf_env.planners.cbs.corridor_target import CorridorTargetReasoner
from mapf_env.planners.cbs.dg import DependencyGraphHeuristic
from mapf_env.planners.cbs.protocols import ConflictReasoner, Heuristic
from mapf_env.planners.cbs.rectangle import RectangleReasoner
from mapf_env.planners.cbs.target import TargetReasoner
from mapf_env.planners.cbs.wdg import PairSolver, WeightedDependencyGraphHeuristic

#: The order in which the reasoners of a chain are tried.
CHAIN_ORDER = ("corridor_target", "corridor", "target", "rectangle")


def make_heuristic(name: str, ctx: SearchContext,
                   solve_pair: PairSolver | None = None) -> Heuristic | None:
    """The heuristic ``name`` (``"none"`` -> None); ``"wdg"`` needs ``solve_pair``."""
    if name == "none":
        return None
    if name == "cg":
        return CardinalGraphHeuristic(ctx)
    if name == "dg":
        return DependencyGraphHeuristic(ctx)
    if name == "wdg":
        if solve_pair is None:
            raise PlannerError("internal: the wdg heuristic needs a two-agent solver")
        return WeightedDependencyGraphHeuristic(ctx, solve_pair)
    raise PlannerError(f"expected a heuristic in ('none', 'cg', 'dg', 'wdg'), found {name!r}")


def make_reasoners(names: tuple[str, ...], ctx: SearchContext) -> list[ConflictReasoner]:
    """The reasoners ``names`` (from :data:`~mapf_env.planners.cbs.context.REASONING`) in
    :data:`CHAIN_ORDER`; the corridor rules share one :class:`CorridorMap`."""
    corridors = CorridorMap(ctx) if ("corridor" in names or "corridor_target" in names) else None
    chain: list[ConflictReasoner] = []
    for name in CHAIN_ORDER:
        if name not in names:
            continue
        if name == "corridor_target":
            chain.append(CorridorTargetReasoner(ctx, corridors))  # type: ignore[arg-type]
        elif name == "corridor":
            chain.append(CorridorReasoner(ctx, corridors))  # type: ignore[arg-type]
        elif name == "target":
            chain.append(TargetReasoner(ctx))
        else:
            chain.append(RectangleReasoner(ctx))
    return chain
