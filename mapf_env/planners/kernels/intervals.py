"""Safe intervals of one cell for SIPP, read from the reservation table once per search.

The workspace's ``cells`` array holds, per cell, where its safe intervals and its compacted
reservations start (valid when column 0 equals the search's stamp); :func:`load_cell` fills them
the first time a search reaches the cell, and the lookups scan only that cell's compact rows.
"""

from __future__ import annotations

import numba as nb

from mapf_env.planners.reservation import (
    E_A,
    E_AGENT,
    E_B,
    E_KIND,
    E_NEXT,
    INF_TIME,
    KIND_STAY,
    ROLE_HARD,
    ROLE_IGNORE,
)

__all__ = ["CELL_FIELDS", "load_cell", "moves_into", "soft_stays"]

# per-cell columns of the workspace's ``cells`` array (valid when column 0 equals the stamp)
C_STAMP, C_IV_FIRST, C_IV_NUM, C_FIRST, C_SOFT, C_HMOVE, C_SMOVE = range(7)
CELL_FIELDS = 7


@nb.njit(cache=True, nogil=True)
def load_cell(cell, ent, head, role, cells, stamp, iv_lo, iv_hi, iv_best, num_iv, compact,
               num_compact, scratch):
    """Read ``cell``'s reservations once per search: append its safe intervals (the complement
    of its hard stays) to the interval pool, and copy its soft stays, hard moves and soft moves
    (in that order) into the contiguous ``compact`` pool, which later lookups scan.

    ``scratch`` is ``(4, n)``: rows 0-1 collect hard stays (sorted by start), rows 2-3 moves.
    Returns the new sizes ``(num_iv, num_compact)``.
    """
    num_hard = 0
    num_soft = 0
    num_hmove = 0
    num_smove = 0
    e = head[cell]
    while e >= 0:
        r = role[ent[e, E_AGENT]]
        if r != ROLE_IGNORE:
            a = ent[e, E_A]
            b = ent[e, E_B]
            if ent[e, E_KIND] == KIND_STAY:
                if r == ROLE_HARD:
                    # insertion sort by start time; lists are short (one entry per visit)
                    k = num_hard
                    while k > 0 and scratch[0, k - 1] > a:
                        scratch[0, k] = scratch[0, k - 1]
                        scratch[1, k] = scratch[1, k - 1]
                        k -= 1
                    scratch[0, k] = a
                    scratch[1, k] = b
                    num_hard += 1
                else:
                    compact[num_compact + num_soft, 0] = a
                    compact[num_compact + num_soft, 1] = b
                    num_soft += 1
            elif r == ROLE_HARD:
                scratch[2, num_hmove] = a
                scratch[3, num_hmove] = b
                num_hmove += 1
            else:  # soft moves fill the move rows from the far end
                last = scratch.shape[1] - 1 - num_smove
                scratch[2, last] = a
                scratch[3, last] = b
                num_smove += 1
        e = ent[e, E_NEXT]
    cells[cell, C_STAMP] = stamp
    cells[cell, C_IV_FIRST] = num_iv
    cells[cell, C_FIRST] = num_compact
    cells[cell, C_SOFT] = num_soft
    cells[cell, C_HMOVE] = num_hmove
    cells[cell, C_SMOVE] = num_smove
    num_compact += num_soft
    for k in range(num_hmove):
        compact[num_compact, 0] = scratch[2, k]
        compact[num_compact, 1] = scratch[3, k]
        num_compact += 1
    for k in range(num_smove):
        compact[num_compact, 0] = scratch[2, scratch.shape[1] - 1 - k]
        compact[num_compact, 1] = scratch[3, scratch.shape[1] - 1 - k]
        num_compact += 1

    first_iv = num_iv
    free_from = 0
    for k in range(num_hard):
        if scratch[0, k] > free_from:
            iv_lo[num_iv] = free_from
            iv_hi[num_iv] = scratch[0, k]
            iv_best[num_iv] = -1
            num_iv += 1
        if scratch[1, k] > free_from:
            free_from = scratch[1, k]
    if free_from < INF_TIME:
        iv_lo[num_iv] = free_from
        iv_hi[num_iv] = INF_TIME
        iv_best[num_iv] = -1
        num_iv += 1
    cells[cell, C_IV_NUM] = num_iv - first_iv
    return num_iv, num_compact


@nb.njit(cache=True, nogil=True)
def soft_stays(cells, compact, cell, t_from, t_to):
    """Number of (soft agent, step) pairs occupying a loaded ``cell`` at ``t_from..t_to``."""
    if t_to < t_from:
        return 0
    total = 0
    first = cells[cell, C_FIRST]
    for k in range(first, first + cells[cell, C_SOFT]):
        lo = max(compact[k, 0], t_from)
        hi = min(compact[k, 1], t_to + 1)
        if hi > lo:
            total += hi - lo
    return total


@nb.njit(cache=True, nogil=True)
def moves_into(cells, compact, cell, hard, t, source):
    """Number of hard (or soft) agents entering a loaded ``cell`` at step ``t`` from ``source``."""
    first = cells[cell, C_FIRST] + cells[cell, C_SOFT]
    count = cells[cell, C_HMOVE]
    if not hard:
        first += count
        count = cells[cell, C_SMOVE]
    total = 0
    for k in range(first, first + count):
        if compact[k, 0] == t and compact[k, 1] == source:
            total += 1
    return total
