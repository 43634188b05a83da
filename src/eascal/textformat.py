"""Numbers as eascal prints them in text (terminal lines, tables, figure
labels): one format everywhere.

- :func:`count`: an integer with thousands separators (``1,000,000``); files
  (CSV, JSON, Parquet) always hold the plain number.
- :func:`ns`, :func:`deg`: a time in nanoseconds and an angle in degrees,
  with their unit.

The HTML report shows the same formats through
:mod:`eascal.report.formatting`.
"""

from __future__ import annotations

__all__ = ["count", "deg", "ns"]


def count(n) -> str:
    """An integer with a comma every three digits.

    Examples
    --------
    >>> count(1_000_000), count(818419), count(-20000), count(7)
    ('1,000,000', '818,419', '-20,000', '7')
    """
    return f"{int(n):,}"


def ns(value, digits: int = 4) -> str:
    """A time in nanoseconds with ``digits`` significant digits and its unit.

    Examples
    --------
    >>> ns(0.018123), ns(2.5)
    ('0.01812 ns', '2.5 ns')
    """
    return f"{value:.{digits}g} ns"


def deg(value, digits: int = 4) -> str:
    """An angle in degrees with ``digits`` significant digits and its unit.

    Examples
    --------
    >>> deg(32.41827), deg(-5.0)
    ('32.42°', '-5°')
    """
    return f"{value:.{digits}g}°"
