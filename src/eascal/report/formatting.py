"""Numbers and text of the summary as the report page shows them.

Every function returns HTML that is safe to put between tags (text from the
summary is escaped), except :func:`probability_text` and :func:`mpl_text`,
which return plain text for matplotlib.

- :func:`number`: any JSON scalar; ints with thousands separators, floats with
  a few significant digits, powers of ten outside 1e-3 … 1e5, a true minus
  sign, an em dash for null/NaN.
- :func:`fixed`: a float with a fixed number of decimals (table columns).
- :func:`with_error`: ``value ± sigma`` to two significant digits of sigma.
- :func:`probability`, :func:`probability_text`: a Rayleigh probability.
- :func:`utc_text`, :func:`time_unit`: timestamps and time spans.
"""

from __future__ import annotations

import html
import math
from datetime import datetime, timezone

from eascal.textformat import count

__all__ = ["MINUS", "NA", "escape", "fixed", "is_finite", "mpl_text", "number", "probability",
           "probability_text", "time_unit", "utc_text", "with_error"]

#: The minus sign (U+2212) that replaces the hyphen of negative numbers.
MINUS = "\u2212"

#: What the page shows for a missing value (JSON null, NaN).
NA = '<span class="na">—</span>'


def escape(value) -> str:
    """``str(value)`` escaped for HTML text and attribute values.

    Examples
    --------
    >>> escape('<b class="x">&</b>')
    '&lt;b class=&quot;x&quot;&gt;&amp;&lt;/b&gt;'
    """
    return html.escape(str(value), quote=True)


def is_finite(value) -> bool:
    """True for a finite int or float (not a bool, not None, not NaN).

    Examples
    --------
    >>> is_finite(3), is_finite(float("nan")), is_finite(None), is_finite(True)
    (True, False, False, False)
    """
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _power_of_ten(mantissa: str, exponent: int) -> str:
    sign = MINUS if exponent < 0 else ""
    return f"{mantissa}\u2009×\u200910<sup>{sign}{abs(exponent)}</sup>"


def number(value, digits: int = 4) -> str:
    """A JSON scalar as HTML.

    Parameters
    ----------
    value : int, float, bool, str or None
    digits : int, optional
        Significant digits of a float.

    Returns
    -------
    str
        Ints with thousands separators; floats with ``digits`` significant
        digits, as a power of ten outside 1e-3 … 1e5; a true minus sign;
        yes/no for a bool; an em dash (:data:`NA`) for None and NaN; other
        values escaped.

    Examples
    --------
    >>> number(-20000), number(0.012345), number(None)
    ('−20,000', '0.01235', '<span class="na">—</span>')
    >>> number(2.5e-7, 2)
    '2.5\\u2009×\\u200910<sup>−7</sup>'
    """
    if value is None:
        return NA
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return count(value).replace("-", MINUS)
    if not isinstance(value, float):
        return escape(value)
    if not math.isfinite(value):
        return NA if math.isnan(value) else ("∞" if value > 0 else f"{MINUS}∞")
    if value == 0:
        return "0"
    if 1e-3 <= abs(value) < 1e5:
        return f"{value:.{digits}g}".replace("-", MINUS)
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return _power_of_ten(mantissa.replace("-", MINUS), int(exponent))


def fixed(value, decimals: int) -> str:
    """A number with ``decimals`` decimals and a true minus sign; :data:`NA`
    when it is not a finite number.

    Examples
    --------
    >>> fixed(-1.23456, 3), fixed(None, 3)
    ('−1.235', '<span class="na">—</span>')
    """
    if not is_finite(value):
        return number(None)
    return f"{value:.{decimals}f}".replace("-", MINUS)


def with_error(value, sigma, unit: str = "") -> str:
    """``value ± sigma`` rounded to two significant digits of sigma.

    A common power of ten is factored out when the larger of the two is below
    1e-2 or above 1e5; without a positive finite sigma the value alone is
    shown, as :func:`number` does.

    Parameters
    ----------
    value, sigma : float or None
    unit : str, optional
        Appended after a thin space.

    Examples
    --------
    >>> with_error(19.895, 1.66, "mrad")
    '19.9 ± 1.7\\u2009mrad'
    >>> with_error(-7.630e-3, 1.669e-3)
    '(−7.6 ± 1.7)\\u2009×\\u200910<sup>−3</sup>'
    >>> with_error(0.0124, None)
    '0.0124'
    """
    unit_html = f"\u2009{escape(unit)}" if unit else ""
    if not is_finite(value):
        return number(None)
    if not is_finite(sigma) or sigma <= 0:
        return number(float(value)) + unit_html
    exponent = int(math.floor(math.log10(max(abs(value), sigma))))
    scale = 0
    if exponent < -2 or exponent > 4:
        scale = exponent
    v, s = value / 10.0 ** scale, sigma / 10.0 ** scale
    decimals = max(0, 1 - int(math.floor(math.log10(s))))
    text = f"{v:.{decimals}f} ± {s:.{decimals}f}".replace("-", MINUS)
    if scale:
        return f"({text})\u2009×\u200910<sup>{MINUS if scale < 0 else ''}{abs(scale)}</sup>{unit_html}"
    return text + unit_html


def probability(p) -> str:
    """A probability as HTML, two significant digits; below 1e-300 (where a
    float underflows) as "< 10^−300".

    Examples
    --------
    >>> probability(0.0123), probability(0.0)
    ('0.012', '&lt;\\u200910<sup>−300</sup>')
    """
    if not is_finite(p):
        return number(None)
    if p < 1e-300:
        return "&lt;\u200910<sup>−300</sup>"
    return number(float(p), 2)


def probability_text(p) -> str:
    """:func:`probability` as plain text, for matplotlib.

    Examples
    --------
    >>> probability_text(0.0123), probability_text(0.0), probability_text(None)
    ('0.012', '<1e-300', 'n/a')
    """
    if not is_finite(p):
        return "n/a"
    if p < 1e-300:
        return "<1e-300"
    return f"{p:.2g}"


def utc_text(ns) -> str | None:
    """An int64 ns timestamp as UTC text; None when it is not a plausible
    epoch time (before 1970-01-12, for example a time since the run start).

    Examples
    --------
    >>> utc_text(1_700_000_000_000_000_000), utc_text(3_600_000_000_000)
    ('2023-11-14 22:13:20 UTC', None)
    """
    if not is_finite(ns) or ns < 1e15:
        return None
    try:
        return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    except (OverflowError, OSError, ValueError):
        return None


def time_unit(span_ns: float) -> tuple[str, float]:
    """The unit (name, ns) to show a time span in: the largest of d, h, min,
    s, ms that it covers at least twice, else µs.

    Examples
    --------
    >>> time_unit(8 * 3600e9), time_unit(1e6)
    (('h', 3600000000000.0), ('µs', 1000.0))
    """
    for unit, ns in (("d", 86400e9), ("h", 3600e9), ("min", 60e9), ("s", 1e9), ("ms", 1e6)):
        if span_ns >= 2 * ns:
            return unit, ns
    return "µs", 1e3


def mpl_text(value) -> str:
    """Text from the summary made safe for matplotlib (no mathtext).

    Examples
    --------
    >>> print(mpl_text("$5 PMT"))
    \\$5 PMT
    """
    return str(value).replace("$", r"\$")
