"""numba kernels of eascal.

Each kernel works on plain int/float64 arrays, or on the typed records of
them (:mod:`~eascal.kernels.records`), in the units of docs/conventions.md §1, and
imports nothing from the rest of the package. They compile lazily on first
call (``cache=True`` keeps the machine code on disk); the public functions
that wrap them validate, convert and document.

- :mod:`~eascal.kernels.constants`, :mod:`~eascal.kernels.status`: the speed
  of light and the event status codes, the package's one home of each.
- :mod:`~eascal.kernels.records`: the records the kernels take and give.
- :mod:`~eascal.kernels.planefit`: the closed-form least-squares fit of one
  event's front (plane; plane plus a fitted cone slope).
- :mod:`~eascal.kernels.front`: the conical front: core, corrections, refits.
- :mod:`~eascal.kernels.ldf`: the core from the NKG likelihood of the charges.
- :mod:`~eascal.kernels.eventfit`: one event under an event selection (front,
  hit rejection, cuts).
- :mod:`~eascal.kernels.passes`: every event of a pass (reconstruction,
  per-detector sums of a calibration pass).
- :mod:`~eascal.kernels.solver`: the normal matrix of the offsets (eascal.calib.solver).
- :mod:`~eascal.kernels.moments`: the per-pass sums over the fitted directions.
- :mod:`~eascal.kernels.simulate`, :mod:`~eascal.kernels.rng`: the simulator
  and its counter-based random numbers.
- :mod:`~eascal.kernels.hits`: structural checks on hits.
- :mod:`~eascal.kernels.validate`: the checks of the data contract over the
  decoded columns of a block of rows (the Parquet row-group reader).
"""
