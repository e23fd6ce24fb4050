"""The README's "Using it" script, extracted and run verbatim in a fresh interpreter."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _using_it_snippet() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split("## Using it", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, flags=re.S)
    assert match, "README: expected a ```python block under '## Using it'"
    return match.group(1)


def test_readme_using_it_runs_verbatim_without_a_data_folder(tmp_path: Path):
    script = tmp_path / "using_it.py"
    script.write_text(_using_it_snippet())
    env = {**os.environ, "MAPF_ENV_DATA": str(tmp_path / "no-data"),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[0].startswith("PBS: solved SOC ")
    assert lines[1].startswith("episode: success True SOC ")
