"""The physics the method rests on, one product per module.

- :mod:`eascal.physics.harmonics`: azimuthal harmonic analysis (Eq. 5-11).
- :mod:`eascal.physics.zenith`: zenith-angle laws and their moments.
- :mod:`eascal.physics.floor`: the statistical floor of a calibration.
- :mod:`eascal.physics.geomagnetic`: the geomagnetic pre-modulation.
"""
