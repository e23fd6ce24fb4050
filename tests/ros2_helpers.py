"""Helpers of the tests/test_ros2_*.py files: per-test DDS domains and node subprocesses that are
always stopped (SIGTERM, then SIGKILL) when the test ends."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_domain_id() -> int:
    """A domain id unlikely to be used by a parallel test run (pid and randomness mixed), so
    concurrent runs on one host do not see each other's nodes."""
    return 100 + (os.getpid() * 7919 + random.randrange(1 << 20)) % 100   # benchmarks: 200+


def node_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("CYCLONEDDS_URI", None)
    return env


@contextmanager
def node_process(args: Sequence[str], log: Path) -> Iterator[subprocess.Popen]:
    """``python -m mapf_env ros2 <args>`` as a subprocess (stderr and stdout to ``log``), stopped
    when the block ends."""
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "mapf_env", "ros2", *args], cwd=REPO,
                                env=node_env(), stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            stop(proc)


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
    """Stop a node: ``sig``, then SIGKILL after ``timeout_s``; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)


def wait_for_text(log: Path, text: str, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Wait until the node's log contains ``text`` (a readiness line; not a pass/fail timing)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if text in log.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise AssertionError(f"node exited with {proc.returncode}:\n{log.read_text()}")
        time.sleep(0.05)
    raise AssertionError(f"{text!r} not in the node's log after {timeout_s} s:\n{log.read_text()}")
