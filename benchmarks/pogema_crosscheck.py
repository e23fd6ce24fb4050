"""Cross-check against POGEMA itself: our draws and our env's counting, replayed in POGEMA 1.4.0.

For each (agents, seed, policy) this runs one episode of POGEMA's lifelong warehouse in mapf_env
(``benchmarks/lifelong_pogema.py``'s instances, experiment marking), records every action, and
replays the actions open loop in POGEMA's own env (``pogema_v0``, ``on_target="restart"``,
``collision_system="soft"``, 256 steps), run by a Python that has ``pogema==1.4.0`` installed
(``--pogema-python``, e.g. a separate venv: ``python -m venv /tmp/pg && /tmp/pg/bin/pip install
pogema==1.4.0``; mapf_env itself never imports pogema). It prints, per episode: whether POGEMA
drew the same starts and goal sequences, the first step at which the positions differ (none
expected), POGEMA's ``avg_throughput`` next to ours, and the agents whose goal counts differ
with the repeated goals in their reached sequence (docs/lifelong.md: a next goal on the
reached cell counts one step later in POGEMA).

    python benchmarks/pogema_crosscheck.py --pogema-python /tmp/pg/bin/python
    python benchmarks/pogema_crosscheck.py --pogema-python /tmp/pg/bin/python --runs 192:3:pibt 32:1:rhcr
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

RADIUS = 5   # POGEMA's default obs_radius: its padded coordinates are shifted by it


def ours(n: int, seed: int, spec: str) -> dict:
    import lifelong_pogema as lp

    from mapf_env.evaluation import run_episode
    from mapf_env.maps.pogema import experiment_layout
    from mapf_env.policies import make_policy

    folder = lp.data_dir(None)
    grid, insts = lp.draw_instances(folder, "experiment", [n], seed + 1)
    inst = insts[seed]
    policy = make_policy(spec, time_limit=10.0)
    actions: list[list[int]] = []
    positions: list[list[list[int]]] = []

    class Recorder:
        name = spec
        needs_observations = bool(getattr(policy, "needs_observations", False))
        last_info = None

        def reset(self, env, seed=None):
            policy.reset(env, seed)

        def act(self, env, observations):
            out = policy.act(env, observations)
            self.last_info = getattr(policy, "last_info", None)
            actions.append([int(out.get(a, 0)) for a in env.unwrapped.possible_agents])
            return out

    def on_step(env, _step):
        positions.append([list(grid.coord(int(c))) for c in env.unwrapped.positions])

    rec = run_episode(lp.make_env(grid, inst), Recorder(), seed=seed, on_step=on_step)
    text = experiment_layout((folder / "wfi_warehouse.pogema.txt").read_text())
    return {"n": n, "seed": seed, "spec": spec, "map": text, "actions": actions,
            "positions": positions, "throughput": rec.throughput,
            "per_agent": [int(x) for x in rec.goals_reached],
            "starts": [list(s) for s in inst["starts"]],
            "seqs": [[list(g) for g in q] for q in inst["goal_sequences"]]}


def replay(path: str) -> None:
    """Run under the Python with pogema==1.4.0 (module docstring)."""
    from pogema import GridConfig, pogema_v0

    d = json.loads(Path(path).read_text())
    n, seed = d["n"], d["seed"]
    env = pogema_v0(grid_config=GridConfig(map=d["map"], num_agents=n, seed=seed,
                                           on_target="restart", max_episode_steps=256,
                                           collision_system="soft", observation_type="POMAPF"))
    env.reset(seed=seed)
    u = env.unwrapped
    same_draws = ([list(map(int, p)) for p in u.get_agents_xy(ignore_borders=True)] == d["starts"]
                  and [[list(map(int, g)) for g in q]
                       for q in u.get_lifelong_targets_xy(ignore_borders=True)] == d["seqs"])
    per = [0] * n
    first_diff = None
    metric = None
    for t, acts in enumerate(d["actions"]):   # our action order is POGEMA's MOVES order
        _, _, _, _, infos = env.step(list(acts))
        per = [p + bool(w) for p, w in zip(per, u.was_on_goal, strict=True)]
        metric = infos[0].get("metrics", metric)
        cells = [[int(x) - RADIUS, int(y) - RADIUS] for x, y in u.grid.positions_xy]
        if first_diff is None and cells != d["positions"][t]:
            first_diff = t + 1
    print(f"n={n} seed={seed} {d['spec']}: same draws {same_draws}, positions differ from step "
          f"{first_diff}, POGEMA avg_throughput {metric['avg_throughput']:.5f}, "
          f"ours {d['throughput']:.5f}")
    for i in range(n):
        if per[i] != d["per_agent"][i]:
            seq, k = d["seqs"][i], d["per_agent"][i]
            repeats = [j for j in range(1, min(k + 1, len(seq))) if seq[j] == seq[j - 1]]
            print(f"  agent {i}: POGEMA counts {per[i]}, ours {k}; repeated goals at {repeats}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pogema-python", help="a Python with pogema==1.4.0 installed")
    parser.add_argument("--runs", nargs="+", default=["64:0:pibt", "192:3:pibt", "32:1:rhcr"],
                        help="agents:seed:policy (default: 64:0:pibt 192:3:pibt 32:1:rhcr)")
    parser.add_argument("--replay", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.replay:
        replay(args.replay)
        return 0
    if not args.pogema_python:
        parser.error("--pogema-python is required")
    with tempfile.TemporaryDirectory() as tmp:
        for k, run in enumerate(args.runs):
            n, seed, spec = run.split(":", 2)
            path = Path(tmp) / f"run{k}.json"
            path.write_text(json.dumps(ours(int(n), int(seed), spec)))
            subprocess.run([args.pogema_python, __file__, "--replay", str(path)], check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
