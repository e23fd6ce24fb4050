"""Replay GIF size: the 50-robot run of issue 16 with the old export and the new one, side by side.

The run: map ``warehouse-10-20-10-2-1`` (161 x 63), scenario ``even-1``, its first 50 rows
(``num_agents=50``), PBS replanning every step (60 s per call) — what ``mapf-env run --map
warehouse-10-20-10-2-1 --scen warehouse-10-20-10-2-1-even-1 --agents 50 --render gif`` records.
The same trajectory is written as

* ``before``: the previous defaults, reproduced here — 10 sub-steps, 960 // 161 = 5 px per cell,
  no step counter, and the previous writer (every frame quantized and handed whole to Pillow,
  which crops it to the box of its changes and merges identical frames);
* ``new writer``: the same frames through today's writer (unchanged pixels transparent);
* ``after``: today's defaults (``save_animation(trajectory, path)``: 8 px per cell, 5 sub-steps
  for this 194-step episode, the step counter, today's writer).

    python benchmarks/replay_size.py            # prints a table; files go to /tmp/replay_size
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

MAP = "warehouse-10-20-10-2-1"
SCEN = f"{MAP}-even-1"


def record(num_agents: int):
    import mapf_env
    from mapf_env.evaluation import record_episode
    from mapf_env.policies import ExpertPolicy

    env = mapf_env.parallel_env(MAP, SCEN, num_agents=num_agents)
    try:
        rec, traj = record_episode(env, ExpertPolicy("pbs", time_limit=60.0))
    finally:
        env.close()
    return rec, traj


def write_before(traj, path: Path) -> int:
    """The export as it was: tile 5, 10 sub-steps, whole quantized frames, no counter."""
    from PIL import Image

    from mapf_env.render import animation

    renderer = animation.SceneRenderer(traj.grid, 5)
    samples = [renderer.render(traj.positions[t], traj.goals,
                               headings=np.full(traj.num_agents, h)) for t, h in ((0, 0), (-1, 1))]
    palette = animation._palette(samples)
    frames = animation.iter_frames(traj, substeps=10, renderer=renderer)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in frames]
    for image in images:
        image.info["duration"] = 50
    images[-1].info["duration"] = 1050
    images[0].save(path, save_all=True, append_images=images[1:], loop=0, optimize=False,
                   disposal=1)
    return len(images)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=50)
    parser.add_argument("--out", type=Path, default=Path("/tmp/replay_size"))
    args = parser.parse_args()
    from PIL import Image

    from mapf_env.render.animation import save_animation

    args.out.mkdir(parents=True, exist_ok=True)
    rec, traj = record(args.agents)
    print(f"{MAP} {SCEN} first {args.agents} rows, PBS every step: success={rec.success} "
          f"steps={traj.num_steps} SOC={rec.sum_of_costs}")
    rows = []
    t0 = time.perf_counter()
    n = write_before(traj, args.out / "before.gif")
    rows.append(("before", 5, 10, "no", n, args.out / "before.gif", time.perf_counter() - t0))
    t0 = time.perf_counter()
    n = save_animation(traj, args.out / "new_writer.gif", substeps=10, tile_size=5, counter=False)
    rows.append(("new writer", 5, 10, "no", n, args.out / "new_writer.gif",
                 time.perf_counter() - t0))
    t0 = time.perf_counter()
    n = save_animation(traj, args.out / "after.gif")
    rows.append(("after", "auto", "auto", "yes", n, args.out / "after.gif",
                 time.perf_counter() - t0))
    print("| export | px/cell | sub-steps | counter | frames rendered | GIF frames | size (MB) "
          "| frame (px) | write (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, tile, sub, counter, n, path, secs in rows:
        with Image.open(path) as im:
            stored, size = im.n_frames, f"{im.width}x{im.height}"
        print(f"| {name} | {tile} | {sub} | {counter} | {n} | {stored} | "
              f"{path.stat().st_size / 1e6:.2f} | {size} | {secs:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
