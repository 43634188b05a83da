"""Progress of long work on stderr: a tqdm bar on a terminal, lines off one.

:func:`progress_bar` is what the calibration, the readers and the
conversion count their work with (``update``, ``set_postfix``, ``close``).
Its ``enabled`` says where the progress goes:

- ``False``: nowhere (a disabled bar; the library's default);
- ``True``: a tqdm bar;
- ``None``: a tqdm bar on a terminal, nothing elsewhere;
- ``"auto"`` (:data:`AUTO`, the commands' default): a tqdm bar with its
  total and ETA on a terminal, and elsewhere (a log file, a batch job) plain
  lines, :class:`ProgressLines`: one per ``set_postfix`` (the calibration
  sets it once per update of the offsets: one line per pass) and, as the
  count grows, at most one every ``line_every_s`` seconds (reading: rows
  read and rate), never one per chunk.

:func:`progress_note` prints a line of progress that no count measures (a
stage of a command) under the same rule; :func:`compile_note` the line of
the kernels' first compilation (numba compiles a kernel on its first call
and caches it on disk: only a cold cache pays), when it happens.
"""

from __future__ import annotations

import contextlib
import sys
import time

from eascal.textformat import count

__all__ = ["AUTO", "COMPILING", "LINE_EVERY_S", "ProgressLines", "compile_note", "progress_bar",
           "progress_note"]

#: ``enabled`` of the commands: a bar on a terminal, lines elsewhere.
AUTO = "auto"
#: Off a terminal, the shortest interval between two lines of a growing count, s.
LINE_EVERY_S = 5.0
#: The line of a run whose kernels are not in numba's cache yet.
COMPILING = "compiling kernels (first run only)…"


def _format_count(value) -> str:
    return count(value) if isinstance(value, int) else f"{value:.3g}"


class ProgressLines:
    """tqdm's ``update``/``set_postfix``/``close`` as plain lines on stderr.

    Parameters
    ----------
    desc : str
        What is counted, first on each line.
    total : int, optional
        The count at the end, when known (then shown, with the percentage).
    unit : str
        The unit of the count.
    every_s : float, optional
        As the count grows, a line at most every ``every_s`` seconds (None:
        lines only at ``set_postfix``).
    file : file-like, optional
        Where the lines go (default: ``sys.stderr`` at each line).

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> lines = ProgressLines("calibrating", total=50, unit="pass", file=out)
    >>> lines.update(1)
    >>> lines.set_postfix({"largest change": "5.4 ns", "RMS": "2.1 ns"})
    >>> lines.update(1); lines.close()
    >>> print(out.getvalue().replace(lines.elapsed_text(), "T"), end="")
    calibrating: pass 1/50, largest change 5.4 ns, RMS 2.1 ns, T
    >>> reading = ProgressLines("reading", total=4_000, unit="hits", every_s=0.0, file=out)
    >>> reading.update(1_000)
    >>> out.getvalue().splitlines()[-1].startswith("reading: 1,000/4,000 hits (25%), ")
    True
    """

    disable = False

    def __init__(self, desc: str, total=None, unit: str = "it", every_s: float | None = None,
                 file=None):
        self.desc, self.total, self.unit, self.every_s = desc, total, unit, every_s
        self.file = file
        self.n = 0
        self.start = self.last_line = time.perf_counter()

    def __enter__(self) -> "ProgressLines":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n=1) -> None:
        """Count ``n`` more; a line if ``every_s`` has passed since the last."""
        self.n += n
        if self.every_s is not None and time.perf_counter() - self.last_line >= self.every_s:
            rate = self.n / max(time.perf_counter() - self.start, 1e-9)
            self._line(f"{_format_count(rate)} {self.unit}/s")

    def set_postfix(self, ordered_dict=None, **kwargs) -> None:
        """A line with the values given (as tqdm shows them beside the bar)."""
        values = {**(ordered_dict or {}), **kwargs}
        self._line(", ".join(f"{key} {value}" for key, value in values.items()))

    def close(self) -> None:
        """Nothing to clear: the lines stay."""

    def elapsed_text(self) -> str:
        """The time since the start, as the lines show it."""
        return f"{time.perf_counter() - self.start:.1f} s"

    def _line(self, detail: str) -> None:
        if self.every_s is None:   # a count of steps: "pass 3/50"
            count = f"{self.unit} {self.n}" + (f"/{self.total}" if self.total else "")
        else:                      # a count of things: "1,000/4,000 hits (25%)"
            count = _format_count(self.n) + (f"/{_format_count(self.total)}"
                                             if self.total else "") + f" {self.unit}"
            if self.total:
                count += f" ({100 * self.n / self.total:.0f}%)"
        parts = [count] + ([detail] if detail else []) + [self.elapsed_text()]
        print(f"{self.desc}: {', '.join(parts)}", file=self.file or sys.stderr, flush=True)
        self.last_line = time.perf_counter()


def progress_bar(desc: str, total=None, unit: str = "it", enabled: bool | str | None = None,
                 *, line_every_s: float | None = None):
    """A progress bar on stderr: tqdm, or :class:`ProgressLines` off a terminal.

    Parameters
    ----------
    desc, total, unit
        As tqdm's.
    enabled : bool, None or "auto"
        False: a disabled bar (a no-op); True: a tqdm bar; None: a tqdm bar
        only when stderr is a terminal; ``"auto"``: a tqdm bar on a
        terminal, else :class:`ProgressLines`.
    line_every_s : float, optional
        For the lines: as the count grows, a line at most this often (None:
        lines at ``set_postfix`` only).

    Examples
    --------
    A disabled bar is a no-op; an enabled one counts (and draws on stderr):

    >>> bar = progress_bar("calibrating", total=3, unit="pass", enabled=False)
    >>> bar.update(2); bar.close()
    >>> bar.disable, bar.n
    (True, 0)
    >>> with progress_bar("calibrating", total=3, unit="pass", enabled=True) as bar:
    ...     _ = bar.update(2)
    ...     bar.disable, bar.n
    (False, 2)
    >>> type(progress_bar("reading", unit="hits", enabled="auto")).__name__  # no terminal here
    'ProgressLines'
    """
    terminal = sys.stderr.isatty()
    if enabled == AUTO:
        if not terminal:
            return ProgressLines(desc, total, unit, every_s=line_every_s)
        enabled = True
    from tqdm.auto import tqdm

    if enabled is None:
        enabled = terminal
    return tqdm(desc=desc, total=total, unit=unit, disable=not enabled, leave=False,
                file=sys.stderr, dynamic_ncols=True)


def progress_note(text: str, enabled: bool | str | None, file=None) -> None:
    """A line of progress that no count measures (a stage of a command), on
    stderr unless ``enabled`` is False; None prints it only on a terminal.

    >>> progress_note("simulating 2,000 events", False)  # quiet: nothing
    """
    if enabled is False or (enabled is None and not sys.stderr.isatty()):
        return
    print(text, file=file or sys.stderr, flush=True)


class _CompileWatch:
    """(Made a numba ``Listener`` by :func:`compile_note`.) A listener of numba's ``numba:compile`` events: the first compilation
    prints :data:`COMPILING`, each outermost one adds its time (a kernel's
    compilation includes its callees'). A kernel loaded from the cache
    sends no event: a warm run prints nothing."""

    def __init__(self, enabled, file=None):
        self.enabled, self.file = enabled, file
        self.depth, self.kernels, self.seconds, self._start = 0, 0, 0.0, 0.0

    def on_start(self, event):
        if self.depth == 0:
            if self.kernels == 0:
                progress_note(COMPILING, self.enabled, file=self.file)
            self._start = time.perf_counter()
            self.kernels += 1
        self.depth += 1

    def on_end(self, event):
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self._start


@contextlib.contextmanager
def compile_note(enabled: bool | str | None, file=None):
    """Announce the kernels' compilation within the block, on stderr (as
    :func:`progress_note`): :data:`COMPILING` when the first kernel starts
    compiling, and at the end the time they took. Nothing when every kernel
    came from numba's cache, and no time after an exception (the error is the
    run's last line). It imports numba: for the commands that run kernels.

    Yields the watch (``kernels``: kernels compiled, ``seconds``: their time).

    >>> import io
    >>> from numba import njit
    >>> out = io.StringIO()
    >>> with compile_note(True, file=out) as watch:
    ...     _ = njit(lambda x: x + 1)(1)      # a new function: compiled
    >>> lines = out.getvalue().splitlines()
    >>> lines[0], lines[1].startswith("kernels compiled in "), watch.kernels
    ('compiling kernels (first run only)…', True, 1)
    >>> with compile_note(True, file=out) as watch:
    ...     pass                               # nothing compiled: nothing printed
    >>> len(out.getvalue().splitlines()), watch.kernels
    (2, 0)
    """
    from numba.core import event

    watch = type("CompileWatch", (_CompileWatch, event.Listener), {})(enabled, file)
    event.register("numba:compile", watch)
    try:
        yield watch
    finally:
        event.unregister("numba:compile", watch)
    # Not after a failure: its one line is the last word (docs/conventions.md §5).
    if watch.kernels:
        progress_note(f"kernels compiled in {watch.seconds:.1f} s (cached: the next runs "
                      "load them)", enabled, file=file)
