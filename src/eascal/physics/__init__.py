"""The physics the method rests on, one product per module.

- :mod:`eascal.physics.harmonics`: azimuthal harmonic analysis (Eq. 5-11).
- :mod:`eascal.physics.zenith`: zenith-angle laws and their moments.
- :mod:`eascal.physics.floor`: the statistical floor of a calibration, and
  :mod:`eascal.physics.residual_term` its residual term.
- :mod:`eascal.physics.geomagnetic`: the geomagnetic pre-modulation, the
  entry to :mod:`eascal.physics.magnetic_field` (the IGRF field),
  :mod:`eascal.physics.efficiency` (the detection efficiency models) and
  :mod:`eascal.physics.premodulation` (the sky they let through).
"""
