"""The hit filter applied at read time: cuts on single hits, then one hit per detector.

A readout window records every pulse: noise, late particles and
after-pulses sit beside the shower hits, and a detector can appear more
than once in one event. :class:`HitFilter` says what the readers
(:func:`eascal.io.iter_hits`, :func:`eascal.io.read_hits` and the pass
sources built on them) keep, in this order (docs/conventions.md §5):

1. ``min_charge``: drop the hits whose charge is below it;
2. ``cut`` (a :class:`HitCut`, parsed by :func:`parse_hit_cut`): drop the
   hits of which one more column (or branch) fails a comparison;
3. ``duplicates``: what to do with a detector that is still hit more than
   once in one event: ``"error"`` (the data contract's default), keep the
   ``"first"`` (earliest) pulse or the ``"largest"`` (largest charge; ties:
   the earliest) one;
4. events left without hits are dropped.

Every step acts within one event, and the readers cut their chunks at event
boundaries: whatever the chunking (in memory, streamed, Dask partitions) the
same hits remain. What was dropped is counted per detector in a
:class:`HitTally`.

The filter runs after the checks of the file (types, nulls, unknown
detectors, non-finite values, event structure): a fault is reported
whether or not the filter would have dropped the hit.
"""

from __future__ import annotations

import operator
import re
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from eascal.errors import InputError

__all__ = ["DUPLICATE_MODES", "CUT_OPERATORS", "HitCut", "parse_hit_cut", "HitFilter",
           "HitTally", "filter_event_hits"]

#: What ``--duplicates`` accepts; the first is the default.
DUPLICATE_MODES = ("error", "first", "largest")
#: The comparisons of a hit cut, longest spelling first (for the parser).
CUT_OPERATORS = {"==": operator.eq, "!=": operator.ne, "<=": operator.le, ">=": operator.ge,
                 "<": operator.lt, ">": operator.gt}

# A column name as the formats spell it (ROOT branch paths have / and .),
# one comparison, one number; nothing is evaluated.
_CUT_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_./]*)\s*(==|!=|<=|>=|<|>)\s*"
                     r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


@dataclass(frozen=True)
class HitCut:
    """Keep a hit when ``column op value`` holds for it.

    >>> HitCut("status", ">=", 3.0).passes(np.array([1.0, 3.0, 7.0]))
    array([False,  True,  True])
    >>> str(HitCut("quality", "==", 1.0))
    'quality==1'
    """

    column: str
    op: str
    value: float

    def passes(self, values: np.ndarray) -> np.ndarray:
        """Whether each value passes the cut."""
        return CUT_OPERATORS[self.op](values, self.value)

    def __str__(self) -> str:
        return f"{self.column}{self.op}{self.value:g}"


def parse_hit_cut(text: str) -> HitCut:
    """The :class:`HitCut` of ``COLUMN OP NUMBER`` (OP one of == != < <= > >=).

    Raises
    ------
    ValueError
        For anything else (the message says what is expected).

    Examples
    --------
    >>> parse_hit_cut("status>=3")
    HitCut(column='status', op='>=', value=3.0)
    >>> parse_hit_cut("Event/HitsE/HitsE.status != 0").column
    'Event/HitsE/HitsE.status'
    >>> parse_hit_cut("__import__('os')")
    Traceback (most recent call last):
    ...
    ValueError: "__import__('os')" is not COLUMN OP NUMBER (OP one of == != < <= > >=, e.g. status>=3)
    """
    match = _CUT_RE.match(text)
    if match is None:
        raise ValueError(f"{text!r} is not COLUMN OP NUMBER (OP one of == != < <= > >=, "
                         "e.g. status>=3)")
    column, op, number = match.groups()
    return HitCut(column, op, float(number))


@dataclass(frozen=True)
class HitFilter:
    """What the readers keep of the hits (see the module docstring for the order).

    Parameters
    ----------
    duplicates : {"error", "first", "largest"}, optional
        A detector hit more than once in one event: an InputError (default),
        the earliest pulse, or the pulse of the largest charge (ties: the
        earliest; then the first in the file).
    min_charge : float, optional
        Drop hits with a charge below it (needs a charge).
    cut : HitCut, optional
        Drop hits that fail it (the column is read in addition).

    Examples
    --------
    >>> HitFilter().active, HitFilter(duplicates="first").active
    (False, True)
    >>> HitFilter(min_charge=1e-3).needs_charge, HitFilter(duplicates="largest").needs_charge
    (True, True)
    >>> HitFilter(duplicates="last")
    Traceback (most recent call last):
    ...
    ValueError: duplicates must be one of error, first, largest, not 'last'
    """

    duplicates: str = "error"
    min_charge: float | None = None
    cut: HitCut | None = None

    def __post_init__(self):
        if self.duplicates not in DUPLICATE_MODES:
            raise ValueError(f"duplicates must be one of {', '.join(DUPLICATE_MODES)}, "
                             f"not {self.duplicates!r}")

    @property
    def active(self) -> bool:
        """Whether it can drop anything (the default filter only checks)."""
        return self.duplicates != "error" or self.min_charge is not None or self.cut is not None

    @property
    def needs_charge(self) -> bool:
        return self.min_charge is not None or self.duplicates == "largest"

    @property
    def extra_column(self) -> str | None:
        """The column the sources read in addition, for the cut."""
        return None if self.cut is None else self.cut.column

    def check_charge(self, has_charge: bool, path) -> None:
        """An InputError when the filter needs a charge that the input lacks.

        >>> HitFilter(min_charge=0.5).check_charge(False, "h.csv")
        Traceback (most recent call last):
        ...
        eascal.errors.InputError: h.csv: --min-charge needs a 'charge' column
        """
        if has_charge:
            return
        if self.min_charge is not None:
            raise InputError("--min-charge needs a 'charge' column", file=path)
        if self.duplicates == "largest":
            raise InputError("--duplicates largest needs a 'charge' column", file=path)

    def describe(self) -> dict:
        """The filter as the summary JSON records it.

        >>> HitFilter("first", 0.001, parse_hit_cut("status>=3")).describe()
        {'duplicates': 'first', 'min_charge': 0.001, 'hit_cut': 'status>=3'}
        """
        return {"duplicates": self.duplicates, "min_charge": self.min_charge,
                "hit_cut": None if self.cut is None else str(self.cut)}


@dataclass
class HitTally:
    """What a :class:`HitFilter` dropped, per detector (geometry order).

    >>> tally = HitTally.empty(3)
    >>> tally.add(HitTally(np.array([1, 0, 0]), np.zeros(3, np.int64),
    ...                    np.array([0, 2, 0]), 1))
    >>> tally.totals()
    {'cut_charge': 1, 'cut_hit_cut': 0, 'repeats_dropped': 2, 'events_dropped': 1}
    """

    cut_charge: np.ndarray
    cut_hit_cut: np.ndarray
    repeats_dropped: np.ndarray
    events_dropped: int = 0
    #: The per-detector counts, in the order of the summary.
    columns: ClassVar[tuple[str, ...]] = ("cut_charge", "cut_hit_cut", "repeats_dropped")

    @classmethod
    def empty(cls, n_detectors: int) -> "HitTally":
        return cls(*(np.zeros(n_detectors, dtype=np.int64) for _ in range(3)))

    def add(self, other: "HitTally") -> None:
        """Add the counts of ``other`` (disjoint events)."""
        for name in self.columns:
            getattr(self, name).__iadd__(getattr(other, name))
        self.events_dropped += other.events_dropped

    def totals(self) -> dict:
        out = {name: int(getattr(self, name).sum()) for name in self.columns}
        out["events_dropped"] = int(self.events_dropped)
        return out

    def summary(self, hit_filter: HitFilter, detector_id) -> dict:
        """The summary JSON's ``hit_filter`` section: the filter, the totals
        and the counts per detector.

        >>> tally = HitTally.empty(2)
        >>> tally.repeats_dropped[1] = 4
        >>> tally.summary(HitFilter("first"), [10, 11])["per_detector"]["repeats_dropped"]
        [0, 4]
        """
        per = {"detector_id": [int(d) for d in detector_id]}
        per.update({name: getattr(self, name).tolist() for name in self.columns})
        return {**hit_filter.describe(), "totals": self.totals(), "per_detector": per}

    def line(self) -> str:
        """One line of the totals, for the terminal.

        >>> HitTally.empty(2).line()
        'hit filter: 0 hits below --min-charge, 0 failing --hit-cut, 0 repeats dropped, 0 events left empty'
        """
        from eascal.textformat import count

        t = {k: count(v) for k, v in self.totals().items()}
        return (f"hit filter: {t['cut_charge']} hits below --min-charge, {t['cut_hit_cut']} "
                f"failing --hit-cut, {t['repeats_dropped']} repeats dropped, "
                f"{t['events_dropped']} events left empty")


def filter_event_hits(hit_filter: HitFilter, offsets: np.ndarray, detector_index: np.ndarray,
                      time_ns: np.ndarray, charge, extra, n_detectors: int):
    """The hits of whole events that ``hit_filter`` keeps (cuts and repeats only).

    Parameters
    ----------
    hit_filter : HitFilter
    offsets : numpy.ndarray
        Start of every event and the number of hits (int64).
    detector_index, time_ns : numpy.ndarray
        Per hit.
    charge, extra : numpy.ndarray or None
        Per hit: the charge, and the values of the cut's column.
    n_detectors : int

    Returns
    -------
    keep : numpy.ndarray of bool
        Per hit. With ``duplicates="error"`` the repeats are kept (the
        caller checks them).
    tally : HitTally
        What was dropped (``events_dropped`` included: the events whose
        hits are all dropped).

    Examples
    --------
    Event 0 hits detector 1 twice (at 5 and 2 ns), event 1 has one hit below
    the charge cut:

    >>> offsets = np.array([0, 3, 4])
    >>> det, t = np.array([1, 0, 1, 2]), np.array([5.0, 1.0, 2.0, 0.0])
    >>> q = np.array([9.0, 1.0, 3.0, 0.0])
    >>> keep, tally = filter_event_hits(HitFilter("first", min_charge=0.5), offsets, det, t,
    ...                                 q, None, 3)
    >>> keep.tolist(), tally.totals()
    ([False, True, True, False], {'cut_charge': 1, 'cut_hit_cut': 0, 'repeats_dropped': 1, 'events_dropped': 1})
    >>> filter_event_hits(HitFilter("largest"), offsets, det, t, q, None, 3)[0].tolist()
    [True, True, False, True]
    """
    n = detector_index.size
    tally = HitTally.empty(n_detectors)
    keep = np.ones(n, dtype=bool)
    if hit_filter.min_charge is not None:
        # not (q >= Q) rather than q < Q: the same for finite charges, which the readers check.
        low = ~(charge >= hit_filter.min_charge)
        tally.cut_charge += np.bincount(detector_index[low], minlength=n_detectors)
        keep &= ~low
    if hit_filter.cut is not None:
        fails = keep & ~hit_filter.cut.passes(extra)
        tally.cut_hit_cut += np.bincount(detector_index[fails], minlength=n_detectors)
        keep &= ~fails
    n_events = offsets.size - 1
    event = np.repeat(np.arange(n_events), np.diff(offsets))
    if hit_filter.duplicates != "error":
        kept = np.flatnonzero(keep)
        position = kept  # file order breaks the last ties
        if hit_filter.duplicates == "first":
            order = np.lexsort((position, time_ns[kept], detector_index[kept], event[kept]))
        else:
            order = np.lexsort((position, time_ns[kept], -charge[kept], detector_index[kept],
                                event[kept]))
        ev, det = event[kept][order], detector_index[kept][order]
        new_group = np.ones(order.size, dtype=bool)
        new_group[1:] = (ev[1:] != ev[:-1]) | (det[1:] != det[:-1])
        repeat = kept[order[~new_group]]
        tally.repeats_dropped += np.bincount(detector_index[repeat], minlength=n_detectors)
        keep[repeat] = False
    before = np.diff(offsets) > 0
    after = np.bincount(event[keep], minlength=n_events) > 0
    tally.events_dropped = int(np.count_nonzero(before & ~after))
    return keep, tally
