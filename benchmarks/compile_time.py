"""Where a fresh install's first ``mapf-env demo`` spends its numba compile time, per kernel.

Runs ``python -m mapf_env demo`` in this process with a listener on numba's ``numba:compile``
events and prints, to stderr after the demo's own output: the total compile seconds (each
kernel's own time, its callees' compiles subtracted), numba's library code compiled on behalf
of each of our kernels (error-message formatting shows up here), every kernel of the package
compiled for more than one signature, and every kernel's own compile seconds.

Point it at an empty numba cache, or it measures cache loading instead::

    NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/compile_time.py
    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=/path/to/other/tree python benchmarks/compile_time.py

Wall seconds: on a shared machine run the trees to compare back to back, in rotation.
"""

from __future__ import annotations

import collections
import contextlib
import runpy
import sys
import tempfile
import time

from numba.core import event

_stack: list[list] = []
_own: dict[str, float] = collections.defaultdict(float)
_library: dict[tuple[str, str], float] = collections.defaultdict(float)
_signatures: dict[str, list[str]] = collections.defaultdict(list)


def _name(dispatcher) -> str:
    return f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}"


class _Listener(event.Listener):
    def on_start(self, ev) -> None:
        _stack.append([time.perf_counter(), ev.data["dispatcher"], 0.0])

    def on_end(self, ev) -> None:
        start, dispatcher, children = _stack.pop()
        took = time.perf_counter() - start
        name = _name(dispatcher)
        _own[name] += took - children
        _signatures[name].append(str(ev.data.get("args")))
        if _stack:
            _stack[-1][2] += took
        if name.startswith("numba."):   # charge it to the nearest kernel of ours
            for frame in reversed(_stack):
                caller = _name(frame[1])
                if caller.startswith("mapf_env"):
                    _library[(caller, name.split(".<locals>")[0])] += took - children
                    break


def main() -> None:
    event.register("numba:compile", _Listener())
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        sys.argv = ["mapf_env", "demo", "--out", out]
        with contextlib.suppress(SystemExit):
            runpy.run_module("mapf_env", run_name="__main__")
    err = sys.stderr
    ours = {k: v for k, v in _own.items() if k.startswith("mapf_env")}
    print(f"\ndemo {time.perf_counter() - start:.1f} s wall; numba compiled for "
          f"{sum(_own.values()):.1f} s ({sum(len(s) for s in _signatures.values())} compiles, "
          f"{sum(len(_signatures[k]) for k in ours)} of them our kernels)", file=err)
    print("numba library code compiled for a kernel (s):", file=err)
    for (caller, impl), secs in sorted(_library.items(), key=lambda kv: -kv[1])[:15]:
        print(f"  {secs:6.2f}  {caller} <- {impl}", file=err)
    print("our kernels compiled for several signatures:", file=err)
    for name in ours:
        if len(_signatures[name]) > 1:
            print(f"  {name} x{len(_signatures[name])}", file=err)
    print("our kernels, own compile seconds:", file=err)
    for name, secs in sorted(ours.items(), key=lambda kv: -kv[1]):
        print(f"  {secs:6.2f}  x{len(_signatures[name])}  {name}", file=err)


if __name__ == "__main__":
    main()
