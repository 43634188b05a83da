"""Status codes of the event fits, and their names.

A fit gives every event one code: 0 ok; 1 fewer than 3 used hits (5 with a
fitted slope); 2 hits collinear (with a fitted slope also: the axis distance
an affine function of the positions); 3 no physical direction
(l² + m² > 1 or n < 0); and, for events that fit but fail a cut of the
selection, 4 too few hits left, 5 χ²/ndf too large, 6 zenith outside the
range. The codes are the positions of the names in :data:`STATUS_NAMES`.

>>> STATUS_NAMES[CUT_CHI2], N_STATUS
('cut_chi2', 7)
"""

#: Names of the event status codes, in the order of the codes.
STATUS_NAMES = ("ok", "too_few_hits", "collinear", "unphysical", "cut_hits", "cut_chi2",
                "cut_zenith")

OK, TOO_FEW_HITS, COLLINEAR, UNPHYSICAL, CUT_HITS, CUT_CHI2, CUT_ZENITH = range(len(STATUS_NAMES))

#: The code of an event that fitted and passed every cut.
STATUS_OK = OK
#: Number of status codes (the per-pass histogram of eascal.kernels.moments).
N_STATUS = len(STATUS_NAMES)
