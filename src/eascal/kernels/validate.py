"""The checks of the data contract over decoded hit columns, in one pass.

:func:`check_hit_rows` is what a reader runs on the columns of one block of
rows (a Parquet row group): it maps the detector ids to geometry indices,
checks the times and charges, finds where the events start, checks that no
detector is hit twice in an event, and writes the hits straight into the
output columns. It only says *whether* a block breaks the contract (a
fault code): the reader that calls it words the error (eascal.io).

The state carried from block to block (``state``) and the extremes of the
block (``int_extremes``, ``float_extremes``, to compare with the file's
statistics) are plain arrays, so that the kernel stays one numba function
over plain arrays.
"""

import numpy as np
from numba import njit

#: Fault codes of :func:`check_hit_rows` (0: the block is clean).
CLEAN, UNKNOWN_DETECTOR, NOT_FINITE_TIME, NOT_FINITE_CHARGE, DUPLICATE_HIT = range(5)

#: Slots of ``state``: events found so far, the id of the last one, whether
#: the next row may continue that event (0 at the start of each file: an
#: event never spans two files) and whether the event ids have kept
#: increasing (1) so far, across files too.
N_EVENTS, LAST_ID, HAS_LAST, INCREASING = range(4)
STATE_SIZE = 4


def new_state():
    """The ``state`` of :func:`check_hit_rows` before the first block.

    >>> new_state().tolist()
    [0, 0, 0, 1]
    """
    state = np.zeros(STATE_SIZE, dtype=np.int64)
    state[INCREASING] = 1
    return state


@njit(cache=True, nogil=True)
def _index_of(d, lut_base, lut, sorted_ids, order):
    """Geometry index of detector id ``d``, or -1 when the geometry lacks it."""
    if lut.size:
        k = d - lut_base
        if k < 0 or k >= lut.size:
            return -1
        return lut[k]
    lo, hi = 0, sorted_ids.size
    while lo < hi:  # the first sorted id >= d
        mid = (lo + hi) >> 1
        if sorted_ids[mid] < d:
            lo = mid + 1
        else:
            hi = mid
    if lo == sorted_ids.size or sorted_ids[lo] != d:
        return -1
    return order[lo]


@njit(cache=True, nogil=True)
def check_hit_rows(event_id, detector_id, time_ns, charge, lut_base, lut, sorted_ids, order,
                   out_index, out_time, out_charge, first, event_starts, event_ids, state,
                   last_event, int_extremes, float_extremes):
    """Check one block of hit rows and write it into the output columns.

    Parameters
    ----------
    event_id, detector_id : integer arrays, one per row
    time_ns : float64 array
    charge : float64 array, or empty when no charge is read
    lut_base, lut : int, int32 array
        Dense table of geometry indices (-1 for none) of the ids
        ``lut_base + k``; empty to look the ids up in ``sorted_ids``.
    sorted_ids, order : int64 arrays
        The geometry's ids sorted, and the index of each.
    out_index, out_time, out_charge : output columns (int32, float64, float64)
        Written at rows ``first…``; ``out_charge`` empty when no charge.
    event_starts, event_ids : int64 arrays
        Receive the first output row and the id of every event that starts
        in the block, from position 0 (room for one per row).
    state : int64 array of STATE_SIZE
        Carried from block to block (:func:`new_state`).
    last_event : int64 array, one per detector
        The last event (a count) that hit each detector; -1 at first.
    int_extremes : int64 array of 4
        Receives min and max of ``event_id`` and of ``detector_id``.
    float_extremes : float64 array of 4
        Receives min and max of ``time_ns`` and of ``charge``.

    Returns
    -------
    (int, int)
        The fault code and the row of the block it is at (-1 when clean).
    """
    n = event_id.size
    with_charge = charge.size > 0
    n_events = state[N_EVENTS]
    n_before = n_events
    last_id = state[LAST_ID]
    has_last = state[HAS_LAST] != 0
    increasing = state[INCREASING] != 0
    e_lo = e_hi = np.int64(event_id[0])
    d_lo = d_hi = np.int64(detector_id[0])
    t_lo = t_hi = time_ns[0]
    c_lo = c_hi = charge[0] if with_charge else 0.0
    for i in range(n):
        e = np.int64(event_id[i])
        d = np.int64(detector_id[i])
        t = time_ns[i]
        index = _index_of(d, lut_base, lut, sorted_ids, order)
        if index < 0:
            return UNKNOWN_DETECTOR, i
        if not np.isfinite(t):
            return NOT_FINITE_TIME, i
        if not has_last or e != last_id:
            if n_events and e <= last_id:
                increasing = False
            event_starts[n_events - n_before] = first + i
            event_ids[n_events - n_before] = e
            n_events += 1
            last_id = e
            has_last = True
        if last_event[index] == n_events - 1:
            return DUPLICATE_HIT, i
        last_event[index] = n_events - 1
        out_index[first + i] = index
        out_time[first + i] = t
        e_lo, e_hi = min(e_lo, e), max(e_hi, e)
        d_lo, d_hi = min(d_lo, d), max(d_hi, d)
        t_lo, t_hi = min(t_lo, t), max(t_hi, t)
        if with_charge:
            c = charge[i]
            if not np.isfinite(c):
                return NOT_FINITE_CHARGE, i
            out_charge[first + i] = c
            c_lo, c_hi = min(c_lo, c), max(c_hi, c)
    state[N_EVENTS] = n_events
    state[LAST_ID] = last_id
    state[HAS_LAST] = 1
    state[INCREASING] = 1 if increasing else 0
    int_extremes[0], int_extremes[1] = e_lo, e_hi
    int_extremes[2], int_extremes[3] = d_lo, d_hi
    float_extremes[0], float_extremes[1] = t_lo, t_hi
    float_extremes[2], float_extremes[3] = c_lo, c_hi
    return CLEAN, -1
