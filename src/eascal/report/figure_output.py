"""Where a figure of the report goes: embedded in the page, and for slides as files.

- :func:`report_style`: the context to draw in (Agg backend, :data:`REPORT_RC`).
- :func:`figure_html`: the HTML ``<figure>`` of a matplotlib figure with its
  PNG embedded as base64; inside :func:`figure_files` it also writes the
  figure as ``NAME.png`` and ``NAME.pdf`` into a folder (``eascal report
  --figures DIR``), each file atomically (:func:`eascal.io.atomic_output`).

The name of each figure says what it shows (``offsets_found_vs_true``); the
figure modules choose it, this module only writes it.
"""

from __future__ import annotations

import base64
import contextvars
import io
from contextlib import contextmanager
from pathlib import Path

from eascal.report.formatting import escape

__all__ = ["FILE_DPI", "PAGE_DPI", "REPORT_RC", "figure_files", "figure_html", "report_style"]

#: matplotlib settings of the report's figures (:func:`report_style`).
REPORT_RC = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10, "legend.fontsize": 8.5,
             "axes.spines.top": False, "axes.spines.right": False, "axes.grid": True,
             "grid.alpha": 0.3, "grid.linewidth": 0.6, "figure.facecolor": "white",
             "savefig.facecolor": "white"}

#: Resolution of the PNG in the page (screen) and of the PNG files (slides).
PAGE_DPI, FILE_DPI = 110, 150

# The folder of --figures while a page is rendered; None: the page only.
_FOLDER: contextvars.ContextVar = contextvars.ContextVar("figure folder", default=None)


def report_style():
    """The context to draw the report's figures in: Agg backend, :data:`REPORT_RC`.

    Examples
    --------
    >>> import matplotlib
    >>> with report_style():
    ...     matplotlib.rcParams["axes.titlesize"]
    11.0
    """
    import matplotlib

    matplotlib.use("Agg")
    return matplotlib.rc_context(REPORT_RC)


@contextmanager
def figure_files(folder):
    """Within this context every :func:`figure_html` also writes its figure
    into ``folder`` (an existing folder; None: no files).

    Examples
    --------
    >>> import os, tempfile
    >>> from eascal.report.plotting import figure
    >>> with tempfile.TemporaryDirectory() as tmp, figure_files(tmp):
    ...     _ = figure_html(figure()[0], "empty_axes", "an empty plot", "Nothing.")
    ...     sorted(os.listdir(tmp))
    ['empty_axes.pdf', 'empty_axes.png']
    """
    token = _FOLDER.set(None if folder is None else Path(folder))
    try:
        yield
    finally:
        _FOLDER.reset(token)


def _write_files(fig, folder: Path, name: str) -> None:
    from eascal.io import atomic_output

    for ext in ("png", "pdf"):
        with atomic_output(folder / f"{name}.{ext}") as temp:
            fig.savefig(temp, format=ext, dpi=FILE_DPI)


def _png(fig) -> tuple[str, int, int]:
    """The figure as base64 PNG and its pixel size."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=PAGE_DPI)
    data = buffer.getvalue()
    width, height = (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big"))
    return base64.b64encode(data).decode("ascii"), width, height


def figure_html(fig, name: str, alt: str, caption: str) -> str:
    """The figure as an HTML ``<figure>`` with its PNG embedded; closes it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    name : str
        The file name stem under :func:`figure_files` (letters, digits, ``_``).
    alt : str
        Plain text, escaped here.
    caption : str
        HTML.

    Examples
    --------
    >>> from eascal.report.plotting import figure
    >>> figure_html(figure()[0], "empty", "an empty plot", "Nothing.")[:58]
    '<figure id="figure-empty"><img src="data:image/png;base64,'
    """
    import matplotlib.pyplot as plt

    try:
        folder = _FOLDER.get()
        if folder is not None:
            _write_files(fig, folder, name)
        data, width, height = _png(fig)
    finally:
        plt.close(fig)
    return (f'<figure id="figure-{escape(name)}"><img src="data:image/png;base64,{data}" '
            f'width="{width}" height="{height}" alt="{escape(alt)}"><figcaption>{caption}'
            "</figcaption></figure>")
