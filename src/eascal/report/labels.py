"""What the report calls each key of the summary, and in which unit it shows it.

:data:`LABELS` is the one table key → (label, unit, format) for the tables of
configuration, pre-modulation, health, selection, inputs, truth and windows;
:func:`label_html` and :func:`value_html` apply it. A key that the table does
not know is shown as it is written in the summary, so that nothing is hidden
from the reader when a newer eascal adds one.

Formats
-------
- ``None``: :func:`eascal.report.formatting.number` (ints with thousands
  separators, floats to four significant digits).
- an int: that many significant digits.
- ``"rad"``: an angle in radians, shown in degrees with the radians beside.
- ``"utc"``: int64 ns since the epoch, as UTC text (a list: each element).
- ``"span"``: a duration in ns, in the largest unit it covers once
  (:func:`eascal.report.formatting.time_unit`).

A null of a key in :data:`WHEN_NONE` is shown as what it means there ("off",
"zero mean").

The verdict's checks (:mod:`eascal.calib.verdict`) have their plain names in
:data:`CHECK_TITLES`.
"""

from __future__ import annotations

import math

from eascal.report.formatting import escape, fixed, is_finite, number, time_unit, utc_text

__all__ = ["CHECK_TITLES", "LABELS", "WHEN_NONE", "check_title", "label_html", "value_html"]

#: key → (label, unit, format); the label is HTML.
LABELS = {
    # calibration (CalibrationConfig)
    "premodulation": ("pre-modulation (L, M)", "", None),
    "premodulation_shape": ("pre-modulation shape", "", None),
    "tolerance_ns": ("convergence tolerance", "ns", None),
    "max_passes": ("largest number of passes", "", None),
    "min_hits": ("fewest hits for an offset", "", None),
    "min_events": ("fewest fitted events", "", None),
    "reference_detector": ("reference detector of the gauge", "", None),
    "max_premodulation_steps": ("largest number of pre-modulation updates", "", None),
    "weights": ("hit weights", "", None),
    "health_sigma": ("evidence to exclude a detector", "σ", None),
    "rate_factor": ("high-rate factor", "× median", None),
    "width_factor": ("wide-residual factor", "× median", None),
    "false_exclusion_rate": ("chance of excluding a good detector", "", None),
    "solver": ("solver", "", None),
    "selection": ("event selection", "", None),
    # event selection (SelectionConfig) and its counts
    "reject_sigma": ("hit rejection beyond", "σ", None),
    "reject_iterations": ("hit-rejection iterations", "", None),
    "min_event_hits": ("fewest hits per event", "", None),
    "max_chi2_ndf": ("largest χ²/ndf", "", None),
    "time_resolution_ns": ("time resolution σ<sub>t</sub>", "ns", None),
    "zenith_min_deg": ("smallest zenith angle θ", "°", None),
    "zenith_max_deg": ("largest zenith angle θ", "°", None),
    "max_zenith_deg": ("largest zenith angle θ", "°", None),
    "front_slope_ns_per_m": ("front slope (cone)", "ns/m", None),
    "core": ("shower core", "", None),
    "front_iterations": ("front iterations", "", None),
    "fit_front_slope": ("front slope fitted", "", None),
    "ldf_age": ("NKG age s", "", None),
    "ldf_moliere_radius_m": ("Molière radius", "m", None),
    "ldf_detector_area_m2": ("detector area", "m²", None),
    "ldf_iterations": ("core-fit iterations", "", None),
    "ldf_min_radius_m": ("smallest core distance in the LDF", "m", None),
    "front_thickness_ns": ("front thickness τ<sub>0</sub>", "ns", None),
    "front_thickness_radius_m": ("front thickness radius R", "m", None),
    "front_thickness_index": ("front thickness index b", "", None),
    "noise_window_ns": ("noise window", "ns", None),
    "front_profile": ("front profile", "", None),
    "front_profile_mode": ("front profile mode", "", None),
    "front_profile_weights": ("front profile weights", "", None),
    "rejected_hits": ("hits rejected", "", None),
    "dropped_hits": ("hits dropped (noise window)", "", None),
    "decisions_frozen_at_pass": ("cuts frozen at pass", "", None),
    "cuts": ("cuts", "", None),
    # pre-modulation section
    "mode": ("mode", "", None),
    "shape": ("shape", "", None),
    "L": ("L (mean true l)", "", None),
    "M": ("M (mean true m)", "", None),
    "sigma_L": ("σ<sub>L</sub>", "", None),
    "sigma_M": ("σ<sub>M</sub>", "", None),
    "g1": ("g<sub>1</sub>", "", None),
    "phi1_rad": ("φ<sub>1</sub>", "rad", "rad"),
    "k": ("k (Eq. 10)", "", None),
    "k_response": ("response (k<sub>L</sub>, k<sub>M</sub>)", "", None),
    "mean_sin_theta": ("⟨sin θ⟩", "", None),
    "mean_inv_sin_theta": ("⟨1/sin θ⟩", "", None),
    "steps": ("updates", "", None),
    "settled": ("settled", "", None),
    # health
    "excluded": ("excluded detectors", "", None),
    "flagged": ("flagged detectors", "", None),
    "criteria": ("criteria", "", None),
    "detector_id": ("detector", "", None),
    "reason": ("reason", "", None),
    "flag": ("flag", "", None),
    "value": ("value", "", None),
    # inputs
    "hits": ("hits", "", None),
    "geometry": ("geometry", "", None),
    "events": ("event times", "", None),
    "n_events": ("events", "", None),
    "n_hits": ("hits read", "", None),
    "n_detectors": ("detectors", "", None),
    "time_span_ns": ("first and last event", "", "utc"),
    "source": ("source", "", None),
    "kind": ("kind", "", None),
    # truth
    "rms_true_minus_found_ns": ("RMS(true − found)", "ns", None),
    "median_before": ("median space angle, before", "°", None),
    "median_after": ("median space angle, after", "°", None),
    # windows
    "length_ns": ("window length", "", "span"),
    "split_at_ns": ("split points", "", "utc"),
    "jump_sigma": ("jump threshold", "σ", None),
    "verdicts": ("verdict of each window", "", None),
}

#: What a null (None) of a key means, shown instead of a dash.
WHEN_NONE = {
    "reject_sigma": "off",
    "max_chi2_ndf": "no cut",
    "front_thickness_ns": "none",
    "noise_window_ns": "off",
    "reference_detector": "none: the offsets have zero mean",
    "front_slope_ns_per_m": "none (plane front)",
    "decisions_frozen_at_pass": "never",
    "weights": "none (equal)",
    "front_profile": "none",
}

#: The verdict's checks (eascal.calib.verdict.CHECKS) in plain words.
CHECK_TITLES = {
    "not_converged": "The iteration did not converge",
    "premodulation_unsettled": "The pre-modulation did not settle",
    "premodulation_ill_conditioned": "The pre-modulation step is ill-conditioned",
    "still_moving": "The offsets were still moving",
    "residual_width": "The time residuals are wider than the time resolution",
    "radial_pattern": "The offsets follow the distance to the array's centre",
    "detectors_excluded": "Too few detectors were calibrated",
}


def check_title(check) -> str:
    """The plain name of a verdict check (HTML); an unknown one as written.

    >>> check_title("not_converged"), check_title("new_check")
    ('The iteration did not converge', 'new_check')
    """
    return CHECK_TITLES.get(check, escape(check))


def label_html(key) -> str:
    """The label of a summary key, with its unit in parentheses (HTML).

    >>> label_html("tolerance_ns"), label_html("zenith_max_deg"), label_html("my_key")
    ('convergence tolerance (ns)', 'largest zenith angle θ (°)', 'my_key')
    """
    if key not in LABELS:
        return escape(key)
    label, unit, _ = LABELS[key]
    return f"{label} ({escape(unit)})" if unit else label


def _degrees(rad) -> str:
    return f"{fixed(math.degrees(rad), 2)}°\u2009({number(rad)}\u2009rad)"


def value_html(key, value) -> str | None:
    """A scalar or a list of scalars of ``key`` in the format of :data:`LABELS`;
    None when the format does not apply (then show it as any value).

    >>> value_html("phi1_rad", math.pi / 2)
    '90.00°\\u2009(1.571\\u2009rad)'
    >>> value_html("length_ns", 3_600_000_000_000), value_html("my_key", 3)
    ('1\\u2009h', None)
    >>> value_html("reject_sigma", None)
    '<span class="na">off</span>'
    >>> value_html("time_span_ns", [1_700_000_000_000_000_000, 1_700_000_360_000_000_000])
    '2023-11-14 22:13:20 UTC … 2023-11-14 22:19:20 UTC'
    """
    if key not in LABELS:
        return None
    if value is None and key in WHEN_NONE:
        return f'<span class="na">{WHEN_NONE[key]}</span>'
    _, _, form = LABELS[key]
    if form == "rad" and is_finite(value):
        return _degrees(value)
    if form == "span" and is_finite(value):
        unit, scale = time_unit(2.0 * float(value))   # the largest unit it covers once
        return f"{number(value / scale)}\u2009{unit}"
    if form == "utc":
        times = value if isinstance(value, list) else [value]
        if times and all(is_finite(t) for t in times):
            text = [escape(utc_text(t) or number(t)) for t in times]
            return " … ".join(text) if key == "time_span_ns" and len(text) == 2 else ", ".join(text)
    return None
