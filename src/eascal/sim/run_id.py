"""The run id of a simulation: what tells its files from those of another.

A simulation is fixed by its configuration (the seed included), the
geometry and, for CORSIKA showers, how they were put on the array; equal
inputs give bit-identical files (docs/conventions.md §5). :func:`run_id` is
a digest of exactly these, so that the same simulation always gets the same
id and two different ones (another seed, another array, another option)
differ. :mod:`eascal.io.run_id` writes it into the files and reads it back.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np

__all__ = ["RUN_ID_HEX_DIGITS", "run_id"]

#: Hex digits of the SHA-256 kept: 64 bits, so that two different simulations
#: share an id with a probability of ~1e-19 per pair.
RUN_ID_HEX_DIGITS = 16


def _plain(value):
    """A JSON-ready form of a configuration value (dataclasses, tuples, arrays)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def run_id(geometry, config, corsika=None, offset_changes=None) -> str:
    """The id of the simulation of ``config`` on ``geometry`` (with ``corsika``
    showers and ``offset_changes``).

    The first :data:`RUN_ID_HEX_DIGITS` hex digits of the SHA-256 of the
    canonical JSON (sorted keys, floats in full precision) of the
    configuration, the CORSIKA options, the offset changes (only when they
    change anything, so that the ids of runs without them stay as they were)
    and the detector ids and positions.

    Parameters
    ----------
    geometry : ArrayGeometry
    config : SimulationConfig
    corsika : CorsikaShowers, optional
    offset_changes : OffsetChanges, optional

    Returns
    -------
    str

    Examples
    --------
    >>> from eascal import ArrayGeometry, SimulationConfig
    >>> g = ArrayGeometry.square_grid(3, side=20.0)
    >>> a = run_id(g, SimulationConfig(seed=1))
    >>> a == run_id(g, SimulationConfig(seed=1)), a == run_id(g, SimulationConfig(seed=2))
    (True, False)
    >>> a == run_id(ArrayGeometry.square_grid(3, side=21.0), SimulationConfig(seed=1))
    False
    >>> len(a)
    16
    >>> from eascal.sim.offset_changes import OffsetChanges
    >>> a == run_id(g, SimulationConfig(seed=1), None, OffsetChanges()), a == run_id(
    ...     g, SimulationConfig(seed=1), None, OffsetChanges(drift_ns_per_day=1.0))
    (True, False)
    """
    content = {"config": _plain(config), "corsika": _plain(corsika),
               "geometry": {name: _plain(getattr(geometry, name))
                            for name in ("detector_id", "x", "y", "z")}}
    if offset_changes is not None and offset_changes.active:
        content["offset_changes"] = offset_changes.to_dict()
    canonical = json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:RUN_ID_HEX_DIGITS]
