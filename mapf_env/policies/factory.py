"""Build a policy from a short text spec, as the CLI and the GUI take it.

* a planner name (``"pbs"``, ``"cbs"``, ``"pp"``, any name in
  :func:`mapf_env.planners.available_planners`) -> :class:`ExpertPolicy`, optionally with planner
  options after colons: ``"cbs:heuristic=wdg:reasoning=target+corridor"`` (values ``true``/``false``, ints,
  floats, else text; the whole spec becomes the policy's name);
* ``"pibt"`` (options ``swap``, ``fill_budget=auto|all|k``: distance rows filled per step,
  default ``auto``) -> :class:`~mapf_env.policies.pibt.PIBTPolicy`, one PIBT step per env step
  with priorities kept across steps (``ExpertPolicy("pibt")`` would rerun a whole PIBT plan
  every step); ``"pibt:lanes=2"`` -> :class:`~mapf_env.policies.lanes.LanePIBTPolicy` (one-way
  corridor costs); ``"pibt:guide=true"`` (options ``guide_margin``, default 10, and
  ``guide_release``, default 0: never, ``guide_budget``, default 0: all paths planned at the
  first step, ``K``: shortest paths, then at most K searches a step, ``guide_cells``: none
  started once a step expanded that many cells per agent) ->
  :class:`~mapf_env.policies.guide.GuidePIBTPolicy` (lacam3's guide paths, preferred first); ``lanes``, ``guide`` and ``fill_budget`` exclude
  each other; ``"pibt:guide=true:shield=none"`` (options ``rule``, ``jitter``;
  ``guide_release`` default 16) -> :class:`~mapf_env.policies.guide_follow.GuideFollowerPolicy`,
  the guide paths followed without PIBT (an unshielded baseline);
* ``"learned"`` -> the bundled learned model run through the collision shield with guide paths
  (:func:`mapf_env.policies.learned_spec.make_learned`; options ``shield=none``, ``swap``,
  ``heuristic_weight``, ``fallback_after``, ``team_fallback_after``, ``guide``,
  ``guide_weight``, ``guide_margin``, ``guide_release``, ``guide_budget``, ``guide_cells``
  (defaults from the model card),
  ``model``: a dense or a guide-imitation model, :mod:`mapf_env.policies.learned_guide`;
  ``temperature``, ``deterministic``); ``"learned:shield=lacam"`` plans with LaCAM
  whose PIBT calls rank moves by the model (:mod:`mapf_env.policies.learned_lacam`);
* ``"rhcr"`` (options ``window`` 20, ``period`` 5, ``lookahead`` (default ``period``),
  ``lanes`` 2, ``plan_lanes`` ``auto``, ``crowded`` 0.04, ``restarts`` 3, ``repair``,
  ``fallback``, ``max_hl_nodes`` 300) -> :class:`~mapf_env.policies.rhcr.RHCRPolicy`: the
  windowed PBS of :mod:`mapf_env.planners.rhcr` every ``period`` steps through each agent's
  upcoming goals, new goals repaired in between;
* ``"random"`` -> :class:`RandomPolicy`;
* a path to a saved model (``*.zip``) -> the loader registered for its suffix
  (:mod:`mapf_env.policies.loaders`; ``.zip``: ``mapf_env.rl.SB3Policy.load``, needs the ``rl``
  extra).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

from mapf_env.errors import MapfEnvError
from mapf_env.planners.base import available_planners
from mapf_env.policies.expert import ExpertPolicy, ReplanMode, SwitchRule
from mapf_env.policies.loaders import load_model_policy
from mapf_env.policies.random import RandomPolicy


def policy_choices() -> list[str]:
    """Spec words accepted by :func:`make_policy` (besides model paths)."""
    return [*available_planners(), "learned", "random"]


def _value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for convert in (int, float):
        try:
            return convert(text)
        except ValueError:
            pass
    return text


def parse_planner_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``"cbs:heuristic=wdg:bypass=false"`` -> ``("cbs", {"heuristic": "wdg", "bypass": False})``.

    Raises:
        MapfEnvError: an option without ``=``.
    """
    name, *parts = str(spec).split(":")
    options: dict[str, Any] = {}
    for part in parts:
        key, sep, value = part.partition("=")
        if not sep or not key:
            raise MapfEnvError(f"expected planner options as key=value after ':', found {part!r} "
                               f"in {spec!r}")
        options[key.replace("-", "_")] = _value(value)
    return name.lower(), options


def make_policy(spec: str, *, replan: str = "every_step", time_limit: float = 60.0,
                switch: str = "if_better", seed: int | None = None,
                **planner_options: Any) -> Any:
    """The policy named by ``spec`` (module docstring)."""
    name, options = parse_planner_spec(spec) if not str(spec).lower().endswith(".zip") \
        else (str(spec), {})
    if name == "pibt":
        from mapf_env.policies.pibt import PIBTPolicy

        unknown = sorted(set(options) | set(planner_options))
        known = ("swap", "fill_budget", "lanes", "guide", "guide_margin", "guide_release",
                 "guide_budget", "guide_cells", "shield", "rule", "jitter")
        unknown = [k for k in unknown if k not in known]
        if unknown:
            raise MapfEnvError(f"expected options of policy 'pibt' among {sorted(known)}, "
                               f"found {unknown}")
        merged = {**planner_options, **options}
        budget = merged.get("fill_budget", "auto")
        if merged.get("guide", False) is True:
            from mapf_env.policies.guide import GuidePIBTPolicy

            if "fill_budget" in merged or "lanes" in merged:
                raise MapfEnvError("expected 'guide' without 'lanes' or 'fill_budget' for "
                                   "policy 'pibt'")
            shield = str(merged.get("shield", "pibt")).lower()
            if shield not in ("pibt", "none"):
                raise MapfEnvError(f"expected pibt:guide=true:shield=pibt or none, found "
                                   f"{shield!r}")
            if shield == "none":
                from mapf_env.policies.guide_follow import GuideFollowerPolicy

                if {"guide_budget", "guide_cells"} & set(merged):
                    raise MapfEnvError("expected guide_budget and guide_cells only with "
                                       "pibt:guide=true (shield=pibt)")
                if "swap" in merged:  # no PIBT step runs, so there is nothing to swap
                    raise MapfEnvError("expected no 'swap' with pibt:guide=true:shield=none "
                                       "(the follower runs no PIBT step)")

                return GuideFollowerPolicy(
                    rule=str(merged.get("rule", "yield")), seed=seed, name=str(spec),
                    jitter=float(merged.get("jitter", 0.0)),
                    margin=int(merged.get("guide_margin", 10)),
                    release_after=int(merged.get("guide_release", 16)))
            if {"rule", "jitter"} & set(merged):
                raise MapfEnvError("expected 'rule' and 'jitter' only with "
                                   "pibt:guide=true:shield=none")
            return GuidePIBTPolicy(swap=bool(merged.get("swap", True)), seed=seed,
                                   name=str(spec), margin=int(merged.get("guide_margin", 10)),
                                   release_after=int(merged.get("guide_release", 0)),
                                   guide_budget=int(merged.get("guide_budget", 0)),
                                   guide_cells=int(merged.get("guide_cells", 0)))
        if merged.get("guide", False) is not False or {
                "guide_margin", "guide_release", "guide_budget", "guide_cells", "shield",
                "rule", "jitter"} & set(merged):
            raise MapfEnvError(f"expected pibt:guide=true with guide_margin, guide_release, "
                               f"guide_budget, shield, rule or jitter, found {spec!r}")
        if "lanes" in merged:
            from mapf_env.policies.lanes import LanePIBTPolicy

            if "fill_budget" in merged:
                raise MapfEnvError("expected either 'lanes' or 'fill_budget' for policy 'pibt', "
                                   "found both")
            return LanePIBTPolicy(penalty=merged["lanes"], swap=bool(merged.get("swap", True)),
                                  seed=seed, name=str(spec))
        return PIBTPolicy(swap=bool(merged.get("swap", True)), seed=seed,
                          name=str(spec) if options else None,
                          fill_budget=budget)
    if name == "learned":
        from mapf_env.policies.learned_spec import make_learned

        return make_learned(options, seed=seed, time_limit=time_limit)
    if name == "rhcr" and replan == "every_step":
        # RHCR replans every `period` steps (the planner's option), not every step, and
        # repairs agents with new goals in between (mapf_env.policies.rhcr)
        from mapf_env.policies.rhcr import RHCRPolicy

        return RHCRPolicy(time_limit=time_limit, seed=seed, name=str(spec), **options,
                          **planner_options)
    if name in available_planners():
        label = None
        if options:
            label = str(spec)
            if replan != "every_step":
                label += f"/{replan}"
        # an option the planner does not take is a PlannerError from make_planner
        # text from a command line or the GUI; ExpertPolicy rejects unknown modes
        return ExpertPolicy(name, replan=cast(ReplanMode, replan), time_limit=time_limit,
                            switch=cast(SwitchRule, switch), seed=seed, name=label, **options,
                            **planner_options)
    key = str(spec).lower()
    if key == "random":
        return RandomPolicy(seed=seed)
    if key.endswith(".zip") or Path(spec).is_file():
        return load_model_policy(spec)
    raise MapfEnvError(f"expected a policy in {policy_choices()} or a model file (*.zip), "
                       f"found {spec!r}")
