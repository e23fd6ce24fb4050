"""Imitation of the guided PIBT shield on generated POGEMA instances (an experiment, issue 11).

Teacher: ``pibt:guide=true:guide_release=16`` (:class:`~mapf_env.policies.guide.GuidePIBTPolicy`)
drives one-shot episodes (128 steps) of POGEMA 1.4.0's draws on the raw-data marking (the one
the shared instance file follows) with draw seeds ``seed0 + k``; ``seed0`` must be >= 2000, so
that neither the evaluation draws (the shared file, seeds 0-127) nor the validation draws
(1000-1127) are seen. Every step each agent on the map gives one sample: its dense window plus
the guide channels (:func:`mapf_env.policies.guide_imitation.observe_features`, computed from the
teacher's own guide paths and priorities) and the teacher's move. Agents idle on their goals
with no guide intention in their window are kept with probability ``keep_idle``.

Training reuses :func:`mapf_env.rl.dense_imitation.fit` (masked cross-entropy, Adam) on
:class:`~mapf_env.rl.dense_data.DenseDataset` (int8 windows); validation runs the student
unshielded on the validation draws (``--validate-seeds``, default 1000-1127; ``--sample``:
the student samples its moves, as ``learned:shield=none:model=PATH:rule=yield:deterministic=false``
runs it, both while it drives DAgger and in validation).

    python -m mapf_env.rl.guide_imitation --out runs/guideimit/model.npz \\
        --dataset runs/guideimit/demos.npz --agents 64,96,128,160,192 --episodes 8 --seed 2000

The session-6 candidate (``runs/guideimit3/model-r3.npz``, reproduced bit for bit, 28.5 min on
this 2-core machine at load 3-4)::

    python -m mapf_env.rl.guide_imitation --out runs/s6/repro/model.npz \\
        --dataset runs/s6/repro/demos.npz --agents 64,96,128,160,192 --episodes 60 --epochs 6 \\
        --fit-budget 100000 --dagger-rounds 3 --dagger-episodes 20 --validate-agents 128 \\
        --validate-seeds 1000-1127 --validate-sample --rule yield --hidden 512,256 --seed 2000
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mapf_env.envs.dense import DENSE_CHANNELS
from mapf_env.errors import DatasetError
from mapf_env.policies.guide_imitation import GuideImitationPolicy
from mapf_env.policies.learned import GUIDE_CHANNELS
from mapf_env.rl.dense_data import DenseDataset, scales_of

#: The first draw seed training may use (evaluation 0-127, validation 1000-1127 are below).
MIN_TRAIN_SEED = 2000


def pogema_dir() -> Path:
    """``$MAPF_ENV_DATA/../pogema-warehouse`` (the shared POGEMA files)."""
    data = os.environ.get("MAPF_ENV_DATA", str(Path(__file__).resolve().parents[2] / ".." /
                                               "shared" / "movingai"))
    return Path(data).parent / "pogema-warehouse"


def pogema_draw(num_agents: int, seed: int, layout: str = "raw") -> Any:
    """The one-shot :class:`~mapf_env.core.instance.Instance` of POGEMA 1.4.0's draw ``seed``
    on the raw-data marking (``layout="raw"``) or the experiment marking."""
    from mapf_env.maps.pogema import experiment_layout, parse_pogema_map, pogema_one_shot

    text = (pogema_dir() / "wfi_warehouse.pogema.txt").read_text()
    pmap = parse_pogema_map(experiment_layout(text) if layout == "experiment" else text,
                            name="wfi_warehouse")
    return pogema_one_shot(pmap, num_agents, seed)


def one_shot_env(inst: Any, max_cycles: int = 128) -> Any:
    """An env for one-shot episodes of ``inst`` (reset it with ``options={"instance": inst}``)."""
    import mapf_env

    return mapf_env.parallel_env(inst.grid, None, num_agents=len(inst.starts),
                                 max_cycles=max_cycles, observations=False)


def record(num_agents: int, episodes: int, *, seed: int, radius: int = 4,
           sample_rate: float = 0.5, keep_idle: float = 0.1, learner: Any = None,
           rule: str = "none", instances: list[Any] | None = None,
           deterministic: bool = True) -> DenseDataset:
    """Samples of ``episodes`` episodes at ``num_agents`` (draw seeds ``seed + k``;
    ``instances`` overrides the draws, for tests on small maps). Without ``learner`` the
    teacher drives; with a learner model (DAgger) the unshielded student drives and the
    teacher labels the states it reaches (:class:`GuideImitationPolicy` ``label=True``; the
    student's ``rule``, argmax or, ``deterministic=False``, sampled moves)."""
    from mapf_env.policies.base import reset_policy

    if instances is None and seed < MIN_TRAIN_SEED:
        raise DatasetError(f"expected training draw seeds >= {MIN_TRAIN_SEED} (evaluation and "
                           f"validation draws lie below), found {seed}")
    channels = (*DENSE_CHANNELS, *GUIDE_CHANNELS)
    scale = scales_of(channels, radius)
    rng = np.random.default_rng(seed)
    chunks: dict[str, list[np.ndarray]] = {"w": [], "a": [], "m": []}
    solved = 0
    count = len(instances) if instances is not None else int(episodes)
    guide_slot = len(DENSE_CHANNELS) + 1
    for k in range(count):
        inst = instances[k] if instances is not None else pogema_draw(num_agents, seed + k)
        env = one_shot_env(inst)
        obs, _ = env.reset(seed=seed + k, options={"instance": inst})
        driver = GuideImitationPolicy(learner, label=True, radius=radius, seed=seed + k,
                                      rule=rule, deterministic=deterministic)
        reset_policy(driver, env, seed=seed + k)
        base = env.unwrapped
        neighbors = inst.grid.neighbors
        while env.agents:
            actions = driver.act(env, obs)
            x, labels = driver.last_features, driver.last_labels
            assert x is not None and labels is not None
            cells, goals = driver.last_cells, driver.last_goals
            idle = (cells == goals) & (labels == 0) & \
                (x[:, guide_slot].reshape(len(labels), -1).max(axis=1) <= 0)
            keep = (~idle | (rng.random(len(labels)) < keep_idle)) & \
                (rng.random(len(labels)) < sample_rate)
            chunks["w"].append(np.rint(x[keep] * scale.reshape(1, -1, 1, 1)).astype(np.int8))
            chunks["a"].append(labels[keep].astype(np.int8))
            mask = neighbors[cells[keep]] >= 0
            mask[:, 0] = True
            chunks["m"].append(mask)
            obs, *_ = env.step(actions)
        solved += bool(base.at_goal.all())
        env.close()
    return DenseDataset(np.concatenate(chunks["w"]), np.concatenate(chunks["a"]),
                        np.concatenate(chunks["m"]), scale,
                        {"teacher": "pibt:guide=true:guide_release=16", "agents": num_agents,
                         "episodes": count, "seed": seed, "solved": solved,
                         "driver": "teacher" if learner is None else "student (DAgger)",
                         "marking": "raw (shared-file)"})


def validate(model: Any, agents: list[int], seeds: list[int], *, rule: str = "none",
             deterministic: bool = True, layout: str = "raw") -> dict[int, dict[str, float]]:
    """CSR / ISR of the unshielded student on the draws ``seeds`` (validation: 1000+k)."""
    from mapf_env.evaluation import run_episode

    out = {}
    for n in agents:
        succ, isr = [], []
        for s in seeds:
            inst = pogema_draw(n, s, layout)
            env = one_shot_env(inst)
            pol = GuideImitationPolicy(model, rule=rule, deterministic=deterministic, seed=s)
            rec = run_episode(env, pol, seed=s, options={"instance": inst})
            succ.append(bool(rec.success))
            isr.append(float(np.mean(env.unwrapped.at_goal)))
            env.close()
        out[n] = {"csr": float(np.mean(succ)), "isr": float(np.mean(isr)), "episodes": len(seeds)}
    return out


def main(argv: list[str] | None = None) -> int:
    from mapf_env.rl.dense_imitation import ScorerNet, _commit, fit

    p = argparse.ArgumentParser(prog="python -m mapf_env.rl.guide_imitation",
                                description="guided-PIBT demonstrations on generated POGEMA draws "
                                            "-> an unshielded guide-imitation model")
    p.add_argument("--out", required=True)
    p.add_argument("--dataset", default=None, help="load if present, else record and save")
    p.add_argument("--agents", default="64,96,128,160,192")
    p.add_argument("--episodes", type=int, default=8, help="teacher episodes per agent count")
    p.add_argument("--seed", type=int, default=MIN_TRAIN_SEED)
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--fit-budget", type=float, default=600.0, help="seconds of fitting at most")
    p.add_argument("--hidden", default="256,128")
    p.add_argument("--dagger-rounds", type=int, default=0,
                   help="rounds of: the unshielded student drives, the teacher labels, refit")
    p.add_argument("--rule", default="none", choices=("none", "yield"),
                   help="the student's rule while it drives DAgger and in validation")
    p.add_argument("--dagger-episodes", type=int, default=20, help="per agent count and round")
    p.add_argument("--validate-agents", default="",
                   help="after each round, the unshielded CSR on the validation draws "
                        "(--validate-seeds, raw marking) at these counts; each round's model "
                        "saved as OUT-rK.npz")
    p.add_argument("--validate-seeds", default="1000-1127",
                   help="validation draw seeds A-B (inside 1000-1127)")
    p.add_argument("--sample", action="store_true",
                   help="the student samples its moves (temperature 1) while it drives DAgger "
                        "and in validation, instead of its argmax")
    p.add_argument("--validate-sample", action="store_true",
                   help="validation only: the student samples its moves (DAgger unchanged)")
    p.add_argument("--record-only", action="store_true")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    lo, _, hi = args.validate_seeds.partition("-")
    vseeds = list(range(int(lo), int(hi or lo) + 1))
    if not vseeds or vseeds[0] < 1000 or vseeds[-1] > 1127:
        p.error(f"expected validation seeds inside 1000-1127, found {args.validate_seeds}")
    torch.set_num_threads(int(args.threads))
    torch.manual_seed(args.seed)
    counts = [int(c) for c in args.agents.split(",")]
    log = lambda s: print(time.strftime("%H:%M:%S"), s, flush=True)  # noqa: E731
    if args.dataset and Path(args.dataset).is_file():
        data = DenseDataset.load(args.dataset)
    else:
        parts = []
        for c, n in enumerate(counts):
            part = record(n, args.episodes, seed=args.seed + 1000 * c)
            log(f"demos N={n}: {len(part)} samples {part.meta}")
            parts.append(part)
        data = DenseDataset.concatenate(parts)
        if args.dataset:
            data.save(args.dataset)
    if args.record_only:
        return 0
    radius = (data.windows.shape[-1] - 1) // 2
    channels = (*DENSE_CHANNELS, *GUIDE_CHANNELS)
    net = ScorerNet(data.windows[0].size, tuple(int(h) for h in args.hidden.split(",")))
    hist = fit(net, data, epochs=args.epochs, seed=args.seed, time_budget_s=args.fit_budget,
               log=log)
    scorer = net.export(radius, channels)
    checks = [int(c) for c in args.validate_agents.split(",") if c]

    def check(tag: str, model: Any) -> dict[int, dict[str, float]]:
        if not checks:
            return {}
        res = validate(model, checks, vseeds, rule=args.rule,
                       deterministic=not (args.sample or args.validate_sample))
        model.save(Path(args.out).with_name(f"{Path(args.out).stem}-{tag}.npz"))
        log(f"validation {tag}: " + ", ".join(f"N={n} CSR {v['csr']:.3f} of {v['episodes']} "
                                              f"ISR {v['isr']:.4f}"
                                              for n, v in res.items()))
        return res

    validation = {"r0": check("r0", scorer)}
    dagger = []
    for r in range(int(args.dagger_rounds)):
        parts = [data]
        for c, n in enumerate(counts):
            part = record(n, args.dagger_episodes, learner=scorer, rule=args.rule,
                          deterministic=not args.sample,
                          seed=args.seed + 100_000 * (r + 1) + 1000 * c)
            log(f"dagger {r} N={n}: {len(part)} samples {part.meta}")
            parts.append(part)
        data = DenseDataset.concatenate(parts)
        h = fit(net, data, epochs=max(1, args.epochs // 2), seed=args.seed + r + 1, lr=5e-4,
                time_budget_s=args.fit_budget / 2, log=log)
        scorer = net.export(radius, channels)
        dagger.append({"round": r, "samples": len(data), "new": [p.meta for p in parts[1:]],
                       "fit": h})
        validation[f"r{r + 1}"] = check(f"r{r + 1}", scorer)
    card = {"name": "guide-imitation (experiment)", "command": "python -m mapf_env.rl."
            "guide_imitation " + " ".join(argv if argv is not None else
                                         __import__("sys").argv[1:]),
            "seed": args.seed, "commit": _commit(), "samples": len(data), "data": data.meta,
            "fit": hist, "dagger": dagger, "validation": validation, "teacher": "pibt:guide=true:guide_release=16"}
    scorer.save(args.out, card)
    log(f"wrote {args.out} ({scorer.num_parameters} parameters)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
