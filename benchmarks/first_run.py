"""The first run after a fresh install: ``mapf-env demo`` in a new venv, then again.

Creates a venv (``python -m venv``) whose dependencies come from this interpreter's
site-packages (a ``.pth`` line, so nothing is downloaded; ``--full`` instead pip-installs
``.[viz]`` with its dependencies), pip-installs this checkout into it non-editable
(``--no-deps``: a fresh copy with no numba cache), and runs ``python -m mapf_env demo`` there
twice: ``fresh`` (numba compiles every kernel) and ``warm`` (its cache is filled). For each run
it reports the wall time, when the first line appeared, the longest silence between two output
lines (stdout and stderr together, stderr not a terminal) and what was printed before it, the
CPU seconds of the demo process (user + system: what compilation costs, far less sensitive
to other jobs on a shared machine than the wall time), and
for the demo's episodes the slowest step of each policy against that policy's median step
(action time, from ``episodes_steps.csv``).

    python benchmarks/first_run.py                 # layered venv in a temp folder
    python benchmarks/first_run.py --keep /tmp/fr  # keep the venv there
    python benchmarks/first_run.py --checkout /path/to/other/checkout   # "before" numbers

The machine may be shared (other jobs change every number here); the script says nothing about
that, so run it next to the baseline and quote both.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def make_venv(root: Path, checkout: Path, full: bool) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(root)], check=True)
    python = root / "bin" / "python"
    if not full:
        site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig."
                               "get_paths()['purelib'])"], capture_output=True, text=True,
                              check=True).stdout.strip()
        Path(site, "zz_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    spec = str(checkout) if not full else f"{checkout}[viz]"
    subprocess.run([str(python), "-m", "pip", "install", "-q", *(["--no-deps"] if not full
                                                                 else []), spec], check=True)
    return python


def timed_run(python: Path, out: Path) -> dict:
    """Run the demo; per output line the seconds since start."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.Popen([str(python), "-m", "mapf_env", "demo", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=out.parent, env=env)
    lines: list[tuple[float, str]] = []
    lock = threading.Lock()

    def pump(stream) -> None:
        for line in stream:
            with lock:
                lines.append((time.perf_counter() - start, line.rstrip()))

    threads = [threading.Thread(target=pump, args=(s,)) for s in (proc.stdout, proc.stderr)]
    for t in threads:
        t.start()
    code = proc.wait()
    for t in threads:
        t.join()
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    lines.sort()
    stamps = [0.0] + [t for t, _ in lines] + [wall]
    gaps = [(stamps[i + 1] - stamps[i], i) for i in range(len(stamps) - 1)]
    gap, at = max(gaps)
    return {"code": code, "wall": wall, "cpu": cpu, "first": lines[0][0] if lines else wall,
            "gap": gap, "gap_after": lines[at - 1][1][:70] if at > 0 else "(start)",
            "lines": lines, "steps": step_spikes(out)}


def step_spikes(out: Path) -> dict[str, tuple[float, float, int]]:
    """Per policy: (slowest step / median step, slowest step s, its index)."""
    path = out / "episodes_steps.csv"
    by_episode: dict[str, list[float]] = defaultdict(list)
    if not path.exists():
        return {}
    with path.open() as fh:
        for row in csv.DictReader(fh):
            by_episode[row["episode"]].append(float(row["action_time_s"]))
    names = {}
    with (out / "episodes.csv").open() as fh:
        for row in csv.DictReader(fh):
            names[row["episode"]] = row["policy"]
    result = {}
    for episode, times in by_episode.items():
        med = statistics.median(times)
        worst = max(range(len(times)), key=times.__getitem__)
        result[names.get(episode, episode)] = (times[worst] / med, times[worst], worst)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkout", type=Path, default=REPO, help="what to install (default: "
                                                                  "this checkout)")
    ap.add_argument("--full", action="store_true", help="install .[viz] with dependencies")
    ap.add_argument("--keep", type=Path, default=None, help="create the venv there and keep it")
    ap.add_argument("--show-lines", action="store_true", help="print every timed output line")
    args = ap.parse_args()
    tmp = tempfile.TemporaryDirectory(prefix="mapf_first_run_")
    root = args.keep if args.keep is not None else Path(tmp.name) / "venv"
    t0 = time.perf_counter()
    python = make_venv(root, args.checkout.resolve(), args.full)
    print(f"venv {root} with {args.checkout} installed ({time.perf_counter() - t0:.0f} s)")
    print("| run | exit | wall s | cpu s | first line s | longest silence s | silent after | "
          "slowest step / median (per policy) |")
    print("|---|---|---|---|---|---|---|---|")
    for label in ("fresh", "warm"):
        out = Path(tmp.name) / f"demo-{label}"
        r = timed_run(python, out)
        spikes = "; ".join(f"{p}: {ratio:.1f}x ({s:.3f} s at step {k})"
                           for p, (ratio, s, k) in r["steps"].items())
        print(f"| {label} | {r['code']} | {r['wall']:.1f} | {r['cpu']:.1f} | {r['first']:.1f} | "
              f"{r['gap']:.1f} | "
              f"{r['gap_after']} | {spikes} |", flush=True)
        if args.show_lines:
            for t, line in r["lines"]:
                print(f"    {t:7.2f}  {line[:100]}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
