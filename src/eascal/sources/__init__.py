"""Where the passes of a calibration read their hits.

:func:`eascal.calib.calibrate` sees the data only through passes: fit
every event with the current offsets and return a
:class:`~eascal.reco.passes.PassStatistics` — per-detector residual sums and
the sufficient statistics of the directions, which add over disjoint sets of
events. A *pass source* (:class:`PassSource`) runs them:

- :class:`MemorySource` (:mod:`eascal.sources.memory`): hits in memory (a
  :class:`~eascal.hits.Hits`; what ``calibrate(hits, ...)`` uses). Keeps the
  per-event directions for plots.
- :class:`ParquetSource` (:mod:`eascal.sources.stream`): a hits dataset (a
  Parquet file or directory, or any other format :func:`eascal.io.iter_hits`
  reads) read again on every pass, in chunks of whole events, memory bounded
  by the chunk size (out-of-core); with ``cache_dir``, later passes read the
  columnar cache its first pass wrote (:mod:`eascal.io.hits_cache`).
- :class:`eascal.sources.distributed.DaskSource`: the partitions of a dataset on a
  ``dask.distributed`` cluster, reduced on the client.

All give the same offsets to rounding (tests/test_sources.py, tests/test_distributed.py).
:func:`as_source` turns what ``calibrate`` is given into a pass source.

The names of :mod:`eascal.sources.stream` are imported from here on first
use, so that a calibration in memory does not import the file readers.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from eascal.hits import Hits
from eascal.sources.memory import MemorySource

__all__ = [
    "PassSource", "as_source", "MemorySource", "ParquetSource", "DEFAULT_CHUNK_HITS",
    "PassArguments", "HitRows", "chunk_weights", "check_stream_config", "reduce_in_order",
    "pass_of_chunk", "prefetched",
]

#: Names of :mod:`eascal.sources.stream`, imported on first use (PEP 562).
_STREAM = frozenset({"ParquetSource", "DEFAULT_CHUNK_HITS", "PassArguments", "HitRows",
                     "chunk_weights", "check_stream_config", "reduce_in_order", "pass_of_chunk",
                     "prefetched"})


@runtime_checkable
class PassSource(Protocol):
    """What :func:`~eascal.calib.calibrate` needs of its data.

    ``selection`` is the :class:`~eascal.reco.selection.EventSelection` of
    the pass, ``weights`` the weights mode (None or ``"charge"``), ``offsets``
    (ns) and ``used`` (bool) one entry per detector of ``geometry``.

    Examples
    --------
    >>> import numpy as np
    >>> isinstance(MemorySource(Hits(np.array([0]), np.zeros(0, np.int32), np.zeros(0),
    ...                              np.zeros(0, np.int64))), PassSource)
    True
    >>> isinstance([1, 2, 3], PassSource)
    False
    """

    def check(self, geometry, config) -> None:
        """Fail early, before the first pass, on what every pass would fail on
        (``config``: the :class:`~eascal.calib.config.CalibrationConfig`)."""

    def run_pass(self, geometry, offsets, used, weights, selection, shape, vectors=None):
        """The :class:`~eascal.reco.passes.PassStatistics` of one pass over
        every event; ``shape`` is the zenith shape of the pre-modulation sums.
        With ``vectors`` (k × n_detectors), also the products of the normal
        matrix with them, computed in the same read (the 'cg' solver's
        deflation, :mod:`eascal.calib.solver`)."""

    def apply_operator(self, geometry, offsets, used, weights, selection, vectors):
        """The normal matrix applied to ``vectors`` in one pass
        (:func:`eascal.reco.normal.operator_products`)."""

    def normal_matrix(self, geometry, offsets, used, weights, selection, variance):
        """The dense normal matrix in one pass (:func:`eascal.reco.normal.normal_matrix`)."""


def as_source(data) -> PassSource:
    """A pass source for ``data``: itself if it is one, a MemorySource for Hits.

    Raises
    ------
    TypeError
        For anything else.

    Examples
    --------
    >>> import numpy as np
    >>> hits = Hits(np.array([0, 1]), np.zeros(1, np.int32), np.zeros(1), np.array([7]))
    >>> type(as_source(hits)).__name__
    'MemorySource'
    >>> as_source([1, 2, 3])
    Traceback (most recent call last):
    ...
    TypeError: cannot calibrate list: need Hits or a pass source
    """
    if isinstance(data, Hits):
        return MemorySource(data)
    if isinstance(data, PassSource):
        return data
    raise TypeError(f"cannot calibrate {type(data).__name__}: need Hits or a pass source")


def __getattr__(name):
    if name in _STREAM:
        from eascal.sources import stream

        value = getattr(stream, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'eascal.sources' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _STREAM)
