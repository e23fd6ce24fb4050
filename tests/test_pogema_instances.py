"""POGEMA's map notation and draws (mapf_env.maps.pogema): golden values taken from POGEMA 1.4.0.

The golden starts and goals below were printed by POGEMA 1.4.0 itself (``pogema_v0`` with
``GridConfig(map=<experiment marking of wfi_warehouse>, num_agents, seed, on_target="restart",
max_episode_steps=256)``, then ``get_agents_xy`` / ``get_lifelong_targets_xy`` with
``ignore_borders=True``), so they pin that our draws are POGEMA's, not just similar.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import mapf_env
from mapf_env.core.grid import GridMap
from mapf_env.errors import MapFormatError
from mapf_env.evaluation import run_episode
from mapf_env.maps.pogema import (
    experiment_layout,
    parse_pogema_map,
    pogema_instance,
    pogema_one_shot,
)
from mapf_env.policies import make_policy

SHARED = Path(os.environ.get("MAPF_ENV_POGEMA", Path(__file__).resolve().parents[1] / ".." /
                             "shared" / "pogema-warehouse"))
RAW = SHARED / "wfi_warehouse.pogema.txt"
needs_map = pytest.mark.skipif(not RAW.exists(), reason="needs ../shared/pogema-warehouse")


def test_notation_roles_row_major():
    pm = parse_pogema_map(".@\n$!\n#.\n")
    assert pm.grid.shape == (3, 2)
    assert not pm.grid.is_passable(pm.grid.cell_id(2, 0))
    assert pm.start_cells == ((0, 0), (0, 1), (2, 1))
    assert pm.goal_cells == ((0, 0), (1, 0), (2, 1))


@pytest.mark.parametrize("text, needle", [(".x.\n", "found 'x'"), ("..\n...\n", "expected 2 columns"),
                                          ("", "no rows"), ("@@\n##\n", "one goal")])
def test_bad_maps_name_the_line(text, needle):
    with pytest.raises(MapFormatError, match=needle):
        parse_pogema_map(text, source="m.txt")


def test_too_many_agents_refused():
    pm = parse_pogema_map("@$$\n")
    with pytest.raises(MapFormatError, match="1..1 agents"):
        pogema_instance(pm, 2, seed=0)


def test_one_shot_instance_is_the_draws_first_goals():
    pm = parse_pogema_map("@@@.\n.$$$\n....\n")
    starts, seqs = pogema_instance(pm, 3, seed=7, lifelong=False)
    inst = pogema_one_shot(pm, 3, seed=7)
    assert [pm.grid.coord(int(c)) for c in inst.starts] == starts
    assert [pm.grid.coord(int(c)) for c in inst.goals] == [q[0] for q in seqs]
    assert inst.name == "pogema-7" and pogema_one_shot(pm, 3, 7, name="x").name == "x"


def test_sequence_covers_the_episode_and_quirk():
    # one row of goal cells: the drawn goal is never the cell obs_radius down and right of the
    # reached goal (POGEMA's padded-cell check), and may repeat the reached goal itself
    pm = parse_pogema_map("@" + "$" * 3 + "\n" + "!" * 4 + "\n")
    starts, seqs = pogema_instance(pm, 1, seed=3, max_episode_steps=64, obs_radius=0)
    seq = seqs[0]
    assert starts == [(0, 0)]
    assert all(a != b for a, b in zip(seq, seq[1:], strict=False))   # radius 0: POGEMA's own rule
    walked = abs(starts[0][1] - seq[0][1]) + sum(abs(a[1] - b[1]) for a, b in zip(seq, seq[1:],
                                                                                  strict=False))
    assert walked >= 64 and walked - abs(seq[-2][1] - seq[-1][1]) < 64
    _, seqs5 = pogema_instance(pm, 1, seed=3, max_episode_steps=400, obs_radius=5)
    assert any(a == b for a, b in zip(seqs5[0], seqs5[0][1:], strict=False))


@needs_map
def test_experiment_layout_roles():
    pm = parse_pogema_map(experiment_layout(RAW.read_text()))
    assert (len(pm.start_cells), len(pm.goal_cells), pm.grid.num_free_cells) == (192, 480, 1278)
    # starts in the station blocks beside the side walls, goals beside the shelves
    assert all(c in (1, 2, 4, 5, 40, 41, 43, 44) for _, c in pm.start_cells)
    assert all(7 <= c <= 38 for _, c in pm.goal_cells)


@needs_map
@pytest.mark.parametrize("seed, n, first_starts, last_start, agent, goals, length", [
    (0, 32, [(15, 41), (17, 2), (14, 44)], (2, 4), 0,
     [(7, 19), (1, 36), (19, 37), (29, 30), (5, 10)], 10),
    (0, 32, [(15, 41), (17, 2), (14, 44)], (2, 4), 31,
     [(31, 16), (29, 32), (23, 22), (11, 34), (29, 25)], 11),
    (1, 192, [(22, 5), (10, 5), (19, 41)], (17, 43), 0,
     [(27, 23), (7, 8), (7, 35), (11, 34), (1, 23)], 13),
    (1, 192, [(22, 5), (10, 5), (19, 41)], (17, 43), 191,
     [(7, 30), (7, 15), (29, 14), (7, 37), (13, 32)], 15),
])
def test_golden_pogema_140(seed, n, first_starts, last_start, agent, goals, length):
    pm = parse_pogema_map(experiment_layout(RAW.read_text()))
    starts, seqs = pogema_instance(pm, n, seed)
    assert starts[:3] == first_starts and starts[-1] == last_start
    assert seqs[agent][:5] == goals and len(seqs[agent]) == length
    assert len(set(starts)) == n and len({s[0] for s in seqs}) == n


@needs_map
def test_shared_instances_are_the_raw_marking():
    # the shared instance files were made by POGEMA 1.4.0 on the raw-data marking: same draws
    import gzip
    import json

    with gzip.open(SHARED / "lmapf_instances.json.gz") as fh:
        inst = json.loads(fh.read())["instances"][7]
    pm = parse_pogema_map(RAW.read_text())
    starts, seqs = pogema_instance(pm, inst["num_agents"], inst["seed"])
    assert [list(s) for s in starts] == inst["starts"]
    assert [[list(g) for g in q] for q in seqs] == inst["goal_sequences"]


def test_counting_on_a_hand_made_case():
    # like POGEMA: an agent counts when it stands on its current goal after the moves, and its
    # next goal comes at once. One documented difference (docs/lifelong.md): a next goal on the
    # same cell counts in the same step here, one step later in POGEMA (if the agent stays)
    grid = GridMap.from_ascii("....")
    env = mapf_env.parallel_env(grid, None, starts=[(0, 0)], goals=[[(0, 2), (0, 2), (0, 0)]],
                                task_mode="lifelong", max_cycles=6)
    rec = run_episode(env, make_policy("pibt"), seed=0)
    # steps 1-2 walk to (0,2): goals 0 and 1 at step 2; steps 3-4 walk back: goal 2 at step 4
    assert rec.goals_reached == [3]
    assert rec.throughput == pytest.approx(3 / 6)
    assert [s.goals_reached for s in rec.steps] == [0, 2, 0, 1, 0, 0]
