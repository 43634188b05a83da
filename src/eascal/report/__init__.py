"""The calibration report: one self-contained HTML page from a summary JSON.

When to use what
----------------
- :func:`load_summary`: read and check the summary JSON that
  ``eascal calibrate --summary`` writes (raises :class:`~eascal.errors.InputError`
  naming the file).
- :func:`render_report`: the HTML text of the report of a summary dict, for
  example ``calibrate(...).summary()``.
- :func:`write_report`: render and write it so that the file appears whole or
  not at all (:func:`eascal.io.atomic_output`).

The page is one file with nothing outside it: every figure is a PNG embedded
as base64, the style sheet is inline, there are no scripts, and a
Content-Security-Policy forbids loading anything but ``data:`` images, so that
the report opens offline, can be mailed, and shows the same everywhere.

It shows the headline numbers (CP, floor, passes, pre-modulation, counts), the
offsets on the array layout, the offsets with their errors, the residual RMS,
the azimuth distributions before and after with the harmonic model of Eq. 8,
and the tables of the summary. Optional sections of the summary are rendered
when present and left out when absent: ``truth`` (space angles against the
simulated truth), ``windows`` (offsets per time window and their jumps),
``health`` and ``selection``. Every text taken from the summary is
HTML-escaped.

Modules
-------
- :mod:`eascal.report.schema`: what a summary must hold (:func:`check_summary`,
  :func:`load_summary`) and its detector columns as arrays.
- :mod:`eascal.report.formatting`: numbers and text as the page shows them.
- :mod:`eascal.report.figures`: the matplotlib figures, embedded as PNG.
- :mod:`eascal.report.html`: the sections, cards and tables; :func:`render_report`,
  :func:`write_report`. The style sheet is the package file ``report.css``.
- :mod:`eascal.report.plotting`: the figure helpers shared with
  :mod:`eascal.studies`.

The physics the page draws lives with the physics: Eq. 8 is
:func:`eascal.physics.harmonics.harmonic_pdf`, the errors of the CP angles
:func:`eascal.frame.cp_angle_errors`. matplotlib is imported only when a
report is rendered, with the Agg backend.
"""

from __future__ import annotations

from eascal.report.html import render_report, write_report
from eascal.report.schema import REQUIRED_KEYS, check_summary, load_summary

__all__ = ["REQUIRED_KEYS", "check_summary", "load_summary", "render_report", "write_report"]
