"""Short training runs of every --algo on a tiny map: each beats a random policy."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from mapf_env.core.instance import Instance  # noqa: E402
from mapf_env.maps.generators import empty  # noqa: E402
from mapf_env.maps.scenarios import generate  # noqa: E402
from mapf_env.rl import SB3Policy, TrainConfig, evaluate_instances  # noqa: E402
from mapf_env.rl.cli import ALGOS as CLI_ALGOS  # noqa: E402
from mapf_env.rl.train import ALGOS, train  # noqa: E402

GRID = empty(5, 5)
CYCLES = 24


class _Random:
    """Uniform over allowed actions, as :func:`evaluate_instances` calls a policy."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, env, seed=None) -> None:
        self.rng = np.random.default_rng(seed)

    def choose(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
        return np.array([self.rng.choice(np.flatnonzero(m)) for m in mask])


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # CI has 2 cores; more threads only contend
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def instances() -> list[Instance]:
    return [generate(GRID, 2, seed=100 + k).instance(GRID) for k in range(12)]


@pytest.fixture(scope="module")
def single_instances() -> list[Instance]:
    return [generate(GRID, 1, seed=200 + k).instance(GRID) for k in range(12)]


def _mean_soc(policy, instances) -> float:
    return float(np.mean([r.sum_of_costs for r in evaluate_instances(
        policy, instances, max_cycles=CYCLES, obs_radius=2)]))


def _config(algo: str, **kw) -> TrainConfig:
    base = dict(algo=algo, map=GRID, num_agents=2, num_envs=4, max_cycles=CYCLES, obs_radius=2,
                n_steps=32, batch_size=64, n_epochs=4, learning_rate=1e-3, seed=0,
                device="cpu", progress=False, demo_steps=3000, demo_noise=0.1, bc_epochs=8,
                bc_batch_size=128)
    base.update(kw)
    return TrainConfig(**base)


def test_train__cli_and_trainer_agree_on_algorithms() -> None:
    assert CLI_ALGOS == ALGOS


@pytest.mark.parametrize("algo", ["ppo", "maskable-ppo"])
def test_train__ppo_from_scratch_beats_random(algo: str, single_instances) -> None:
    # one agent per env: PPO from scratch needs far more samples when agents block each other
    # (docs/rl.md); the adapter itself is the same for any number of rows
    result = train(_config(algo, steps=5000, num_agents=1, n_epochs=10, gamma=0.9, ent_coef=0.0))
    assert result.timesteps >= 5000
    learned = _mean_soc(SB3Policy(result.model, deterministic=True), single_instances)
    random = _mean_soc(_Random(), single_instances)
    assert learned < 0.7 * random, (learned, random)


def test_train__behaviour_cloning_lowers_loss_and_beats_random(instances) -> None:
    result = train(_config("bc", dagger_rounds=2, dagger_episodes=6))
    losses = [e.action_loss for e in result.bc_history]
    assert len(losses) == 8 + 2  # cloning epochs, then one epoch per DAgger round
    assert losses[7] < 0.7 * losses[0]
    assert result.bc_history[-1].accuracy > 0.8
    assert [r["round"] for r in result.dagger_rounds] == [0, 1]
    assert result.timesteps == 0  # no environment reward was used
    learned = _mean_soc(SB3Policy(result.model, deterministic=False), instances)
    random = _mean_soc(_Random(), instances)
    assert learned < 0.6 * random, (learned, random)


def test_train__bc_then_ppo_beats_random_and_records_curve(instances, tmp_path) -> None:
    result = train(_config("bc+ppo", steps=2048, bc_epochs=4, dagger_rounds=1,
                           dagger_episodes=6, log_dir=str(tmp_path / "logs"),
                           save_path=str(tmp_path / "m.zip"), eval_every_s=1e9), instances[:4])
    assert result.timesteps >= 2048
    phases = [p.phase for p in result.curve]
    assert phases == ["init", "bc", "bc", "bc", "bc", "dagger", "final"]
    assert (tmp_path / "logs" / "curve.csv").read_text().startswith("phase,")
    assert (tmp_path / "logs" / "progress.csv").exists()
    assert result.save_path == tmp_path / "m.zip" and result.save_path.is_file()
    learned = _mean_soc(SB3Policy(result.model, deterministic=False), instances)
    assert learned < 0.6 * _mean_soc(_Random(), instances)


def test_train__time_budget_stops_early() -> None:
    # the budget is checked on every env step (_BudgetCallback), so a short one suffices
    result = train(_config("ppo", steps=10_000_000, time_budget_s=0.5))
    assert result.timesteps < 10_000_000
    assert result.train_time_s < 30


def test_train__tensorboard_gets_ppo_cloning_and_heldout_scalars(instances, tmp_path) -> None:
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logs = tmp_path / "logs"
    train(_config("bc+ppo", steps=512, bc_epochs=2, dagger_rounds=0, log_dir=str(logs),
                  eval_every_s=1e9), instances[:2])
    events = list(logs.glob("events.out.tfevents.*"))
    assert len(events) == 1
    acc = EventAccumulator(str(events[0]))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"bc/loss", "bc/accuracy", "eval/success_rate", "eval/mean_soc_solved",
            "train/loss", "rollout/ep_rew_mean"} <= tags
    assert [e.step for e in acc.Scalars("bc/loss")] == [1, 2]
    assert len(acc.Scalars("eval/success_rate")) == 4  # init, two cloning epochs, final
    assert all(0.0 <= e.value <= 1.0 for e in acc.Scalars("eval/success_rate"))
