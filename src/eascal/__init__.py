"""eascal: off-line timing calibration of extensive-air-shower arrays.

The method is that of H.H. He, P. Bernardini, A.K. Calabrese Melcarne and
S.Z. Chen, *Detector time offset and off-line calibration in EAS experiments*,
Astropart. Phys. 27 (2007) 528 (arXiv:physics/0701291): the detector time
offsets bias every reconstructed direction by one Characteristic Plane (CP),
which the mean reconstructed direction cosines measure; together with the
per-detector time residuals it yields every offset from shower data alone.

Packages, in the order of the data flow (each imports only those above it):

- :mod:`eascal.kernels`: the numba kernels (import nothing from the package).
- :mod:`eascal.frame`, :mod:`eascal.geometry`, :mod:`eascal.arrays`,
  :mod:`eascal.hits`, :mod:`eascal.errors`, :mod:`eascal.runfolder`,
  :mod:`eascal.textformat`: the frame, the array, the hits, the files of a
  simulated run, numbers in text.
- :mod:`eascal.physics`: harmonics, zenith laws, the floor, geomagnetism.
- :mod:`eascal.io`: the files of the data contract.
- :mod:`eascal.reco`: the fit of each shower and the sums of a pass.
- :mod:`eascal.sources`: where the passes read the hits (memory, files, Dask).
- :mod:`eascal.calib`: the calibration itself.
- :mod:`eascal.sim`: simulated showers.
- :mod:`eascal.report`: the HTML report.
- :mod:`eascal.studies`: the paper reproduced, realism, the demo.
- :mod:`eascal.cli`: the ``eascal`` command.

The public API is importable from the top: ``from eascal import calibrate,
CalibrationConfig, ArrayGeometry, read_hits, simulate``. Importing the package
compiles nothing and imports only what is asked for; numba kernels compile on
first use and are cached on disk.
"""

__version__ = "0.1.0"

from eascal.errors import InputError

#: Public names imported on first use (PEP 562), by the module that holds them:
#: ``import eascal`` stays light (no numpy), which the command's entry needs to
#: install its signal handlers first (eascal.cli.entry).
_LAZY = {
    "C_M_PER_NS": "eascal.frame", "ArrayGeometry": "eascal.geometry", "Hits": "eascal.hits",
    "CalibrationConfig": "eascal.calib", "CalibrationResult": "eascal.calib",
    "calibrate": "eascal.calib",
    "EventSelection": "eascal.reco", "EventFits": "eascal.reco", "reconstruct": "eascal.reco",
    "SimulationConfig": "eascal.sim", "Simulation": "eascal.sim", "simulate": "eascal.sim",
    "read_geometry": "eascal.io", "read_hits": "eascal.io", "iter_hits": "eascal.io",
    "read_offsets": "eascal.io", "read_events": "eascal.io", "write_hits": "eascal.io",
    "RootLayout": "eascal.io",
}

__all__ = ["__version__", "InputError", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'eascal' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
