"""Progress bars for long runs: tqdm on a terminal, else short plain-text lines.

``progress_bar(total, desc)`` returns an object with ``update(n=1)``, ``set_postfix_str(text)``
and ``close()`` (also a context manager). ``enabled=False`` gives a silent bar. Output goes to
stderr so that tables printed on stdout stay clean.

tqdm is used only when it is installed *and* the stream is a terminal: redrawn (and nested)
bars written to a file or a pipe leave carriage returns and cursor-movement escapes in the log,
so redirected output gets one plain line at most every 2 s per bar, and one at its end.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class _TextBar:
    """Plain-text fallback: a line at most every ``interval`` seconds and at the end."""

    def __init__(self, total: int | None, desc: str, stream: TextIO, interval: float = 2.0) -> None:
        self.total, self.desc, self.stream, self.interval = total, desc, stream, interval
        self.n = 0
        self.postfix = ""
        self._start = time.perf_counter()
        self._last = -float("inf")
        self._printed: int | None = None   # the count of the last line written

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.perf_counter()
        if now - self._last >= self.interval or (self.total is not None and self.n >= self.total):
            self._last = now
            self._print(now)

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self.postfix = text

    def _print(self, now: float) -> None:
        count = f"{self.n}/{self.total}" if self.total is not None else str(self.n)
        tail = f" {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {count} [{now - self._start:.1f}s]{tail}", file=self.stream, flush=True)
        self._printed = self.n

    def close(self) -> None:
        # a run that ends before ``total`` (an episode that finishes early) still reports where
        # it stopped, not the count of the last periodic line
        if self._printed is not None and self._printed != self.n:
            self._print(time.perf_counter())

    def __enter__(self) -> _TextBar:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class _NullBar(_TextBar):
    def update(self, n: int = 1) -> None:
        self.n += n

    def close(self) -> None:
        pass


def _is_terminal(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if isatty is not None else False
    except (ValueError, OSError):  # a closed or detached stream
        return False


def progress_bar(total: int | None, desc: str = "", *, enabled: bool = True,
                 stream: TextIO | None = None, leave: bool = True) -> Any:
    """A progress bar over ``total`` items (tqdm if importable)."""
    stream = sys.stderr if stream is None else stream
    if not enabled:
        return _NullBar(total, desc, stream)
    if not _is_terminal(stream):
        return _TextBar(total, desc, stream)
    try:
        from tqdm import tqdm
    except ImportError:
        return _TextBar(total, desc, stream)
    return tqdm(total=total, desc=desc, file=stream, leave=leave, dynamic_ncols=True)
