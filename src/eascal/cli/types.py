"""Value types of the command-line options, shared by every subcommand.

Each turns one option's text into a value or raises
``argparse.ArgumentTypeError`` with a message that names the text (the
command then exits with 2 and that one line). The option declarations of the
configurations (:func:`eascal.options.option`) name them, e.g.
``type="positive_float"``.
"""

from __future__ import annotations

import argparse

__all__ = ["positive_int", "positive_float", "non_negative_float", "at_least_one", "harmonic", "premodulation",
           "zenith_range", "front_thickness", "health_sigma", "field_branch", "time_ns"]


def positive_int(text: str) -> int:
    """A whole number ≥ 1; ``1e6`` is accepted.

    >>> positive_int("1e6")
    1000000
    >>> positive_int("0")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '0' must be at least 1
    """
    try:
        value = int(float(text)) if "e" in text.lower() else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"'{text}' must be at least 1")
    return value


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None


def positive_float(text: str) -> float:
    """A number > 0.

    >>> positive_float("1e-3")
    0.001
    >>> positive_float("-1")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '-1' must be > 0
    """
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"'{text}' must be > 0")
    return value


def non_negative_float(text: str) -> float:
    """A number ≥ 0.

    >>> non_negative_float("0")
    0.0
    >>> non_negative_float("x")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: 'x' is not a number
    """
    value = _number(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"'{text}' must be >= 0")
    return value


def at_least_one(text: str) -> float:
    """A number ≥ 1 (a factor above a median).

    >>> at_least_one("1.5")
    1.5
    >>> at_least_one("0.5")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '0.5' must be >= 1
    """
    value = _number(text)
    if not value >= 1:
        raise argparse.ArgumentTypeError(f"'{text}' must be >= 1")
    return value


def harmonic(text: str) -> tuple[int, float, float]:
    """``n:g:phi`` → (order, amplitude, phase in rad) of ``--harmonic``.

    >>> harmonic("1:0.05:0.3")
    (1, 0.05, 0.3)
    >>> harmonic("1:0.05")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '1:0.05' is not n:g:phi (order, amplitude, phase in rad), e.g. 1:0.05:0.3
    """
    try:
        n, g, phi = text.split(":")
        return int(n), float(g), float(phi)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"'{text}' is not n:g:phi (order, amplitude, phase in rad), e.g. 1:0.05:0.3") from None


def premodulation(text: str) -> str | tuple[float, float]:
    """``none``, ``auto`` or ``L,M`` of ``--premodulation``.

    >>> premodulation("auto"), premodulation("0.01,-0.02")
    ('auto', (0.01, -0.02))
    >>> premodulation("0.01")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '0.01' is not none, auto or L,M
    """
    if text in ("none", "auto"):
        return text
    try:
        big_l, big_m = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not none, auto or L,M") from None
    return (big_l, big_m)


def zenith_range(text: str) -> tuple[float, float]:
    """``MIN:MAX`` in degrees of ``--zenith-range``.

    >>> zenith_range("0:60")
    (0.0, 60.0)
    >>> zenith_range("60")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '60' is not MIN:MAX in degrees, e.g. 0:60
    """
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not MIN:MAX in degrees, e.g. 0:60") from None
    return lo, hi


def front_thickness(text: str) -> tuple[float, ...]:
    """``TAU0[:R[:B]]`` of ``--front-thickness``: one to three numbers (the
    ones left out keep the defaults of their fields).

    >>> front_thickness("1:25")
    (1.0, 25.0)
    >>> front_thickness("1:x")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '1:x' is not TAU0[:R[:B]]
    """
    parts = text.split(":")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if not 1 <= len(values) <= 3:
        raise argparse.ArgumentTypeError(f"'{text}' is not TAU0[:R[:B]]")
    return values


def health_sigma(text: str) -> float | None:
    """A number > 0, or ``off`` (None) of ``--health-sigma``.

    >>> health_sigma("4"), health_sigma("off")
    (4.0, None)
    >>> health_sigma("0")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: '0' must be > 0
    """
    if text == "off":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number or 'off'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"'{text}' must be > 0")
    return value


def field_branch(text: str) -> tuple[str, str]:
    """``FIELD=NAME`` → (field of a hit, ROOT branch name) of ``--branch``.

    >>> field_branch("time_ns=t")
    ('time_ns', 't')
    >>> field_branch("energy=e")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: 'energy' is not a field of a hit (event_id, detector_id, time_ns, charge)
    """
    from eascal.io import HIT_FIELDS

    field, sep, name = text.partition("=")
    field, name = field.strip(), name.strip()
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"'{text}' is not FIELD=NAME, e.g. time_ns=t")
    if field not in HIT_FIELDS:
        raise argparse.ArgumentTypeError(
            f"'{field}' is not a field of a hit ({', '.join(HIT_FIELDS)})")
    return field, name


def time_ns(text: str) -> int:
    """An absolute time, int ns since the Unix epoch, from an integer or ISO
    8601 (:func:`eascal.calib.windows.parse_time_ns`, the one parser).

    >>> time_ns("2026-01-01T00:00:01Z")
    1767225601000000000
    >>> time_ns("yesterday")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: time 'yesterday' is neither integer ns nor ISO 8601
    """
    from eascal.calib.windows import parse_time_ns
    from eascal.errors import InputError

    try:
        return parse_time_ns(text)
    except InputError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
