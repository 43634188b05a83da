"""Per-pass sums over the fitted events' directions (see eascal.moments).

One row of ``out`` per block of consecutive events; the blocks are fixed by
the number of events alone, so that the caller's ordered reduction over the
rows gives the same bits for any number of threads.
"""

import math

import numpy as np
from numba import njit, prange

from .status import N_STATUS, OK

N_BINS = 72
N_ORDERS = 3
# Offsets of the fields in a row.
OK_N = 0            # n_ok, Σl, Σm, Σl², Σlm, Σm²
KEPT_N = 6          # n_kept, Σv (6), Σ v_i v_j (i ≤ j, 21)
SIN = 34            # Σ sinθ, Σ 1/sinθ
SHIFTED = 36        # 4 × (n, Σv)
HARMONIC = 64       # 3 orders × (Σc, Σs, Σcc, Σss, Σcs)
HISTOGRAM = 79      # N_BINS counts
STATUS = HISTOGRAM + N_BINS
ROW = STATUS + N_STATUS

_SHIFT_L = (1.0, -1.0, 0.0, 0.0)
_SHIFT_M = (0.0, 0.0, 1.0, -1.0)


@njit(cache=True, nogil=True, inline="always")
def _vector(l, m, s, sincos, v):
    h = s * math.sqrt(max(1.0 - s * s, 0.0)) if sincos else 1.0
    v[0] = l
    v[1] = m
    v[2] = l / s
    v[3] = m / s
    v[4] = s * h
    v[5] = h


@njit(parallel=True, cache=True)
def direction_sums(status, l, m, sincos, shift, out):
    """Fill ``out`` (blocks × ROW) with the sums of the events of each block."""
    n_events = status.size
    n_blocks = out.shape[0]
    two_pi = 2.0 * math.pi
    for b in prange(n_blocks):
        row = out[b]
        v = np.empty(6)
        e_lo = (b * n_events) // n_blocks
        e_hi = ((b + 1) * n_events) // n_blocks
        for e in range(e_lo, e_hi):
            st = status[e]
            row[STATUS + st] += 1.0
            if st != OK:
                continue
            le = l[e]
            me = m[e]
            row[OK_N] += 1.0
            row[OK_N + 1] += le
            row[OK_N + 2] += me
            row[OK_N + 3] += le * le
            row[OK_N + 4] += le * me
            row[OK_N + 5] += me * me
            phi = math.atan2(me, le)
            if phi < 0.0:
                phi += two_pi
            k = int(phi / two_pi * N_BINS)
            if k >= N_BINS:
                k = N_BINS - 1
            row[HISTOGRAM + k] += 1.0
            s = math.hypot(le, me)
            if s <= 0.0:
                continue
            _vector(le, me, s, sincos, v)
            row[KEPT_N] += 1.0
            p = KEPT_N + 7
            for i in range(6):
                row[KEPT_N + 1 + i] += v[i]
                for j in range(i, 6):
                    row[p] += v[i] * v[j]
                    p += 1
            row[SIN] += s
            row[SIN + 1] += 1.0 / s
            for i in range(4):
                ls = le + _SHIFT_L[i] * shift
                ms = me + _SHIFT_M[i] * shift
                ss = math.hypot(ls, ms)
                if ss <= 0.0:
                    continue
                _vector(ls, ms, ss, sincos, v)
                q = SHIFTED + 7 * i
                row[q] += 1.0
                for j in range(6):
                    row[q + 1 + j] += v[j]
            c1 = le / s
            s1 = me / s
            c = c1
            sn = s1
            for o in range(N_ORDERS):
                if o > 0:
                    c, sn = c * c1 - sn * s1, sn * c1 + c * s1
                q = HARMONIC + 5 * o
                row[q] += c
                row[q + 1] += sn
                row[q + 2] += c * c
                row[q + 3] += sn * sn
                row[q + 4] += c * sn
