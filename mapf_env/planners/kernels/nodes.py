"""The space-time A*'s node pool, its open list and its state hash table (numba).

Nodes are rows of an int32 ``(capacity, NODE_FIELDS)`` pool. The open list is a binary heap of
node indices with each node's heap position kept in the pool (``HPOS``, -1 once closed), so an
open node whose ``g`` improves is updated in place (decrease-key). Its order is a total order on
the node records - ``f``, then fewer collisions, then deeper, then the older node; after
:func:`reorder_deep_first`, deeper before fewer collisions - so the expansion order does not
depend on the heap's shape. The hash table maps a state key to its node, open addressing with
Fibonacci hashing; slots carry the stamp of the search that wrote them, so a new search starts
with an empty table without clearing it.

This heap is not :mod:`mapf_env.core.heap`'s ``(key, item)`` heap: the kernel needs decrease-key
on nodes and a mid-search change of order, which that lazy-deletion heap does not offer.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["CELL", "CONF", "DEEP", "EXPANDED", "F", "GENERATED", "HASH_COUNT", "HEAP_SIZE", "HPOS",
           "META", "NODE_FIELDS", "NUM_NODES", "PAR", "RESULT", "STAMP", "T", "hash_find",
           "node_pop", "node_push", "rehash", "reorder_deep_first", "sift_up"]

# node record columns
CELL, T, PAR, CONF, HPOS, F = 0, 1, 2, 3, 4, 5
NODE_FIELDS = 6

# meta slots (one int64 array per search: counters and the search's own state)
NUM_NODES, HEAP_SIZE, GENERATED, EXPANDED, RESULT, HASH_COUNT, STAMP, DEEP = range(8)
META = 8

_FIB = np.int64(-7046029254386353131)  # 0x9E3779B97F4A7C15 as a signed 64-bit integer


@nb.njit(cache=True, nogil=True, inline="always")
def _less(nodes, a: int, b: int, deep_first: bool) -> bool:
    if nodes[a, F] != nodes[b, F]:
        return nodes[a, F] < nodes[b, F]
    if deep_first:
        if nodes[a, T] != nodes[b, T]:
            return nodes[a, T] > nodes[b, T]
        if nodes[a, CONF] != nodes[b, CONF]:
            return nodes[a, CONF] < nodes[b, CONF]
        return a < b
    if nodes[a, CONF] != nodes[b, CONF]:
        return nodes[a, CONF] < nodes[b, CONF]
    if nodes[a, T] != nodes[b, T]:
        return nodes[a, T] > nodes[b, T]
    return a < b


@nb.njit(cache=True, nogil=True)
def sift_up(heap, nodes, pos: int, deep_first: bool) -> None:
    item = heap[pos]
    while pos > 0:
        parent = (pos - 1) >> 1
        other = heap[parent]
        if not _less(nodes, item, other, deep_first):
            break
        heap[pos] = other
        nodes[other, HPOS] = pos
        pos = parent
    heap[pos] = item
    nodes[item, HPOS] = pos


@nb.njit(cache=True, nogil=True)
def _sift_down(heap, nodes, size: int, pos: int, deep_first: bool) -> None:
    item = heap[pos]
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        if child + 1 < size and _less(nodes, heap[child + 1], heap[child], deep_first):
            child += 1
        if not _less(nodes, heap[child], item, deep_first):
            break
        heap[pos] = heap[child]
        nodes[heap[pos], HPOS] = pos
        pos = child
    heap[pos] = item
    nodes[item, HPOS] = pos


@nb.njit(cache=True, nogil=True)
def node_push(heap, nodes, meta, i: int) -> None:
    size = meta[HEAP_SIZE]
    heap[size] = i
    meta[HEAP_SIZE] = size + 1
    sift_up(heap, nodes, size, meta[DEEP] != 0)


@nb.njit(cache=True, nogil=True)
def node_pop(heap, nodes, meta) -> int:
    top = heap[0]
    size = meta[HEAP_SIZE] - 1
    meta[HEAP_SIZE] = size
    if size > 0:
        heap[0] = heap[size]
        _sift_down(heap, nodes, size, np.int64(0), meta[DEEP] != 0)
    nodes[top, HPOS] = -1
    return top


@nb.njit(cache=True, nogil=True)
def reorder_deep_first(heap, nodes, meta) -> None:
    meta[DEEP] = 1
    size = meta[HEAP_SIZE]
    for pos in range(size // 2 - 1, -1, -1):
        _sift_down(heap, nodes, size, pos, np.bool_(True))


@nb.njit(cache=True, nogil=True, inline="always")
def _hash_home(key: int, mask: int) -> int:
    return int(((key * _FIB) >> 32) & mask)


@nb.njit(cache=True, nogil=True)
def hash_find(hkeys, hstamp, stamp: int, key: int) -> int:
    """Slot of ``key`` (>= 0), or ``-(empty slot) - 1`` where it would go."""
    mask = hkeys.shape[0] - 1
    s = _hash_home(key, mask)
    while hstamp[s] == stamp:
        if hkeys[s] == key:
            return s
        s = (s + 1) & mask
    return -s - 1


@nb.njit(cache=True, nogil=True)
def rehash(old_keys, old_vals, old_stamp, stamp: int, new_keys, new_vals, new_stamp) -> None:
    for s in range(old_keys.shape[0]):
        if old_stamp[s] == stamp:
            slot = -hash_find(new_keys, new_stamp, stamp, old_keys[s]) - 1
            new_keys[slot] = old_keys[s]
            new_vals[slot] = old_vals[s]
            new_stamp[slot] = stamp
