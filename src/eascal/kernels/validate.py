"""The checks of the data contract over decoded hit columns, in one pass.

:func:`check_hit_rows` is what a reader runs on the columns of one block of
rows (a Parquet row group): it maps the detector ids to geometry indices,
checks the times and charges, finds where the events start, checks that no
detector is hit twice in an event, and writes the hits straight into the
output columns. It only says *whether* a block breaks the contract (a
fault code): the reader that calls it words the error (eascal.io).
:func:`map_detector_ids` is its lookup of the detector ids alone, which
every reader's batches go through (eascal.io.validate.DetectorLookup).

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
def map_detector_ids(detector_id, lut_base, lut, sorted_ids, order, out_index, first, extremes):
    """Write the geometry index of every detector id at ``out_index[first:]``
    and the ids' min and max into ``extremes[0:2]``; return the row of the
    first id the geometry lacks, or -1.

    ``lut_base, lut, sorted_ids, order`` as in :func:`check_hit_rows`.

    >>> out, extremes = np.zeros(3, dtype=np.int32), np.zeros(2, dtype=np.int64)
    >>> ids, order = np.array([10, 12]), np.array([1, 0], dtype=np.int32)
    >>> map_detector_ids(np.array([12, 10, 12]), 10, np.array([1, -1, 0], dtype=np.int32),
    ...                  ids, order, out, 0, extremes), out.tolist(), extremes.tolist()
    (-1, [0, 1, 0], [10, 12])
    >>> map_detector_ids(np.array([10, 11]), 0, np.zeros(0, dtype=np.int32), ids, order, out, 0,
    ...                  extremes)
    1
    """
    lo = hi = np.int64(detector_id[0]) if detector_id.size else np.int64(0)
    for i in range(detector_id.size):
        d = np.int64(detector_id[i])
        if d < lo:
            lo = d
        if d > hi:
            hi = d
        if lut.size:
            k = d - lut_base
            if k < 0 or k >= lut.size or lut[k] < 0:
                return i
            out_index[first + i] = lut[k]
            continue
        a, b = 0, sorted_ids.size
        while a < b:  # the first sorted id >= d
            mid = (a + b) >> 1
            if sorted_ids[mid] < d:
                a = mid + 1
            else:
                b = mid
        if a == sorted_ids.size or sorted_ids[a] != d:
            return i
        out_index[first + i] = order[a]
    extremes[0], extremes[1] = lo, hi
    return -1


@njit(cache=True, nogil=True)
def copy_finite(values, out, first, extremes, slot):
    """Copy ``values`` to ``out[first:]`` with their min and max into
    ``extremes[slot:slot + 2]``; return the row of the first value that is
    not finite, or -1.

    >>> out, extremes = np.zeros(3), np.zeros(4)
    >>> copy_finite(np.array([2.0, -1.0, 5.0]), out, 0, extremes, 2), extremes.tolist()
    (-1, [0.0, 0.0, -1.0, 5.0])
    >>> copy_finite(np.array([2.0, np.inf]), out, 0, extremes, 0)
    1
    """
    lo = hi = values[0]
    for i in range(values.size):
        x = values[i]
        if not np.isfinite(x):
            return i
        out[first + i] = x
        if x < lo:
            lo = x
        if x > hi:
            hi = x
    extremes[slot], extremes[slot + 1] = lo, hi
    return -1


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
    sorted_ids, order : int64 and int32 arrays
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
        The checks run column by column (tight loops, one pass each over
        memory the block already holds), so that of several faults of a
        block the one reported is the first of the first check that fails.

    Examples
    --------
    Two events on detectors with ids 10 and 12 (indices 1 and 0); the
    second hits detector 12 twice:

    >>> ids, order = np.array([10, 12]), np.array([1, 0], dtype=np.int32)
    >>> lut = np.array([1, -1, 0], dtype=np.int32)
    >>> def check(event_id, detector_id):
    ...     n = len(event_id)
    ...     out_index, out_time = np.zeros(n, np.int32), np.zeros(n)
    ...     starts, found, state = np.zeros(n, np.int64), np.zeros(n, np.int64), new_state()
    ...     fault = check_hit_rows(np.array(event_id), np.array(detector_id), np.arange(n * 1.0),
    ...                            np.zeros(0), 10, lut, ids, order, out_index, out_time,
    ...                            np.zeros(0), 0, starts, found, state, np.full(2, -1),
    ...                            np.zeros(4, np.int64), np.zeros(4))
    ...     return fault, out_index.tolist(), starts[:state[N_EVENTS]].tolist()
    >>> check([7, 7, 8], [10, 12, 12])
    ((0, -1), [1, 0, 0], [0, 2])
    >>> check([7, 8, 8], [10, 12, 12])[0] == (DUPLICATE_HIT, 2)
    True
    """
    fault = check_columns(detector_id, time_ns, charge, lut_base, lut, sorted_ids, order,
                          out_index, out_time, out_charge, first, int_extremes, float_extremes)
    if fault[0] != CLEAN:
        return fault
    return check_events(event_id, out_index, first, event_starts, event_ids, state, last_event,
                        int_extremes)


@njit(cache=True, nogil=True)
def check_columns(detector_id, time_ns, charge, lut_base, lut, sorted_ids, order, out_index,
                  out_time, out_charge, first, int_extremes, float_extremes):
    """The checks of :func:`check_hit_rows` that need no other block: the
    detector ids mapped, the times and charges finite, all written at rows
    ``first…`` of the output columns (``int_extremes[2:4]`` and
    ``float_extremes`` receive their extremes). Blocks can be checked so in
    any order, in parallel; :func:`check_events` then goes through them in
    order.

    >>> ids, order = np.array([10, 12]), np.array([1, 0], dtype=np.int32)
    >>> out_index, out_time = np.zeros(2, np.int32), np.zeros(2)
    >>> check_columns(np.array([12, 10]), np.array([0.5, np.nan]), np.zeros(0), 10,
    ...               np.array([1, -1, 0], dtype=np.int32), ids, order, out_index, out_time,
    ...               np.zeros(0), 0, np.zeros(4, np.int64), np.zeros(4)) == (NOT_FINITE_TIME, 1)
    True
    """
    bad = map_detector_ids(detector_id, lut_base, lut, sorted_ids, order, out_index, first,
                           int_extremes[2:])
    if bad >= 0:
        return UNKNOWN_DETECTOR, bad
    bad = copy_finite(time_ns, out_time, first, float_extremes, 0)
    if bad >= 0:
        return NOT_FINITE_TIME, bad
    if charge.size:
        bad = copy_finite(charge, out_charge, first, float_extremes, 2)
        if bad >= 0:
            return NOT_FINITE_CHARGE, bad
    return CLEAN, -1


@njit(cache=True, nogil=True)
def check_events(event_id, out_index, first, event_starts, event_ids, state, last_event,
                 int_extremes):
    """The checks of :func:`check_hit_rows` that carry from block to block,
    on a block :func:`check_columns` has written at rows ``first…``: where
    events start, no detector twice in one (``int_extremes[0:2]`` receive
    the event ids' extremes). Blocks in order.

    >>> starts, found, state = np.zeros(3, np.int64), np.zeros(3, np.int64), new_state()
    >>> check_events(np.array([7, 7, 8]), np.array([0, 1, 0], np.int32), 0, starts, found,
    ...              state, np.full(2, -1), np.zeros(4, np.int64)), starts[:state[N_EVENTS]]
    ((0, -1), array([0, 2]))
    """
    n_events = state[N_EVENTS]
    n_before = n_events
    last_id = state[LAST_ID]
    has_last = state[HAS_LAST] != 0
    increasing = state[INCREASING] != 0
    e_lo = e_hi = np.int64(event_id[0])
    for i in range(event_id.size):
        e = np.int64(event_id[i])
        if not has_last or e != last_id:
            # The rows of a run share its id: its extremes are those of the runs.
            if n_events and e <= last_id:
                increasing = False
            event_starts[n_events - n_before] = first + i
            event_ids[n_events - n_before] = e
            n_events += 1
            last_id = e
            has_last = True
            if e < e_lo:
                e_lo = e
            if e > e_hi:
                e_hi = e
        index = out_index[first + i]
        if last_event[index] == n_events - 1:
            return DUPLICATE_HIT, i
        last_event[index] = n_events - 1
    state[N_EVENTS] = n_events
    state[LAST_ID] = last_id
    state[HAS_LAST] = 1
    state[INCREASING] = 1 if increasing else 0
    int_extremes[0], int_extremes[1] = e_lo, e_hi
    return CLEAN, -1
