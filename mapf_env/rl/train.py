"""Training entry point behind ``mapf-env train``: PPO, MaskablePPO, behaviour cloning, BC + PPO.

:func:`train` builds the vectorised env (:func:`mapf_env.rl.make_vec_env`: ``num_envs`` batched
envs, one SB3 row per agent, parameter sharing), the model (:class:`~mapf_env.rl.networks.MAPFWindowCNN`
features, separate policy and value heads), and runs the chosen algorithm:

* ``ppo``: SB3 ``PPO`` from scratch for ``steps`` agent-steps (``total_timesteps``);
* ``maskable-ppo``: sb3-contrib ``MaskablePPO`` (moves into walls masked out) from scratch;
* ``bc``: record ``demo_steps`` agent-steps of PBS demonstrations (or load ``dataset``), clone
  them into a ``PPO`` model's policy, then ``dagger_rounds`` DAgger rounds (the cloned policy,
  sampling at ``temperature``, drives ``dagger_episodes`` episodes; PBS labels every state it
  reaches; the aggregate is cloned again for ``dagger_epochs``). No environment reward is used;
  ``steps`` is ignored;
* ``bc+ppo``: ``bc``, then PPO fine-tuning of the cloned policy for ``steps`` agent-steps.

Every model is a ``PPO`` / ``MaskablePPO`` zip that :class:`mapf_env.rl.SB3Policy` loads
(``bc+ppo`` also saves the cloned policy before fine-tuning as ``<save_path stem>_bc.zip``). With
``time_budget_s`` the whole run (recording, cloning and PPO) stops once that many seconds of
training have passed. With ``eval_instances`` the policy (sampling at ``temperature`` unless
``eval_deterministic``) is evaluated on them every
``eval_every_s`` seconds of training (evaluation time is excluded from the training clock); the
points form the success-vs-training-time curve (:attr:`TrainResult.curve`, also written as
``curve.csv`` into ``log_dir``). SB3's logger writes CSV (``progress.csv``) into ``log_dir`` and
TensorBoard event files when the ``tensorboard`` package is installed (the ``tensorboard`` extra):
PPO's own ``rollout/*`` and ``train/*`` scalars (step = agent-steps), every held-out evaluation as
``eval/success_rate``, ``eval/mean_soc_solved``, ``eval/timesteps`` (step = seconds of training,
the curve's x axis, since PPO's agent-steps stay 0 while cloning), and every cloning epoch as
``bc/*`` or ``dagger/*`` (``loss``, ``action_loss``, ``value_loss``, ``accuracy``; step = epochs
so far). ``device="auto"`` uses CUDA when available.
"""

from __future__ import annotations

import csv
import importlib.util
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from mapf_env.errors import MapfEnvError
from mapf_env.rl.algos import ALGOS
from mapf_env.rl.heldout import evaluate_instances, summarise
from mapf_env.rl.networks import default_policy_kwargs
from mapf_env.rl.policy import SB3Policy
from mapf_env.rl.vec_env import make_vec_env


@dataclass
class TrainConfig:
    """Arguments of :func:`train` (see the module docstring; defaults suit 2 CPU cores)."""

    algo: str = "bc+ppo"
    map: Any = "random-32-32-10"
    scen: Any = None
    num_agents: int = 16
    steps: int = 200_000
    num_envs: int = 8
    max_cycles: int = 256
    obs_radius: int = 5
    seed: int = 0
    device: str = "auto"
    # PPO
    n_steps: int = 64
    batch_size: int = 1024
    n_epochs: int = 4
    learning_rate: float = 3e-4
    ent_coef: float = 0.01
    gamma: float = 0.99
    clip_range: float = 0.2
    # imitation
    demo_steps: int = 100_000
    demo_noise: float = 0.1
    dataset: str | None = None
    bc_epochs: int = 10
    bc_batch_size: int = 512
    bc_learning_rate: float = 1e-3
    expert: str = "pbs"
    dagger_rounds: int = 4
    dagger_episodes: int = 30
    dagger_epochs: int = 1
    dagger_max_cycles: int = 128
    # bookkeeping
    time_budget_s: float | None = None
    eval_every_s: float = 120.0
    eval_deterministic: bool = False
    temperature: float = 1.0
    log_dir: str | None = None
    save_path: str | None = None
    progress: bool = True
    verbose: int = 0
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise MapfEnvError(f"expected algo in {list(ALGOS)}, found {self.algo!r}")
        for name in ("steps", "num_envs", "num_agents", "n_steps", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < (0 if name == "steps" else 1):
                raise MapfEnvError(f"expected {name} as a positive integer, found {value!r}")


@dataclass
class CurvePoint:
    """One evaluation during training."""

    phase: str
    train_time_s: float
    timesteps: int
    success_rate: float
    mean_soc_solved: float
    instances: int


@dataclass
class TrainResult:
    model: Any
    config: TrainConfig
    curve: list[CurvePoint] = field(default_factory=list)
    bc_history: list[Any] = field(default_factory=list)
    train_time_s: float = 0.0
    timesteps: int = 0
    save_path: Path | None = None
    demo_summary: dict[str, Any] = field(default_factory=dict)
    dagger_rounds: list[dict[str, Any]] = field(default_factory=list)


class _Clock:
    """Training time with evaluation pauses taken out, plus the curve it produces."""

    def __init__(self, cfg: TrainConfig, instances: list | None) -> None:
        self.cfg = cfg
        self.instances = instances or []
        self.start = time.perf_counter()
        self.paused = 0.0
        self.last_eval = -float("inf")
        self.curve: list[CurvePoint] = []

    def elapsed(self) -> float:
        return time.perf_counter() - self.start - self.paused

    def over_budget(self) -> bool:
        return self.cfg.time_budget_s is not None and self.elapsed() >= self.cfg.time_budget_s

    def maybe_evaluate(self, model: Any, phase: str, timesteps: int, force: bool = False) -> None:
        if not self.instances:
            return
        now = self.elapsed()
        if not force and now - self.last_eval < self.cfg.eval_every_s:
            return
        t0 = time.perf_counter()
        policy = SB3Policy(model, deterministic=self.cfg.eval_deterministic,
                           temperature=self.cfg.temperature)
        stats = summarise(evaluate_instances(policy, self.instances,
                                             max_cycles=self.cfg.max_cycles,
                                             obs_radius=self.cfg.obs_radius))
        self.curve.append(CurvePoint(phase, round(now, 2), int(timesteps),
                                     stats["success_rate"], stats["mean_soc_solved"],
                                     int(stats["instances"])))
        self.last_eval = now
        _log_scalars(model, {"eval/success_rate": stats["success_rate"],
                             "eval/mean_soc_solved": stats["mean_soc_solved"],
                             "eval/timesteps": int(timesteps)}, step=round(now))
        if self.cfg.log_dir is not None:  # kept current, so an interrupted run keeps its curve
            write_curve(self.curve, Path(self.cfg.log_dir) / "curve.csv")
        self.paused += time.perf_counter() - t0
        print(f"[eval] {phase} t={now:.0f}s steps={timesteps} success="
              f"{stats['success_rate']:.2f} soc={stats['mean_soc_solved']:.1f}",
              file=sys.stderr, flush=True)


def _log_scalars(model: Any, values: dict[str, float], *, step: int) -> None:
    """Write ``values`` through the model's SB3 logger (CSV, TensorBoard) as one row at
    ``step``, like SB3's ``EvalCallback`` does; a no-op before a logger is set."""
    logger = getattr(model, "_logger", None)
    if logger is None:
        return
    for key, value in values.items():
        logger.record(key, value)
    logger.dump(step=step)


class _BudgetCallback(BaseCallback):
    """Stops ``learn`` at the time budget and triggers periodic held-out evaluations."""

    def __init__(self, clock: _Clock, phase: str, offset: int) -> None:
        super().__init__()
        self.clock, self.phase, self.offset = clock, phase, offset

    def _on_step(self) -> bool:
        self.clock.maybe_evaluate(self.model, self.phase, self.offset + self.num_timesteps)
        return not self.clock.over_budget()


def _logger(log_dir: str | None, verbose: int) -> Any:
    from stable_baselines3.common.logger import configure

    formats = ["stdout"] if verbose else []
    if log_dir is not None:
        formats.append("csv")
        if importlib.util.find_spec("tensorboard") is not None:
            formats.append("tensorboard")
    return configure(log_dir, formats)


def build_model(cfg: TrainConfig, venv: Any) -> Any:
    """The PPO (``ppo``, ``bc``, ``bc+ppo``) or MaskablePPO (``maskable-ppo``) model."""
    kwargs: dict[str, Any] = dict(
        n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
        learning_rate=cfg.learning_rate, ent_coef=cfg.ent_coef, gamma=cfg.gamma,
        clip_range=cfg.clip_range, policy_kwargs=default_policy_kwargs(), seed=cfg.seed,
        device=cfg.device, verbose=cfg.verbose)
    if cfg.algo == "maskable-ppo":
        from sb3_contrib import MaskablePPO

        return MaskablePPO("MlpPolicy", venv, **kwargs)
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", venv, **kwargs)


def _demonstrations(cfg: TrainConfig, clock: _Clock) -> Any:
    from mapf_env.rl.imitation import Demonstrations, record_demonstrations

    if cfg.dataset is not None and Path(cfg.dataset).is_file():
        return Demonstrations.load(cfg.dataset)
    episodes = max(1, cfg.demo_steps // max(1, cfg.num_agents * 16))
    demos = record_demonstrations(
        cfg.map, cfg.scen, num_agents=cfg.num_agents, episodes=10 * episodes,
        seed=cfg.seed + 10_000, expert=cfg.expert, noise=cfg.demo_noise, gamma=cfg.gamma,
        max_cycles=cfg.max_cycles, obs_radius=cfg.obs_radius, max_samples=cfg.demo_steps,
        progress=cfg.progress, **cfg.env_kwargs)
    if cfg.dataset is not None:
        demos.save(cfg.dataset)
    return demos


def _dagger(cfg: TrainConfig, model: Any, demos: Any, clock: _Clock, result: TrainResult
            ) -> Any:
    """DAgger rounds: the cloned policy drives, PBS labels, the aggregate is cloned again."""
    from mapf_env.rl.imitation import Demonstrations, record_demonstrations

    for round_index in range(cfg.dagger_rounds):
        if clock.over_budget():
            break
        learner = SB3Policy(model, deterministic=False, temperature=cfg.temperature)
        new = record_demonstrations(
            cfg.map, cfg.scen, num_agents=cfg.num_agents, episodes=cfg.dagger_episodes,
            seed=cfg.seed + 20_000 + 1000 * round_index, expert=cfg.expert, noise=0.0,
            gamma=cfg.gamma, max_cycles=cfg.dagger_max_cycles, obs_radius=cfg.obs_radius,
            learner=learner, progress=cfg.progress, **cfg.env_kwargs)
        result.dagger_rounds.append({"round": round_index, "samples": len(new),
                                     "learner_success": float(new.episode_success.mean())})
        demos = Demonstrations.concatenate([demos, new])
        _clone(cfg, model, demos, clock, result, phase="dagger", epochs=cfg.dagger_epochs,
               seed=cfg.seed + 1 + round_index)
    return demos


def _clone(cfg: TrainConfig, model: Any, demos: Any, clock: Any, result: TrainResult, *,
           phase: str, epochs: int, seed: int) -> None:
    """Behaviour cloning on ``demos`` within what is left of the time budget, evaluating the
    held-out curve after every epoch under the label ``phase``."""
    from mapf_env.rl.imitation import behaviour_cloning

    remaining = None if cfg.time_budget_s is None else max(
        0.0, cfg.time_budget_s - clock.elapsed())

    def after_epoch(epoch: Any) -> None:
        result.bc_history.append(epoch)
        _log_scalars(model, {f"{phase}/loss": epoch.loss, f"{phase}/action_loss": epoch.action_loss,
                             f"{phase}/value_loss": epoch.value_loss,
                             f"{phase}/accuracy": epoch.accuracy},
                     step=len(result.bc_history))
        clock.maybe_evaluate(model, phase, 0, force=True)

    behaviour_cloning(model.policy, demos, epochs=epochs, batch_size=cfg.bc_batch_size,
                      learning_rate=cfg.bc_learning_rate, seed=seed, progress=cfg.progress,
                      time_budget_s=remaining, on_epoch=after_epoch)


def train(cfg: TrainConfig, eval_instances: list | None = None) -> TrainResult:
    """Run one training (module docstring); returns the model, the curve and the timings."""
    if cfg.device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    else:
        device = cfg.device
    cfg.device = device
    clock = _Clock(cfg, eval_instances)
    venv = make_vec_env(cfg.map, cfg.scen, num_envs=cfg.num_envs, num_agents=cfg.num_agents,
                        max_cycles=cfg.max_cycles, obs_radius=cfg.obs_radius, **cfg.env_kwargs)
    venv.seed(cfg.seed)
    model = build_model(cfg, venv)
    model.set_logger(_logger(cfg.log_dir, cfg.verbose))
    result = TrainResult(model=model, config=cfg)
    timesteps = 0
    if cfg.algo in ("bc", "bc+ppo"):
        clock.maybe_evaluate(model, "init", 0, force=True)
        demos = _demonstrations(cfg, clock)
        result.demo_summary = {"samples": len(demos), "episodes": demos.num_episodes,
                               "expert_success": float(demos.episode_success.mean()),
                               "record_time_s": round(clock.elapsed(), 1)}
        _clone(cfg, model, demos, clock, result, phase="bc", epochs=cfg.bc_epochs, seed=cfg.seed)
        demos = _dagger(cfg, model, demos, clock, result)
        if cfg.algo == "bc+ppo" and cfg.save_path is not None:
            # the cloned policy before fine-tuning, for comparison
            model.save(str(Path(cfg.save_path).with_suffix("")) + "_bc.zip")
    if cfg.algo in ("ppo", "maskable-ppo", "bc+ppo") and cfg.steps > 0 and not clock.over_budget():
        phase = "ppo" if cfg.algo == "bc+ppo" else cfg.algo
        clock.maybe_evaluate(model, phase, 0, force=cfg.algo != "bc+ppo")
        model.learn(total_timesteps=cfg.steps, callback=_BudgetCallback(clock, phase, 0),
                    progress_bar=cfg.progress, reset_num_timesteps=True)
        timesteps = int(model.num_timesteps)
    result.train_time_s = clock.elapsed()
    result.timesteps = timesteps
    clock.maybe_evaluate(model, "final", timesteps, force=True)
    result.curve = clock.curve
    if cfg.save_path is not None:
        path = Path(cfg.save_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(str(path))
        result.save_path = path if path.suffix == ".zip" else path.with_suffix(".zip")
    if cfg.log_dir is not None:
        write_curve(result.curve, Path(cfg.log_dir) / "curve.csv")
    venv.close()
    return result


def write_curve(curve: list[CurvePoint], path: Path) -> Path:
    """The curve as CSV (one row per evaluation)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(CurvePoint.__dataclass_fields__))
        writer.writeheader()
        for point in curve:
            writer.writerow(asdict(point))
    return path


def read_curve(path: str | Path) -> list[CurvePoint]:
    """A curve written by :func:`write_curve`."""
    with open(path, newline="") as fh:
        return [CurvePoint(row["phase"], float(row["train_time_s"]), int(row["timesteps"]),
                           float(row["success_rate"]), float(row["mean_soc_solved"]),
                           int(row["instances"])) for row in csv.DictReader(fh)]


def plot_curves(curves: dict[str, str | Path], path: str | Path) -> Path:
    """Success rate and SOC of solved held-out instances vs training time, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for label, csv_path in curves.items():
        points = read_curve(csv_path)
        minutes = [p.train_time_s / 60 for p in points]
        axes[0].plot(minutes, [p.success_rate for p in points], marker="o", label=label)
        axes[1].plot(minutes, [p.mean_soc_solved for p in points], marker="o", label=label)
    axes[0].set(xlabel="training time [min]", ylabel="held-out success rate", ylim=(-0.05, 1.05))
    axes[1].set(xlabel="training time [min]", ylabel="mean SOC (solved instances)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path
