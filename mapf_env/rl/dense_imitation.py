"""Imitation at density: PBS demonstrations on warehouses, cloning, DAgger under the shield.

The pipeline that produces the shipped model (``mapf_env/data/models/learned-dense.npz``):

1. **Demonstrations** (:func:`record`): on each training map (:data:`TRAINING_MAPS`: generated
   warehouses of several sizes and MovingAI maps that are not evaluation scenarios), episodes
   of generated scenarios (MovingAI "random" rules, seeded; never a scenario file) are driven by
   ``ExpertPolicy("pbs", replan="on_deviation")``. Every step, each agent on the map gives one
   sample: its dense window (:mod:`mapf_env.envs.dense`), the moves its cell allows, and PBS's
   move. Idle samples (an agent on its goal that PBS keeps there, with no other agent's greedy
   next cell in its window) are kept with probability ``keep_idle`` only.
2. **Cloning** (:func:`fit`): cross-entropy of the masked scores on PBS's moves, Adam.
3. **DAgger** (:func:`record` with ``learner=``): the shielded learned policy drives; every
   ``label_every`` steps PBS plans from the state the learner reached (the env's current
   instance) and its first move per agent labels that state; the model is refit on all data.
   This aims the labels at the states the learner itself gets into, where cloning alone
   degrades (queues in one-cell aisles, head-on meetings).

Samples are stored as int8 windows (:mod:`mapf_env.rl.dense_data`). ``--init`` continues from
a saved model (more DAgger rounds on chosen cells, the card records the parent).

``python -m mapf_env.rl.dense_imitation --out PATH`` runs the whole pipeline with a time budget
(docs/rl.md gives the command of the shipped model).
"""

from __future__ import annotations

import argparse
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mapf_env.envs.dense import DENSE_CHANNELS, DenseObserver
from mapf_env.errors import DatasetError
from mapf_env.policies.learned import LearnedPolicy, MLPScorer
from mapf_env.rl.dense_cards import parent_entry, ship  # noqa: F401 (ship: public here)
from mapf_env.rl.dense_data import DenseDataset, moves_of, scales_of

#: (map spec, agent counts) of the training episodes: generated warehouses of several sizes,
#: and the evaluation map's layout with generated scenarios only (its scenario files and the
#: POGEMA instances are evaluation data and never used here).
TRAINING_MAPS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("warehouse:5-10-10-2-1", (80, 140, 200)),
    ("warehouse:6-8-6-2-1", (60, 120)),
    ("warehouse:10-20-10-2-1", (100, 200, 300, 450)),
    ("warehouse-10-20-10-2-2", (150, 300)),
    ("room-32-32-4", (60,)),
    ("random-32-32-10", (100,)),
)
#: Cells where PBS finds no plan within its limit (measured: 0 samples at 200 agents on
#: 5-10-10-2-1 and 300 on 10-20-10-2-1): anytime LaCAM labels them instead.
LACAM_CELLS: tuple[tuple[str, int], ...] = (
    ("warehouse:5-10-10-2-1", 200), ("warehouse:10-20-10-2-1", 300),
    ("warehouse:10-20-10-2-1", 450),
)


def expert_for(map_spec: str, num_agents: int) -> str:
    """``"lacam"`` for :data:`LACAM_CELLS`, else ``"pbs"``."""
    return "lacam" if (map_spec, num_agents) in LACAM_CELLS else "pbs"


def load_training_map(spec: str) -> Any:
    """``"warehouse:C-R-L-D-A"`` (generated) or a map name / path."""
    from mapf_env.maps import resolve_map, warehouse

    if spec.startswith("warehouse:"):
        return warehouse(spec.split(":", 1)[1])
    return resolve_map(spec)


def _plan_labels(planner: Any, env: Any, time_limit: float) -> np.ndarray | None:
    """PBS's first move per agent from the env's current state, None when it finds no plan."""
    base = env.unwrapped
    inst = base.instance()
    result = planner.solve(inst, time_limit=time_limit)
    if not result.solved:
        return None
    nxt = np.array([p[1] if len(p) > 1 else p[0] for p in result.paths], dtype=np.int64)
    return moves_of(base.grid.neighbors, inst.starts.astype(np.int64), nxt)


def record(map_spec: str, num_agents: int, episodes: int, *, seed: int, radius: int = 5,
           channels: tuple[str, ...] = DENSE_CHANNELS, learner: Any = None,
           label_every: int = 4, time_limit: float = 5.0, max_cycles: int = 512,
           keep_idle: float = 0.1, sample_rate: float = 1.0, max_samples: int | None = None,
           deadline: float | None = None, expert: str = "pbs") -> DenseDataset:
    """Samples from ``episodes`` episodes of ``num_agents`` agents on ``map_spec``.

    ``expert``: ``"pbs"``, or ``"lacam"`` (anytime: the best plan found within ``time_limit``).
    Without ``learner``: PBS drives (``replan="on_deviation"``) and labels every step. With a
    ``learner`` (any policy, e.g. the shielded learned one): the learner drives and PBS labels
    every ``label_every``-th step from the learner's state (DAgger). Episode ``k`` is the
    generated scenario ``env.reset(seed=seed + k)``. Each sample is kept with probability
    ``sample_rate`` (consecutive steps are alike; fewer samples from more episodes); recording
    stops after the episode in which ``max_samples`` were kept, or after the step during which
    ``deadline`` (perf_counter time) passed.
    """
    import mapf_env
    from mapf_env.planners import make_planner
    from mapf_env.policies.base import reset_policy
    from mapf_env.policies.expert import ExpertPolicy

    grid = load_training_map(map_spec)
    env = mapf_env.parallel_env(grid, None, num_agents=num_agents, max_cycles=max_cycles,
                                observations=False)
    observer = DenseObserver(grid, radius, channels)
    scale = scales_of(tuple(channels), radius)
    nxt_slot = channels.index("neighbour_next") if "neighbour_next" in channels else -1
    rng = np.random.default_rng(seed)
    options: dict[str, Any] = {"anytime": True} if expert == "lacam" else {}
    planner = make_planner(expert, **options)
    chunks: dict[str, list[np.ndarray]] = {"w": [], "a": [], "m": []}
    stats = {"episodes": 0, "solved": 0, "labelled_steps": 0, "failed_labels": 0}
    neighbors = grid.neighbors
    kept = 0
    for k in range(int(episodes)):
        obs, _ = env.reset(seed=int(seed) + k)
        observer.reset()
        driver = learner if learner is not None else ExpertPolicy(
            expert, replan="on_deviation", time_limit=time_limit, **options)
        reset_policy(driver, env, seed=int(seed) + k)
        base = env.unwrapped
        t = 0
        while env.agents:
            if deadline is not None and time.perf_counter() > deadline:
                break
            agents = list(env.agents)
            rows = np.array([base.agent_index(a) for a in agents], dtype=np.int64)
            pos, goals = base.positions, base.goals
            windows = observer.observe(pos, goals, base.present, rows=rows, step=base.num_steps)
            if learner is None:
                actions = driver.act(env, obs)
                failed = bool(driver.last_info is not None and driver.last_info.failure)
                labels = None if failed else np.array([actions[a] for a in agents])
            else:
                labels = _plan_labels(planner, env, time_limit) if t % label_every == 0 else None
                if t % label_every == 0:
                    stats["failed_labels"] += labels is None
                actions = driver.act(env, obs)
            if labels is not None:
                stats["labelled_steps"] += 1
                at_goal = pos[rows] == goals[rows]
                idle = at_goal & (labels == 0)
                if nxt_slot >= 0:
                    idle &= windows[:, nxt_slot].reshape(len(rows), -1).max(axis=1) == 0
                keep = (~idle | (rng.random(len(rows)) < keep_idle)) & \
                    (rng.random(len(rows)) < sample_rate)
                chunks["w"].append(np.rint(windows[keep] * scale.reshape(1, -1, 1, 1))
                                   .astype(np.int8))
                chunks["a"].append(labels[keep].astype(np.int8))
                mask = neighbors[pos[rows[keep]]] >= 0
                mask[:, 0] = True
                chunks["m"].append(mask)
                kept += int(keep.sum())
            obs, _r, term, _tr, _i = env.step(actions)
            t += 1
        stats["episodes"] += 1
        stats["solved"] += bool(base.at_goal.all())
        if deadline is not None and time.perf_counter() > deadline:
            break
        if max_samples is not None and kept >= max_samples:
            break
    env.close()
    size = 2 * radius + 1
    if not chunks["a"]:
        return DenseDataset(np.zeros((0, len(channels), size, size), np.int8),
                            np.zeros(0, np.int8), np.zeros((0, 5), bool), scale,
                            {"map": map_spec, "agents": num_agents, **stats})
    return DenseDataset(np.concatenate(chunks["w"]), np.concatenate(chunks["a"]),
                        np.concatenate(chunks["m"]), scale,
                        {"map": map_spec, "agents": num_agents, "seed": seed, "expert": expert,
                         "learner": None if learner is None else str(learner.name), **stats})


class ScorerNet(nn.Module):
    """The torch twin of :class:`MLPScorer` (the same layers; :meth:`export` converts)."""

    def __init__(self, inputs: int, hidden: tuple[int, ...] = (128, 128)) -> None:
        super().__init__()
        sizes = [inputs, *hidden, 5]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x.flatten(1)
        for k, layer in enumerate(self.layers):
            h = layer(h)
            if k < len(self.layers) - 1:
                h = F.relu(h)
        return h

    @classmethod
    def from_scorer(cls, scorer: MLPScorer) -> ScorerNet:
        """The torch twin of a saved model (``--init``: training continues from its weights)."""
        sizes = [w.shape[1] for w, _ in scorer.layers[:-1]]
        net = cls(scorer.layers[0][0].shape[0], tuple(sizes))
        with torch.no_grad():
            for lay, (w, b) in zip(net.layers, scorer.layers, strict=True):
                assert isinstance(lay, nn.Linear)
                lay.weight.copy_(torch.as_tensor(w.T))
                lay.bias.copy_(torch.as_tensor(b))
        return net

    def export(self, radius: int, channels: tuple[str, ...]) -> MLPScorer:
        layers = [(lay.weight.detach().cpu().numpy().T.copy(), lay.bias.detach().cpu().numpy().copy())
                  for lay in self.layers if isinstance(lay, nn.Linear)]
        return MLPScorer(layers, radius, channels)


def fit(net: ScorerNet, data: DenseDataset, *, epochs: int = 4, batch_size: int = 1024,
        lr: float = 1e-3, seed: int = 0, time_budget_s: float | None = None,
        device: str = "cpu", log: Any = None) -> list[dict[str, float]]:
    """Cross-entropy of the masked scores on the expert's moves (Adam); returns per-epoch
    ``{"epoch", "loss", "accuracy", "seconds"}``."""
    if len(data) == 0:
        raise DatasetError("expected a non-empty dense dataset, found 0 samples")
    net.to(device).train()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    gen = np.random.default_rng(seed)
    scale = torch.as_tensor(1.0 / data.scale.reshape(1, -1, 1, 1), device=device)
    history = []
    start = time.perf_counter()
    m = len(data)
    for epoch in range(int(epochs)):
        t0 = time.perf_counter()
        order = gen.permutation(m)
        tot = acc = seen = 0.0
        stop = False
        for b in range(0, m, batch_size):
            idx = np.sort(order[b:b + batch_size])
            x = torch.as_tensor(data.windows[idx], device=device).float() * scale
            y = torch.as_tensor(data.actions[idx].astype(np.int64), device=device)
            mask = torch.as_tensor(data.masks[idx], device=device)
            logits = net(x).masked_fill(~mask, -1e8)
            loss = F.cross_entropy(logits, y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += loss.item() * len(idx)
            acc += (logits.argmax(1) == y).float().sum().item()
            seen += len(idx)
            if time_budget_s is not None and time.perf_counter() - start > time_budget_s:
                stop = True
                break
        row = {"epoch": epoch, "loss": tot / seen, "accuracy": acc / seen,
               "seconds": time.perf_counter() - t0, "samples": int(seen)}
        history.append(row)
        if log is not None:
            log(f"fit epoch {epoch}: loss {row['loss']:.4f} acc {row['accuracy']:.3f} "
                f"({row['seconds']:.0f} s, {int(seen)} samples)")
        if stop:
            break
    net.eval()
    return history


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def shielded(scorer: MLPScorer, **options: Any) -> Any:
    """The shielded learned policy of ``scorer`` (the DAgger driver)."""
    from mapf_env.policies.shield import ShieldedPolicy

    return ShieldedPolicy(LearnedPolicy(scorer), **options)


def run_pipeline(out: str | Path, *, budget_s: float = 2400.0, demo_fraction: float = 0.35,
                 fit_fraction: float = 0.2, dagger_rounds: int = 3, radius: int = 4,
                 channels: tuple[str, ...] = DENSE_CHANNELS, hidden: tuple[int, ...] = (128, 128),
                 maps: tuple[tuple[str, tuple[int, ...]], ...] = TRAINING_MAPS,
                 episodes_per_cell: int = 12, samples_per_cell: int = 60_000,
                 sample_rate: float = 0.35, heuristic_weight: float = 3.0,
                 fallback_after: int = 8, team_fallback_after: int = 0, seed: int = 0,
                 device: str = "auto", dataset: str | Path | None = None,
                 record_only: bool = False, command: str = "", log: Any = print,
                 init: str | Path | None = None,
                 dagger_maps: tuple[tuple[str, tuple[int, ...]], ...] | None = None,
                 dagger_episodes: int = 1, label_every: int = 8
                 ) -> tuple[MLPScorer | None, dict[str, Any]]:
    """Record, clone, DAgger; write the model and its card to ``out``; return both.

    Time is split: at most ``demo_fraction`` of ``budget_s`` for the demonstrations (each
    training cell, a map and an agent count, gets ``episodes_per_cell`` episodes or
    ``samples_per_cell`` samples, whichever comes first), ``fit_fraction`` for the first fit,
    the rest shared by the DAgger rounds (half labelling, half refitting). DAgger's driver is the
    shielded learned policy with ``heuristic_weight`` and ``fallback_after`` (the shipped
    setting, with ``team_fallback_after``).
    ``dataset``: the demonstrations are loaded from there when the file exists, else recorded
    and saved there (``record_only`` stops after that).
    ``init``: a saved model (``.npz``) to continue from: its weights start the net, the first
    fit is skipped (its share of the budget goes to DAgger), and the card records the parent
    model's sha256 and command. ``dagger_maps`` (default ``maps``): the cells DAgger labels,
    ``dagger_episodes`` learner episodes per cell and round, PBS labelling every
    ``label_every``-th step.
    """
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    torch.manual_seed(seed)
    t_start = time.perf_counter()
    commit = _commit()  # the code the run starts from
    cells = [(m, n) for m, counts in maps for n in counts]
    parts: list[DenseDataset] = []
    if dataset is not None and Path(dataset).is_file():
        parts.append(DenseDataset.load(dataset))
        log(f"loaded {len(parts[0])} samples from {dataset}")
    else:
        deadline = t_start + demo_fraction * budget_s
        per_cell = demo_fraction * budget_s / len(cells)
        for c, (m, n) in enumerate(cells):
            cell_deadline = min(deadline, time.perf_counter() + per_cell)
            part = record(m, n, episodes_per_cell, seed=seed + 1000 * c, radius=radius,
                          channels=channels, deadline=cell_deadline, sample_rate=sample_rate,
                          max_samples=samples_per_cell, expert=expert_for(m, n))
            log(f"demos {m} N={n}: {len(part)} samples, {part.meta}")
            parts.append(part)
        if dataset is not None:
            DenseDataset.concatenate(parts).save(dataset)
            log(f"saved {sum(len(p) for p in parts)} samples to {dataset}")
    if record_only:
        return None, {}
    data = DenseDataset.concatenate(parts)
    size = 2 * radius + 1
    parent: dict[str, Any] | None = None
    history: list[dict[str, float]] = []
    if init is not None:
        scorer = MLPScorer.load(init)
        if scorer.radius != radius or scorer.channels != tuple(channels):
            raise DatasetError(f"{init}: expected a model of radius {radius} and channels "
                               f"{list(channels)}, found {scorer.radius} and "
                               f"{list(scorer.channels)}")
        net = ScorerNet.from_scorer(scorer)
        parent = parent_entry(init)
        log(f"continuing from {init} ({scorer.num_parameters} parameters)")
    else:
        net = ScorerNet(len(channels) * size * size, tuple(hidden))
        history = fit(net, data, epochs=100, seed=seed, time_budget_s=fit_fraction * budget_s,
                      device=device, log=log)
        scorer = net.export(radius, channels)
    dagger = []
    dagger_cells = cells if dagger_maps is None else [
        (m, n) for m, counts in dagger_maps for n in counts]
    remaining = budget_s - (time.perf_counter() - t_start)
    for r in range(int(dagger_rounds)):
        round_budget = remaining / max(1, dagger_rounds)
        label_deadline = time.perf_counter() + round_budget / 2
        new = []
        for c, (m, n) in enumerate(dagger_cells):
            if time.perf_counter() > label_deadline:
                break
            cell_deadline = min(label_deadline,
                                time.perf_counter() + round_budget / 2 / len(dagger_cells))
            part = record(m, n, dagger_episodes, seed=seed + 100_000 * (r + 1) + 100 * c,
                          radius=radius, channels=channels, label_every=label_every,
                          expert=expert_for(m, n),
                          learner=shielded(scorer, heuristic_weight=heuristic_weight,
                                           fallback_after=fallback_after,
                                           team_fallback_after=team_fallback_after),
                          deadline=cell_deadline)
            log(f"dagger {r} {m} N={n}: {len(part)} samples, {part.meta}")
            new.append(part)
        parts.extend(p for p in new if len(p))
        data = DenseDataset.concatenate(parts)
        fit_s = max(min(10.0, budget_s / 20), label_deadline + round_budget / 2 - time.perf_counter())
        hist = fit(net, data, epochs=100, seed=seed + r + 1, time_budget_s=fit_s, lr=5e-4,
                   device=device, log=log)
        scorer = net.export(radius, channels)
        dagger.append({"round": r, "samples": len(data), "new": [p.meta for p in new],
                       "fit": hist})
    card = {
        "name": "learned-dense",
        "command": command,
        "seed": seed,
        "commit": commit,
        "device": device,
        "wall_time_s": round(time.perf_counter() - t_start, 1),
        "observation": {"kind": "dense", "radius": radius, "channels": list(channels)},
        "training_maps": [{"map": m, "agents": list(c)} for m, c in maps],
        "data": {"expert": "pbs", "samples": len(data), "scenarios": "generated (MovingAI "
                 "'random' rules, seeded); no scenario file and no POGEMA instance",
                 "parts": [p.meta for p in parts]},
        "fit": history,
        "dagger": dagger,
        **({"parent": parent} if parent is not None else {}),
        "shield": {"kind": "pibt", "swap": True, "heuristic_weight": heuristic_weight,
                   "fallback_after": fallback_after,
                   "team_fallback_after": team_fallback_after},
        "results": {},
    }
    scorer.save(out, card)
    log(f"wrote {out} ({scorer.num_parameters} parameters) in {card['wall_time_s']} s")
    return scorer, card


def parse_cells(text: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """``"warehouse:10-20-10-2-1=100,200;room-32-32-4=60"`` -> ``((map, (counts)), ...)``."""
    cells = []
    for part in filter(None, (p.strip() for p in text.split(";"))):
        spec, sep, counts = part.rpartition("=")
        if not sep or not spec:
            raise DatasetError(f"expected MAP=N[,N...] in --dagger-maps, found {part!r}")
        cells.append((spec, tuple(int(c) for c in counts.split(","))))
    return tuple(cells)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mapf_env.rl.dense_imitation",
                                description="PBS demonstrations on warehouses -> cloning -> "
                                            "DAgger under the shield -> a learned-dense model")
    p.add_argument("--out", required=True, help="model path (.npz; the card goes beside it)")
    p.add_argument("--budget", type=float, default=2400.0, help="seconds in all (default 2400)")
    p.add_argument("--dagger-rounds", type=int, default=3)
    p.add_argument("--episodes-per-cell", type=int, default=12)
    p.add_argument("--samples-per-cell", type=int, default=60_000)
    p.add_argument("--sample-rate", type=float, default=0.35)
    p.add_argument("--heuristic-weight", type=float, default=3.0,
                   help="the shield's distance weight (DAgger's driver and the card)")
    p.add_argument("--fallback-after", type=int, default=8,
                   help="the shield's no-progress fallback (DAgger's driver and the card)")
    p.add_argument("--team-fallback-after", type=int, default=4,
                   help="the shield's team fallback (DAgger's driver and the card)")
    p.add_argument("--init", default=None,
                   help="continue from this model's weights (skips the first fit)")
    p.add_argument("--dagger-maps", default=None,
                   help="DAgger's cells, 'MAP=N,N;MAP=N' (default: the training maps)")
    p.add_argument("--dagger-episodes", type=int, default=1,
                   help="learner episodes per DAgger cell and round (default 1)")
    p.add_argument("--label-every", type=int, default=8,
                   help="DAgger: PBS labels every k-th step of the learner (default 8)")
    p.add_argument("--record-only", action="store_true",
                   help="record the demonstrations into --dataset and stop")
    p.add_argument("--radius", type=int, default=4)
    p.add_argument("--channels", default=",".join(DENSE_CHANNELS))
    p.add_argument("--hidden", default="128,128")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto")
    p.add_argument("--dataset", default=None, help="demonstrations .npz: load if present, "
                                                    "else record and save there")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(int(args.threads))
    command = "python -m mapf_env.rl.dense_imitation " + " ".join(
        argv if argv is not None else __import__("sys").argv[1:])
    run_pipeline(args.out, budget_s=args.budget, dagger_rounds=args.dagger_rounds,
                 radius=args.radius, channels=tuple(args.channels.split(",")),
                 hidden=tuple(int(h) for h in args.hidden.split(",")),
                 episodes_per_cell=args.episodes_per_cell,
                 samples_per_cell=args.samples_per_cell, sample_rate=args.sample_rate,
                 heuristic_weight=args.heuristic_weight, fallback_after=args.fallback_after,
                 team_fallback_after=args.team_fallback_after, init=args.init,
                 dagger_maps=parse_cells(args.dagger_maps) if args.dagger_maps else None,
                 dagger_episodes=args.dagger_episodes, label_every=args.label_every,
                 seed=args.seed, device=args.device,
                 dataset=args.dataset, record_only=args.record_only, command=command,
                 log=lambda s: print(time.strftime("%H:%M:%S"), s, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
