"""Regenerate the GUI screenshots and the episode GIF of docs/gui.md.

    MAPF_ENV_DATA=../shared/movingai QT_QPA_PLATFORM=offscreen python docs/img/make_gui_images.py

The thesis's hardest setting: warehouse-10-20-10-2-1, even-1, buckets 0-9 (100 robots), PBS with
a fresh plan every step. Everything goes through the window's own methods, as the buttons do.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
HERE = Path(__file__).resolve().parent
DATA = Path(os.environ.get("MAPF_ENV_DATA", HERE.parents[2] / "shared" / "movingai"))
MID_RUN_STEP = 20


def run_steps(window, n: int) -> None:
    """Compute ``n`` steps through the window's worker and wait for them (the window itself
    never blocks; this loop processes Qt events until the steps are there)."""
    from PySide6.QtCore import QCoreApplication, QEventLoop

    s, run = window.session, window.run
    target = s.last_step + n
    if run.compute(n):
        while not (s.last_step >= target or s.done or run.worker is None):
            QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 20)
            time.sleep(0.002)
    QCoreApplication.processEvents()
    run.show(s.last_step)


def main() -> int:
    from PySide6.QtWidgets import QApplication

    from mapf_env.gui import MainWindow

    app = QApplication.instance() or QApplication(sys.argv[:1])
    window = MainWindow()
    window.resize(1920, 1080)
    window.show()
    app.processEvents()
    ok = (window.open_map(DATA / "maps" / "warehouse-10-20-10-2-1.map")
          and window.open_scenario(DATA / "scen-even" / "warehouse-10-20-10-2-1-even-1.scen")
          and window.set_buckets("0-9") and window.set_policy("PBS")
          and window.set_replan("every_step") and window.set_time_limit(60.0))
    if not ok:
        print(window.last_error, file=sys.stderr)
        return 1
    app.processEvents()
    window.zoom_fit()
    t0 = time.perf_counter()
    run_steps(window, MID_RUN_STEP)
    print(f"{MID_RUN_STEP} steps of PBS with 100 robots in {time.perf_counter() - t0:.1f} s")
    # Select the robot with the longest way still to go, so its path and goal show.
    instance = window.session.instance
    remaining = [int(instance.grid.distances(int(g))[int(p)]) for p, g in
                 zip(window.session.positions(), instance.goals, strict=True)]
    window.select_robot(max(range(len(remaining)), key=remaining.__getitem__))
    window.set_path_mode("all")
    window.screenshot(HERE / "gui-warehouse-100.png")

    # Zoomed in: robot numbers, the selected robot's goal, planned paths.
    window.set_path_mode("all")
    while window.grid_view.tile_size < 20:
        window.zoom_in()
    goal = window.selected_goal
    view = window.grid_view
    ts = view.tile_size
    view.horizontalScrollBar().setValue(goal[1] * ts - view.viewport().width() // 2)
    view.verticalScrollBar().setValue(goal[0] * ts - view.viewport().height() // 2)
    app.processEvents()
    window.screenshot(HERE / "gui-zoom.png", view.viewport())

    # Finish the episode and export it.
    window.zoom_fit()
    run_steps(window, 256)
    record = window.session.record
    print(f"episode: success={record.success} steps={record.num_steps} SOC={record.sum_of_costs}")
    window.set_path_mode("none")
    window.jump_to(0)
    window.select_robot(None)
    window.refresh_charts()
    window.screenshot(HERE / "gui-charts.png", window.charts)
    gif = HERE / "episode-warehouse-100.gif"
    window.export_animation(gif, substeps=5, fps=10, selected=None, paths=False)  # 8 px per cell
    print(f"{gif.name}: {gif.stat().st_size / 1e6:.2f} MB")
    crop = HERE / "episode-warehouse-100-crop.gif"
    window.export_animation(crop, substeps=10, tile_size=10, fps=20, window=(0, 0, 32, 56),
                            selected=None, paths=True)
    print(f"{crop.name}: {crop.stat().st_size / 1e6:.2f} MB")

    # Lifelong warehouse tasks (pick at a shelf, drop at a station), RHCR: the checkpoints,
    # zoomed in on the robot that has visited the most, its checkpoints gold.
    window.set_task_options("lifelong", "warehouse", 1)
    window.set_policy("rhcr")   # windowed PBS: the lifelong expert (PBS itself fails here)
    window.zoom_fit()
    run_steps(window, 40)
    tasks = window.session.tasks[window.session.cursor]
    grid = window.session.instance.grid

    def span(i: int) -> tuple[int, np.ndarray]:
        cells, _ = tasks.of_agent(i)
        rc = grid.coords(np.append(cells, window.session.positions()[i]))
        return int(np.ptp(rc, axis=0).max()), rc.mean(axis=0)

    # a robot that has visited a checkpoint and whose checkpoints fit one view
    visited = [i for i in range(tasks.num_agents) if tasks.cursor[i] >= 1] or [0]
    busiest = min(visited, key=lambda i: span(i)[0])
    centre = span(busiest)[1]
    window.select_robot(busiest)
    window.set_path_mode("selected")
    while window.grid_view.tile_size < 14:
        window.zoom_in()
    ts = view.tile_size
    view.horizontalScrollBar().setValue(int(centre[1] * ts) - view.viewport().width() // 2)
    view.verticalScrollBar().setValue(int(centre[0] * ts) - view.viewport().height() // 2)
    app.processEvents()
    window.screenshot(HERE / "gui-checkpoints.png", view.viewport())
    print(f"lifelong: robot {busiest} visited {int(tasks.cursor[busiest])} checkpoints in 40 steps")
    window.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
