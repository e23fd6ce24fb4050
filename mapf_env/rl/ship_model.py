"""The command that makes the candidate shipped model: guide imitation on POGEMA and warehouses.

One model for both ways of running ``learned`` (issue 11): a guide-imitation student
(:mod:`mapf_env.policies.guide_imitation`: the eight dense channels plus the three policy-side
guide channels) trained to imitate ``pibt:guide=true:guide_release=16``, then run either inside
the guided shield (``learned``, :mod:`mapf_env.policies.learned_guide`) or unshielded with its
execution rule (``learned:shield=none``, default ``rule=yield``).

What it trains on (:func:`training_instances`; never an evaluation set):

* POGEMA 1.4.0's one-shot draws on the raw-data marking, draw seeds ``>= 2000``
  (:func:`mapf_env.rl.guide_imitation.pogema_draw`; evaluation: the shared file / seeds 0-127,
  validation: seeds 1000-1127);
* generated warehouses (:func:`mapf_env.maps.warehouse`) of several sizes, the evaluation map's
  ``10-20-10-2-1`` layout among them, with random starts and goals drawn with seeds ``>= 2000``
  (evaluation: its ``even-1..5`` scenario files; validation: generated seeds 900+);
* MovingAI maps other than the evaluation map (``warehouse-10-20-10-2-2``, ``room-32-32-4``,
  ``random-32-32-10``), random starts and goals with seeds ``>= 2000``.

The teacher records episodes of 128 steps (:func:`mapf_env.rl.guide_imitation.record`); the
student is fitted (:func:`mapf_env.rl.dense_imitation.fit`, on ``--device``: ``auto`` takes a
GPU when torch sees one), then DAgger rounds let the unshielded student drive with its rule
while the teacher labels. After each fit the round is scored on validation draws only
(:func:`validate_round`) and the best round is written with its card (kind
``guide-imitation``, the shield and unshielded options). Shipping is a separate, explicit step
(:func:`mapf_env.rl.dense_cards.ship`, after the evaluation).

    python -m mapf_env.rl.ship_model --out runs/ship/model.npz --dataset runs/ship/demos.npz
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mapf_env.envs.dense import DENSE_CHANNELS
from mapf_env.errors import DatasetError
from mapf_env.policies.learned import GUIDE_CHANNELS, MLPScorer
from mapf_env.policies.learned_guide import GUIDE_SHIELD_DEFAULTS
from mapf_env.rl.dense_data import DenseDataset
from mapf_env.rl.guide_imitation import MIN_TRAIN_SEED, one_shot_env, record, validate

__all__ = ["POGEMA_COUNTS", "SHIELD", "UNSHIELDED", "WAREHOUSE_CELLS", "main",
           "training_instances", "validate_round"]

#: Agent counts of the POGEMA training draws.
POGEMA_COUNTS: tuple[int, ...] = (64, 96, 128, 160, 192)
#: (map spec, agent counts) of the generated and MovingAI training cells (random starts/goals).
WAREHOUSE_CELLS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("warehouse:10-20-10-2-1", (100, 200, 300, 450)),
    ("warehouse:5-10-10-2-1", (80, 140)),
    ("warehouse:6-8-6-2-1", (60, 120)),
    ("warehouse-10-20-10-2-2", (150, 300)),
    ("room-32-32-4", (60,)),
    ("random-32-32-10", (100,)),
)
#: The card's shield entry (the guided PIBT shield of ``learned``; session 5's shipped values).
SHIELD: dict[str, Any] = dict(GUIDE_SHIELD_DEFAULTS)
#: The card's unshielded entry (``learned:shield=none``).
UNSHIELDED: dict[str, Any] = {"rule": "yield", "deterministic": False, "temperature": 1.0,
                              "guide_release": 16, "guide_margin": 10}


def training_instances(spec: str, num_agents: int, episodes: int, seed: int) -> list[Any]:
    """``episodes`` one-shot instances of ``num_agents`` on ``spec`` with random starts and
    goals, generator seeds ``seed + k`` (``seed >= 2000``)."""
    from mapf_env.maps.scenarios import generate_instance
    from mapf_env.rl.dense_imitation import load_training_map

    if seed < MIN_TRAIN_SEED:
        raise DatasetError(f"expected training seeds >= {MIN_TRAIN_SEED}, found {seed}")
    grid = load_training_map(spec)
    return [generate_instance(grid, num_agents, "random", seed + k) for k in range(episodes)]


def _record_all(args: argparse.Namespace, log: Any, *, learner: MLPScorer | None = None,
                round_: int = 0) -> list[DenseDataset]:
    """The teacher's (``learner`` None) or DAgger's samples over every training cell; seeds
    ``args.seed + 100_000 * round_ + 1000 * cell``."""
    parts = []
    pogema_eps = args.episodes if learner is None else args.dagger_episodes
    wh_eps = args.warehouse_episodes if learner is None else args.dagger_warehouse_episodes
    base = args.seed + 100_000 * round_
    rule = UNSHIELDED["rule"] if learner is not None else "none"
    for c, n in enumerate(POGEMA_COUNTS):
        part = record(n, pogema_eps, seed=base + 1000 * c, learner=learner, rule=rule,
                      sample_rate=args.sample_rate)
        log(f"r{round_} pogema N={n}: {len(part)} samples, solved {part.meta['solved']}")
        parts.append(part)
    c = len(POGEMA_COUNTS)
    for spec, counts in WAREHOUSE_CELLS:
        for n in counts:
            seed = base + 1000 * c
            c += 1
            if wh_eps <= 0:
                continue
            insts = training_instances(spec, n, wh_eps, seed)
            part = record(n, len(insts), seed=seed, learner=learner, rule=rule,
                          sample_rate=args.warehouse_sample_rate, instances=insts)
            part.meta.update({"map": spec, "marking": "random starts/goals"})
            log(f"r{round_} {spec} N={n}: {len(part)} samples, solved {part.meta['solved']}")
            parts.append(part)
    return parts


def _warehouse_validation(model: MLPScorer, n: int, seeds: list[int], max_cycles: int,
                          rule: str, deterministic: bool) -> dict[str, float]:
    """Unshielded success on generated even scenarios of warehouse-10-20-10-2-1, seeds 900+."""
    from mapf_env.evaluation import run_episode
    from mapf_env.maps import warehouse
    from mapf_env.maps.scenarios import generate
    from mapf_env.policies.guide_imitation import GuideImitationPolicy

    grid = warehouse("10-20-10-2-1")
    wins = []
    for s in seeds:
        if s < 900:
            raise DatasetError(f"expected warehouse validation seeds >= 900, found {s}")
        inst = generate(grid, n, "even", s).instance(grid)
        env = one_shot_env(inst, max_cycles)
        pol = GuideImitationPolicy(model, rule=rule, deterministic=deterministic, seed=s)
        wins.append(bool(run_episode(env, pol, seed=s, options={"instance": inst}).success))
        env.close()
    return {"success": float(np.mean(wins)), "episodes": len(seeds)}


def validate_round(model: MLPScorer, pogema_seeds: int, warehouse_seeds: int,
                   rule: str = UNSHIELDED["rule"],
                   deterministic: bool = UNSHIELDED["deterministic"]) -> dict[str, Any]:
    """The unshielded student (the card's execution: ``rule``, sampled moves unless
    ``deterministic``; seeded with the draw) on validation draws only: POGEMA 128 agents, draw seeds
    ``1000..1000+pogema_seeds-1`` (raw marking), and warehouse N = 100, generated even
    scenarios with seeds ``900..`` (512 steps). ``score``: the POGEMA CSR plus the warehouse
    success (what rounds are selected by)."""
    if pogema_seeds > 128:
        raise DatasetError("expected at most 128 POGEMA validation seeds (1000-1127)")
    out: dict[str, Any] = {}
    if pogema_seeds > 0:
        out["pogema_128"] = validate(model, [128], list(range(1000, 1000 + pogema_seeds)),
                                     rule=rule, deterministic=deterministic)[128]
    if warehouse_seeds > 0:
        out["warehouse_100"] = _warehouse_validation(
            model, 100, list(range(900, 900 + warehouse_seeds)), 512, rule, deterministic)
    out["score"] = (out.get("pogema_128", {}).get("csr", 0.0)
                    + out.get("warehouse_100", {}).get("success", 0.0))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mapf_env.rl.ship_model",
                                description="guide-imitation demonstrations on POGEMA draws, "
                                            "generated warehouses and MovingAI maps -> the "
                                            "candidate shipped model")
    p.add_argument("--out", required=True)
    p.add_argument("--dataset", default=None, help="teacher demos: load if present, else save")
    p.add_argument("--seed", type=int, default=MIN_TRAIN_SEED)
    p.add_argument("--episodes", type=int, default=8, help="teacher POGEMA episodes per count")
    p.add_argument("--warehouse-episodes", type=int, default=3,
                   help="teacher episodes per warehouse/MovingAI cell")
    p.add_argument("--sample-rate", type=float, default=0.5)
    p.add_argument("--warehouse-sample-rate", type=float, default=0.25)
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--fit-budget", type=float, default=100_000.0,
                   help="seconds of the first fit at most (refits: half); the default never "
                        "cuts an epoch, so the model does not depend on the machine's load")
    p.add_argument("--hidden", default="256,128")
    p.add_argument("--dagger-rounds", type=int, default=3)
    p.add_argument("--dagger-episodes", type=int, default=12, help="POGEMA, per count and round")
    p.add_argument("--dagger-warehouse-episodes", type=int, default=1)
    p.add_argument("--validate-pogema", type=int, default=128,
                   help="POGEMA validation draws 1000.. at 128 agents after each fit")
    p.add_argument("--validate-warehouse", type=int, default=4,
                   help="warehouse N=100 validation seeds 900.. after each fit")
    p.add_argument("--device", default="auto", help="torch device; auto: cuda when available")
    p.add_argument("--threads", type=int, default=1)
    return p


def main(argv: list[str] | None = None) -> int:
    from mapf_env.rl.dense_imitation import ScorerNet, _commit, fit

    args = _parser().parse_args(argv)
    start = time.perf_counter()
    torch.set_num_threads(int(args.threads))
    torch.manual_seed(args.seed)
    device = ("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" \
        else args.device
    log = lambda s: print(time.strftime("%H:%M:%S"), s, flush=True)  # noqa: E731
    if args.dataset and Path(args.dataset).is_file():
        data = DenseDataset.load(args.dataset)
        log(f"loaded {len(data)} teacher samples from {args.dataset}")
    else:
        parts = _record_all(args, log)
        data = DenseDataset.concatenate(parts)
        if args.dataset:
            data.save(args.dataset)
    teacher_samples, teacher_meta = len(data), [dict(data.meta)]
    radius = (data.windows.shape[-1] - 1) // 2
    channels = (*DENSE_CHANNELS, *GUIDE_CHANNELS)
    net = ScorerNet(data.windows[0].size, tuple(int(h) for h in args.hidden.split(",")))
    hist = fit(net, data, epochs=args.epochs, seed=args.seed, time_budget_s=args.fit_budget,
               device=device, log=log)
    scorer = net.export(radius, channels)
    out = Path(args.out)
    rounds: list[dict[str, Any]] = []

    def check(r: int, model: MLPScorer, fit_hist: list[dict[str, float]]) -> None:
        res = validate_round(model, args.validate_pogema, args.validate_warehouse)
        path = model.save(out.with_name(f"{out.stem}-r{r}.npz"))
        rounds.append({"round": r, "file": path.name, "samples": len(data), "fit": fit_hist,
                       "validation": res})
        log(f"validation r{r}: {res}")

    check(0, scorer, hist)
    for r in range(int(args.dagger_rounds)):
        parts = [data, *_record_all(args, log, learner=scorer, round_=r + 1)]
        data = DenseDataset.concatenate(parts)
        h = fit(net, data, epochs=max(1, args.epochs // 2), seed=args.seed + r + 1, lr=5e-4,
                time_budget_s=args.fit_budget / 2, device=device, log=log)
        scorer = net.export(radius, channels)
        check(r + 1, scorer, h)
    best = max(rounds, key=lambda row: (row["validation"]["score"], row["round"]))
    chosen = MLPScorer.load(out.with_name(best["file"]))
    card = {
        "name": "guide-imitation",
        "kind": "guide-imitation",
        "command": "python -m mapf_env.rl.ship_model " + " ".join(
            argv if argv is not None else sys.argv[1:]),
        "seed": args.seed, "commit": _commit(), "device": device,
        "wall_time_s": round(time.perf_counter() - start, 1),
        "teacher": "pibt:guide=true:guide_release=16",
        "data": {"teacher_samples": teacher_samples, "samples": len(data),
                 "pogema": f"raw marking, counts {list(POGEMA_COUNTS)}, draw seeds >= "
                           f"{MIN_TRAIN_SEED}",
                 "warehouses": [[s, list(c)] for s, c in WAREHOUSE_CELLS],
                 "teacher_meta": teacher_meta},
        "rounds": rounds, "chosen_round": best["round"],
        "selection": "highest validation score (POGEMA 128-agent CSR on draws 1000+ plus "
                     "warehouse N=100 success on generated even scenarios 900+), unshielded "
                     "with the rule below; the later round on ties",
        "shield": dict(SHIELD), "unshielded": dict(UNSHIELDED),
    }
    chosen.save(out, card)
    log(f"wrote {out} (round {best['round']}, {chosen.num_parameters} parameters, "
        f"{time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
