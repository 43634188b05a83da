"""The geomagnetic pre-modulation of the azimuth distribution (Sec. 3.3).

The paper (Sec. 3.3) names two geomagnetic effects. The field bends the charged
*primaries* (the East–West effect, which it describes with a period of π and
which therefore leaves the mean direction cosines alone), and it separates the
charged *secondaries*, so that the lateral distribution gets wider and flatter
and the detection efficiency falls with the field component transverse to the
shower axis. The second one is "typically the most significant pre-modulation",
of "few percent". This module is their entry point: it gathers the field
(IGRF), a model of each effect, and what they do to the azimuths and the
mean direction cosines that the Characteristic Plane method rests on, each
from its own module (:mod:`eascal.physics.magnetic_field`,
:mod:`eascal.physics.efficiency`, :mod:`eascal.physics.premodulation`).

Which function to use
---------------------
The field, from the IGRF (the optional ``ppigrf`` package,
``pip install 'eascal[geomagnetic]'``; :mod:`eascal.physics.magnetic_field`):

- :func:`field_enu`: (B_east, B_north, B_up) in nT at a latitude, longitude,
  altitude and date, in the frame of docs/conventions.md §1.
- :func:`inclination_deg`, :func:`declination_deg`, :func:`total_intensity`,
  :func:`field_azimuth`: the usual elements of a field vector.
- :data:`YANGBAJING` (ARGO-YBJ), :data:`HAIZISHAN` (LHAASO): site presets.

Efficiency models (anything with ``efficiency(theta, phi)`` in [0, 1];
:mod:`eascal.physics.efficiency`):

- :class:`GeomagneticEfficiency`: ε(θ, φ) = 1 − η (B⊥/B)^p, the secondaries.
  Its docstring derives the harmonics it makes, their phases and their zenith
  dependence.
- :class:`EastWestModulation`: the primaries, a pure second harmonic
  1 + g cos(2φ + φ_EW); :func:`east_west_harmonics` gives it in the
  ``harmonics`` format of :class:`eascal.sim.simulation.SimulationConfig`.

A sequence of models multiplies their efficiencies.

Predictions for the showers a model lets through (numerical quadrature over
the zenith law of the incident showers, no sampling;
:mod:`eascal.physics.premodulation`):

- :func:`predicted_harmonics`: g_n, φ_n of Eq. 8 for all zeniths;
- :func:`predicted_harmonics_by_zenith`: the same per zenith bin (the
  zenith-resolved check: Eq. 8 assumes one g_1 for all θ, this model does not);
- :func:`predicted_mean_cosines`: ⟨l⟩, ⟨m⟩ (Eq. 9 needs no θ-independence here);
- :func:`predicted_premodulation_bias`: where the paper's pre-modulation step
  (Sec. 3.2, Eq. 9–11; ``calibrate(premodulation='auto')``) ends up when the
  first harmonic depends on θ, and its bias on (L, M).

For a simulator: :func:`efficiency_grid` and :func:`efficiency_table` tabulate
ε on a (θ, φ) grid for a bilinear lookup in a kernel;
:func:`interpolate_efficiency` is the plain-NumPy reference of that lookup;
:func:`sample_detected_directions` draws detected directions by accept–reject
in plain NumPy (tests, documentation).

>>> from eascal.physics.zenith import ZenithLaw
>>> predicted_harmonics(EastWestModulation(0.02), ZenithLaw(), (2,)).amplitudes
(0.02,)

References
----------
H.H. He, P. Bernardini, A.K. Calabrese Melcarne, S.Z. Chen, Astropart. Phys. 27
(2007) 528, arXiv:physics/0701291, Sec. 3.2 and 3.3.
A.A. Ivanov et al., JETP Lett. 69 (1999) 288 (the paper's Ivanov99: the
azimuthal modulation of the Yakutsk EAS rate by the geomagnetic field).
P. Bernardini et al. (ARGO-YBJ), Proc. 32nd ICRC (2011), arXiv:1110.0670:
g1 ∝ sin2θ and g2 ∝ sin²θ measured at Yangbajing, as derived here.
IGRF-14 (IAGA Working Group V-MOD): the coefficients ppigrf 2.x ships.
"""

from eascal.physics.efficiency import (
    DEFAULT_ETA,
    EastWestModulation,
    GeomagneticEfficiency,
    east_west_harmonics,
    efficiency_grid,
    efficiency_table,
    interpolate_efficiency,
)
from eascal.physics.magnetic_field import (
    HAIZISHAN,
    INSTALL_HINT,
    YANGBAJING,
    SiteLocation,
    declination_deg,
    field_azimuth,
    field_enu,
    inclination_deg,
    total_intensity,
)
from eascal.physics.premodulation import (
    PredictedHarmonics,
    PremodulationBias,
    SampledDirections,
    predicted_harmonics,
    predicted_harmonics_by_zenith,
    predicted_mean_cosines,
    predicted_premodulation_bias,
    sample_detected_directions,
)

__all__ = [
    "INSTALL_HINT",
    "SiteLocation",
    "YANGBAJING",
    "HAIZISHAN",
    "DEFAULT_ETA",
    "field_enu",
    "inclination_deg",
    "declination_deg",
    "total_intensity",
    "field_azimuth",
    "GeomagneticEfficiency",
    "EastWestModulation",
    "east_west_harmonics",
    "efficiency_grid",
    "efficiency_table",
    "interpolate_efficiency",
    "PredictedHarmonics",
    "predicted_harmonics",
    "predicted_harmonics_by_zenith",
    "predicted_mean_cosines",
    "PremodulationBias",
    "predicted_premodulation_bias",
    "SampledDirections",
    "sample_detected_directions",
]

