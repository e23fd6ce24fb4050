"""Rolling-Horizon Collision Resolution (RHCR; Li, Tinka, Kiesel, Durham, Kumar and Koenig,
AAAI 2021, "Lifelong Multi-Agent Path Finding in Large-Scale Warehouses").

RHCR turns lifelong MAPF into a sequence of windowed one-shot problems: every ``h`` steps
(``period``) it plans paths for all agents from their current cells to their current goals and
resolves collisions only for the next ``w`` steps (``window``, ``w >= h``); collisions later
than that are ignored, since the agents replan before reaching them. The windowed solver here
is PBS (the paper's best-performing choice) with its reservation table cut at the window
(:class:`~mapf_env.planners.pbs.PBS` ``window=w``): higher-priority paths are avoided only at
steps ``t <= w``, and a priority-tree node without a collision at ``t <= w`` is a solution.

Guarantee (pinned by ``tests/test_rhcr.py``): a ``"solved"`` plan has no vertex or swap
conflict at any step ``t <= w`` (``validate_solution(..., window=w)``), so the env's step rule
executes its first ``h <= w`` steps exactly. Its paths still end at the goals (and are the
agents' shortest paths under the windowed constraints), so they may conflict after ``w``.

Goals: :meth:`RHCR.solve` plans each agent to its current goal (an agent that arrives early
rests there in the plan); :meth:`RHCR.solve_sequences` plans each agent through a sequence of
upcoming goals, as the paper and POGEMA-benchmark's C++ do (which goals: the policy's rule,
:mod:`mapf_env.policies.rhcr`). No dummy paths or guide paths.

Driving the env: ``make_policy("rhcr")`` gives :class:`~mapf_env.policies.rhcr.RHCRPolicy`: a
new plan every ``period`` steps (or earlier when the positions leave the plan) through each
agent's upcoming goals, steered along one-way lanes on crowded maps; options
``"rhcr:window=10:period=5"``. ``ExpertPolicy(RHCR(), replan="periodic")`` is the plain
periodic expert to current goals.
"""

from __future__ import annotations

import numpy as np

from mapf_env.core.instance import Instance
from mapf_env.errors import PlannerError
from mapf_env.planners.base import PlanResult
from mapf_env.planners.pbs import PBS
from mapf_env.planners.sipp_chain import ChainSIPP, DistanceCache

__all__ = ["RHCR"]


class RHCR(PBS):
    """Windowed PBS with a replanning period (module docstring).

    Args:
        window: ``w``, the steps within which collisions are resolved (default 10, as in
            POGEMA-benchmark's RHCR runs; 5 in the previous session's runs).
        period: ``h``, steps between replanning (default 5, at most ``window``); read by
            :class:`~mapf_env.policies.ExpertPolicy` with ``replan="periodic"``.
        conflict_selection, max_hl_nodes, max_ll_nodes: as :class:`PBS`.
    """

    name = "rhcr"

    def __init__(self, *, window: int = 10, period: int = 5, conflict_selection: str = "latest",
                 max_hl_nodes: int | None = None, max_ll_nodes: int = 10_000_000) -> None:
        super().__init__(conflict_selection=conflict_selection, max_hl_nodes=max_hl_nodes,
                         max_ll_nodes=max_ll_nodes, window=window)
        if isinstance(period, bool) or not 1 <= int(period) <= int(window):
            raise PlannerError(f"expected 1 <= period <= window ({window}), found {period!r}")
        self.period = int(period)

    def solve_sequences(self, instance: Instance, sequences: list[np.ndarray], *,
                        time_limit: float = 60.0, distances: DistanceCache | None = None,
                        ) -> PlanResult:
        """Windowed PBS in which agent ``i`` plans through ``sequences[i]`` (its current goal
        first, then the upcoming ones; :class:`~mapf_env.planners.sipp_chain.ChainSIPP` states
        the rules), as the paper's RHCR does. Each path ends at the last goal of its sequence;
        the window guarantee is the same (no collision at ``t <= w``)."""
        low = ChainSIPP(instance, sequences, distances=distances, max_nodes=self.max_ll_nodes)
        return self._solve_with(instance, low, time_limit=time_limit)

    def __repr__(self) -> str:
        return (f"RHCR(window={self.window}, period={self.period}, "
                f"conflict_selection={self.conflict_selection!r})")
