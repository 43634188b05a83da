"""Progress bars for long work (tqdm), shown only on a terminal."""

from __future__ import annotations

import sys


def progress_bar(desc: str, total=None, unit: str = "it", enabled: bool | None = None):
    """A tqdm bar on stderr; ``enabled=None`` shows it only when stderr is a TTY.

    A disabled bar is a no-op; an enabled one counts (and draws on stderr):

    >>> bar = progress_bar("calibrating", total=3, unit="pass", enabled=False)
    >>> bar.update(2); bar.close()
    >>> bar.disable, bar.n
    (True, 0)
    >>> with progress_bar("calibrating", total=3, unit="pass", enabled=True) as bar:
    ...     _ = bar.update(2)
    ...     bar.disable, bar.n
    (False, 2)
    """
    from tqdm.auto import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(desc=desc, total=total, unit=unit, disable=not enabled, leave=False,
                file=sys.stderr, dynamic_ncols=True)
