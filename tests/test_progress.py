"""The plain-text progress fallback (used when tqdm is not installed or output is redirected)."""

from __future__ import annotations

import io
import sys

import pytest

from mapf_env.evaluation.progress import progress_bar


def _text_bar(monkeypatch, total, stream):
    monkeypatch.setitem(sys.modules, "tqdm", None)   # as in an install without the rl extra
    return progress_bar(total, "pbs", stream=stream)


def test_text_bar__run_ending_early_reports_its_last_count(monkeypatch):
    stream = io.StringIO()
    with _text_bar(monkeypatch, 256, stream) as bar:
        for _ in range(187):   # an episode that ends before max_cycles
            bar.update(1)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("pbs: 1/256 ")
    assert lines[-1].startswith("pbs: 187/256 ")


def test_text_bar__complete_run_prints_the_end_once(monkeypatch):
    stream = io.StringIO()
    bar = _text_bar(monkeypatch, 3, stream)
    for _ in range(3):
        bar.update(1)
    bar.close()
    bar.close()
    lines = stream.getvalue().splitlines()
    assert [line.split(" [")[0] for line in lines] == ["pbs: 1/3", "pbs: 3/3"]


def test_text_bar__unused_and_disabled_bars_stay_silent(monkeypatch):
    stream = io.StringIO()
    _text_bar(monkeypatch, 10, stream).close()
    with progress_bar(10, "off", enabled=False, stream=stream) as bar:
        bar.update(4)
    assert stream.getvalue() == ""


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_redirected_output_gets_plain_lines_even_with_tqdm_installed():
    pytest.importorskip("tqdm")
    stream = io.StringIO()   # a file or a pipe: not a terminal
    with progress_bar(5, "outer", stream=stream) as outer:
        with progress_bar(3, "inner", stream=stream, leave=False) as inner:
            for _ in range(3):
                inner.update(1)
        outer.update(5)
    text = stream.getvalue()
    assert "\r" not in text and "\x1b" not in text
    assert text.splitlines()[-1].startswith("outer: 5/5 ")


def test_a_terminal_gets_tqdm():
    tqdm = pytest.importorskip("tqdm")
    bar = progress_bar(2, "tty", stream=_Terminal())
    assert isinstance(bar, tqdm.tqdm)
    bar.close()
