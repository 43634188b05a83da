"""Event reconstruction: what the fits of single showers give.

- :mod:`eascal.reco.selection`: :class:`EventSelection`, hit rejection, event
  cuts and the front model of every fit; the event status names.
- :mod:`eascal.reco.reconstruction`: :func:`reconstruct`, the fit of each event.
- :mod:`eascal.reco.moments`: sufficient statistics of the fitted directions.
- :mod:`eascal.reco.passes`: one pass over the events, reduced to
  per-detector sums (:func:`calibration_pass`).
- :mod:`eascal.reco.normal`: the normal equations of the offsets over a pass.
"""

from eascal.reco.moments import DirectionMoments
from eascal.reco.passes import PassStatistics, calibration_pass
from eascal.reco.reconstruction import EventFits, reconstruct
from eascal.reco.selection import STATUS_NAMES, EventSelection

__all__ = ["STATUS_NAMES", "DirectionMoments", "EventFits", "EventSelection", "PassStatistics",
           "calibration_pass", "reconstruct"]
