"""The package's one binary heap for numba kernels: ``(key, item)`` pairs in two parallel arrays.

Order: smaller ``key`` first; among equal keys the larger ``item`` first (planners hand out item
numbers in generation order, so that is "most recently generated first"). ``keys`` may be any
numeric dtype (int64 packed keys, float64 distances): numba compiles one version per dtype.
Callers own the arrays, size them, and delete lazily (a stale entry is skipped when popped), so
the heap itself never allocates. Used by SIPP, the earliest-arrival sweep, the octile tables.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["heap_pop", "heap_push"]


@nb.njit(cache=True, nogil=True, inline="always")
def _before(key_a, item_a, key_b, item_b) -> bool:
    return key_a < key_b or (key_a == key_b and item_a > item_b)


@nb.njit(cache=True, nogil=True)
def heap_push(keys: np.ndarray, items: np.ndarray, size: int, key, item) -> int:
    """Insert ``(key, item)`` into the heap of ``size`` entries; returns the new size."""
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if not _before(key, item, keys[parent], items[parent]):
            break
        keys[i] = keys[parent]
        items[i] = items[parent]
        i = parent
    keys[i] = key
    items[i] = item
    return size + 1


@nb.njit(cache=True, nogil=True)
def heap_pop(keys: np.ndarray, items: np.ndarray, size: int):
    """Remove the first entry; returns ``(item, new size)`` (read ``keys[0]`` before for its key)."""
    top = items[0]
    size -= 1
    key = keys[size]
    item = items[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _before(keys[child + 1], items[child + 1], keys[child],
                                        items[child]):
            child += 1
        if not _before(keys[child], items[child], key, item):
            break
        keys[i] = keys[child]
        items[i] = items[child]
        i = child
    if size > 0:
        keys[i] = key
        items[i] = item
    return top, size
