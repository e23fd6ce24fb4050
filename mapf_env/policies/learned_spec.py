"""The ``learned`` policy spec: ``make_policy("learned[:option=value...]")`` (module of the spec
alone, so that :mod:`~mapf_env.policies.learned` (the model) stays below both ways of running it,
the shield and :mod:`~mapf_env.policies.learned_lacam`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mapf_env.errors import MapfEnvError
from mapf_env.policies.learned import (
    GUIDE_CHANNELS,
    LearnedPolicy,
    MLPScorer,
    bundled_dense_path,
    bundled_model_path,
    card_path,
)
from mapf_env.policies.learned_guide import is_guide_model
from mapf_env.policies.learned_lacam import make_learned_lacam
from mapf_env.policies.shield import ShieldedPolicy

__all__ = ["LEARNED_OPTIONS", "make_learned"]


#: Options of the ``learned`` spec (``make_policy("learned:shield=none:temperature=0.5")``).
LEARNED_OPTIONS = ("shield", "swap", "model", "temperature", "deterministic", "heuristic_weight",
                   "fallback_after", "team_fallback_after", "scatter", "polish", "time_limit",
                   "revisit", "guide", "guide_weight", "guide_margin",
                   "guide_release", "guide_budget", "guide_cells", "rule", "jitter")


def make_learned(options: dict[str, Any], seed: int | None = None,
                 time_limit: float = 60.0) -> Any:
    """The ``learned`` policy of :func:`mapf_env.policies.make_policy`.

    Options: ``shield`` (``pibt``, the default; ``none``; or ``lacam``: the model ranks the
    moves inside LaCAM's configuration generator, which plans the episode and is followed,
    :mod:`mapf_env.policies.learned_lacam`, with LaCAM's ``scatter``, ``polish`` and
    ``time_limit`` as further options), ``swap`` (the swap operation, default true),
    ``heuristic_weight`` and ``fallback_after`` (the shield's distance term and stall
    fallback; default: the model card's ``shield`` entry, else 0), ``model`` (a ``.npz`` path;
    default the bundled model), ``temperature`` and ``deterministic`` (unshielded decoding),
    ``guide``, ``guide_weight``, ``guide_margin``, ``guide_release``, ``guide_budget`` and
    ``guide_cells`` (the
    shield's guide paths, :mod:`mapf_env.policies.guide`; default: the card's ``shield`` entry,
    else off; ``guide_budget`` 0: all paths planned at the first step). With
    ``shield=none``, ``guide=true`` gives the unshielded guide-path follower
    (:mod:`mapf_env.policies.guide_follow`; options ``rule`` (default ``yield``), ``jitter``,
    ``guide_margin``, ``guide_release`` (default 16)) with the model moving the agents that have
    no guide move.
    """
    unknown = sorted(set(options) - set(LEARNED_OPTIONS))
    if unknown:
        raise MapfEnvError(f"expected options of policy 'learned' among {list(LEARNED_OPTIONS)}, "
                           f"found {unknown}")
    shield = str(options.get("shield", "pibt")).lower()
    if shield not in ("pibt", "none", "false", "lacam"):
        raise MapfEnvError(f"expected learned:shield=pibt, none or lacam, found {shield!r}")
    lacam_only = sorted({"scatter", "polish", "time_limit", "revisit"} & set(options))
    if lacam_only and shield != "lacam":
        raise MapfEnvError(f"expected options {lacam_only} only with learned:shield=lacam")
    unshielded = shield in ("none", "false")
    guide_only = sorted({"guide", "guide_weight", "guide_margin", "guide_release",
                         "guide_budget", "guide_cells"} & set(options))
    if guide_only and not (shield == "pibt" or (unshielded and not {
            "guide_weight", "guide_budget", "guide_cells"} & set(options))):
        raise MapfEnvError(f"expected options {guide_only} only with learned:shield=pibt "
                           f"(or guide, guide_margin, guide_release with shield=none)")
    shield_only = sorted({"swap", "heuristic_weight", "fallback_after", "team_fallback_after"}
                         & set(options))
    if shield_only and unshielded:  # no PIBT step runs: these would be silently ignored
        raise MapfEnvError(f"expected options {shield_only} only with a shield "
                           f"(learned:shield=pibt or lacam)")
    explicit = options.get("model")
    # the LaCAM hook, the guide follower and the shield without guide paths (guide=false)
    # read dense windows only: by default they run the bundled dense model
    dense_only = shield == "lacam" or options.get("guide") is False or (
        unshielded and options.get("guide") is True)
    path = Path(explicit) if explicit else (bundled_dense_path() if dense_only
                                            else bundled_model_path())
    scorer = MLPScorer.load(path)
    card: dict[str, Any] = {}
    if card_path(path).is_file():
        card = json.loads(card_path(path).read_text())
    if is_guide_model(scorer):
        if dense_only:
            raise MapfEnvError(f"{path}: expected a dense model (8 dense channels) for "
                               f"learned:shield=lacam, learned:guide=false and "
                               f"learned:shield=none:guide=true, "
                               f"found a guide-imitation model (channels {list(GUIDE_CHANNELS)})")
        return _guide_model(scorer, card, options, unshielded, seed)
    follow_only = sorted({"rule", "jitter"} & set(options))
    if follow_only and not (unshielded and options.get("guide") is True):
        raise MapfEnvError(f"expected options {follow_only} only with "
                           f"learned:shield=none:guide=true")
    if shield == "lacam":
        return make_learned_lacam(scorer, options, card, seed=seed,
                                  time_limit=time_limit)
    name = "learned:shield=none" if unshielded else "learned"
    policy = LearnedPolicy(scorer, temperature=float(options.get("temperature", 1.0)),
                           deterministic=bool(options.get("deterministic", False)), seed=seed,
                           name=name)
    if unshielded and options.get("guide", False) is True:
        # guide paths followed without a shield; the model moves the agents off their paths
        # (mapf_env.policies.guide_follow; docs/rl.md "Unshielded guide-path followers")
        from mapf_env.policies.guide_follow import GuideFollowerPolicy

        return GuideFollowerPolicy(
            rule=str(options.get("rule", "yield")), jitter=float(options.get("jitter", 0.0)),
            margin=int(options.get("guide_margin", 10)),
            release_after=int(options.get("guide_release", 16)), seed=seed,
            name="learned:shield=none:guide=true" + "".join(
                f":{k}={options[k]}" for k in ("rule", "jitter", "guide_release", "guide_margin")
                if k in options), off_path=policy)
    if unshielded:
        if options.get("guide", False) is not False:
            raise MapfEnvError(f"expected learned:guide=true or false, found "
                               f"{options['guide']!r}")
        return policy
    shipped = card.get("shield", {})
    weight = options.get("heuristic_weight", shipped.get("heuristic_weight", 0.0))
    fallback = options.get("fallback_after", shipped.get("fallback_after", 0))
    team = options.get("team_fallback_after", shipped.get("team_fallback_after", 0))
    guide = options.get("guide", shipped.get("guide", False))
    if not isinstance(guide, bool):
        raise MapfEnvError(f"expected learned:guide=true or false, found {guide!r}")
    guide_weight = float(options.get("guide_weight", shipped.get("guide_weight", "inf")))
    margin = int(options.get("guide_margin", shipped.get("guide_margin", 10)))
    release = int(options.get("guide_release", shipped.get("guide_release", 0)))
    guide_budget = int(options.get("guide_budget", shipped.get("guide_budget", 0)))
    guide_cells = int(options.get("guide_cells", shipped.get("guide_cells", 0)))
    swap = bool(options.get("swap", True))
    return ShieldedPolicy(policy, swap=swap, heuristic_weight=float(weight),
                          fallback_after=int(fallback), team_fallback_after=int(team),
                          guide=guide, guide_weight=guide_weight, guide_margin=margin,
                          guide_release=release, guide_budget=guide_budget,
                          guide_cells=guide_cells,
                          name=name if swap else "learned:swap=false")


def _guide_model(scorer: MLPScorer, card: dict[str, Any], options: dict[str, Any],
                 unshielded: bool, seed: int | None) -> Any:
    """``learned`` for a guide-imitation model (channels ending with
    :data:`~mapf_env.policies.learned.GUIDE_CHANNELS`; the card's ``kind`` is
    ``guide-imitation``).

    * ``shield=pibt`` (default): :class:`~mapf_env.policies.learned_guide.GuideModelShield`, the
      guided shield ranking moves by the model; options ``swap``, ``heuristic_weight``,
      ``fallback_after``, ``team_fallback_after``, ``guide_weight``, ``guide_margin``,
      ``guide_release`` (defaults: the card's ``shield`` entry, else
      :data:`~mapf_env.policies.learned_guide.GUIDE_SHIELD_DEFAULTS`); ``guide`` may only be
      true.
    * ``shield=none``: :class:`~mapf_env.policies.guide_imitation.GuideImitationPolicy`, the
      model's own moves under its execution rule; options ``rule`` (``none`` or ``yield``),
      ``deterministic``, ``temperature``, ``guide_release``, ``guide_margin`` (defaults: the
      card's ``unshielded`` entry, else ``rule=none``, deterministic, 16, 10).
    """
    from mapf_env.policies.learned_guide import GUIDE_SHIELD_DEFAULTS, GuideModelShield

    if unshielded:
        from mapf_env.policies.guide_imitation import GuideImitationPolicy

        allowed = {"shield", "model", "rule", "deterministic", "temperature", "guide_release",
                   "guide_margin"}
        extra = sorted(set(options) - allowed)
        if extra:
            raise MapfEnvError(f"expected options of learned:shield=none with a guide-imitation "
                               f"model among {sorted(allowed)}, found {extra}")
        shipped = card.get("unshielded", {})
        rule = str(options.get("rule", shipped.get("rule", "none")))
        return GuideImitationPolicy(
            scorer, rule=rule,
            deterministic=bool(options.get("deterministic", shipped.get("deterministic", True))),
            temperature=float(options.get("temperature", shipped.get("temperature", 1.0))),
            release_after=int(options.get("guide_release", shipped.get("guide_release", 16))),
            margin=int(options.get("guide_margin", shipped.get("guide_margin", 10))), seed=seed,
            name="learned:shield=none" + "".join(
                f":{k}={options[k]}" for k in ("rule", "deterministic", "temperature",
                                               "guide_release", "guide_margin") if k in options))
    allowed = {"shield", "model", "swap", "heuristic_weight", "fallback_after",
               "team_fallback_after", "guide", "guide_weight", "guide_margin", "guide_release",
               "guide_budget", "guide_cells"}
    extra = sorted(set(options) - allowed)
    if extra:
        raise MapfEnvError(f"expected options of learned (shield=pibt) with a guide-imitation "
                           f"model among {sorted(allowed)}, found {extra}")
    if options.get("guide", True) is not True:
        raise MapfEnvError(f"expected learned:guide=true (or no guide option) with a "
                           f"guide-imitation model, found guide={options['guide']!r}")
    shipped = {**GUIDE_SHIELD_DEFAULTS, **card.get("shield", {})}
    value = lambda key: options.get(key, shipped[key])  # noqa: E731
    swap = bool(value("swap"))
    return GuideModelShield(
        scorer, swap=swap, heuristic_weight=float(value("heuristic_weight")),
        fallback_after=int(value("fallback_after")),
        team_fallback_after=int(value("team_fallback_after")),
        guide_weight=float(value("guide_weight")), guide_margin=int(value("guide_margin")),
        guide_release=int(value("guide_release")), guide_budget=int(value("guide_budget")),
        guide_cells=int(value("guide_cells")),
        name="learned" + "".join(f":{k}={options[k]}" for k in sorted(options)
                                 if k not in ("shield", "model")))
