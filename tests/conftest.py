"""Shared test setup: headless backends, the MovingAI data folder, small fixtures."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("MAPF_ENV_DATA", str((REPO / ".." / "shared" / "movingai").resolve()))
DATA = Path(os.environ["MAPF_ENV_DATA"])

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

# Hypothesis profiles. "ci" (selected by CI=true, or HYPOTHESIS_PROFILE=ci) is deterministic:
# the same examples on every run (derandomize, no example database) and no per-example deadline,
# so a loaded machine cannot turn a slow example into a failure. Per-test @settings
# (max_examples ...) still apply on top of the loaded profile.
settings.register_profile("ci", derandomize=True, database=None, deadline=None,
                          print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE")
                      or ("ci" if os.environ.get("CI", "").lower() in ("1", "true") else "dev"))

#: test file prefix -> the marker every test in it gets (select with -m, e.g. -m "not gui")
_FILE_MARKERS = {"test_gui": "gui", "test_render_": "viz", "test_rl_": "rl", "test_ros2": "ros2",
                 "test_clients": "clients"}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark tests by file (``_FILE_MARKERS``), and skip ``@pytest.mark.slow`` tests unless
    MAPF_ENV_SLOW=1 (benchmark-sized tests of tens of seconds)."""
    run_slow = os.environ.get("MAPF_ENV_SLOW") == "1"
    skip_slow = pytest.mark.skip(reason="slow test: set MAPF_ENV_SLOW=1")
    for item in items:
        name = item.path.name
        for prefix, marker in _FILE_MARKERS.items():
            if name.startswith(prefix):
                item.add_marker(marker)
        if not run_slow and item.get_closest_marker("slow") is not None:
            item.add_marker(skip_slow)


def missing(module: str) -> bool:
    """Whether ``module`` cannot be imported (not installed, or blocked in ``sys.modules``)."""
    import importlib.util

    try:
        return importlib.util.find_spec(module) is None
    except (ImportError, ValueError):   # a parent is missing, or sys.modules[module] is None
        return True


def needs(module: str, extra: str) -> pytest.MarkDecorator:
    """Skip (not fail) where an optional extra is not installed: ``@needs("matplotlib", "viz")``."""
    return pytest.mark.skipif(missing(module), reason=f"needs the {extra} extra ({module})")


def data_file(*parts: str) -> Path:
    """A file of the MovingAI data folder; skips the test when the folder is absent."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"MovingAI data not found at {path} (set MAPF_ENV_DATA)")
    return path


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"MovingAI data folder {DATA} not found (set MAPF_ENV_DATA)")
    return DATA


@pytest.fixture(scope="session")
def warehouse_map():
    from mapf_env.maps import load_map

    return load_map(data_file("maps", "warehouse-10-20-10-2-1.map"))


@pytest.fixture(scope="session")
def warehouse_even1():
    from mapf_env.maps import load_scenario

    return load_scenario(data_file("scen-even", "warehouse-10-20-10-2-1-even-1.scen"))
