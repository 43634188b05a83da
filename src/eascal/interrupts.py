"""SIGINT and SIGTERM as an exception that ends a run cleanly.

The ``eascal`` command calls :func:`install` before anything heavy is
imported: from then on SIGINT (Ctrl-C) and SIGTERM (``kill``, a batch
system's time limit) raise :class:`Interrupted` in the main thread, so that
every ``finally`` and every writer's clean-up runs (SIGTERM's default action
would kill the process without either). :class:`Interrupted` is a
``KeyboardInterrupt``: ``except Exception`` does not catch it, and Dask and
numba treat it as Ctrl-C.

Two things make the exception not enough on its own, and this module handles
both:

- Third-party code may swallow it (pyarrow, importing pandas lazily inside
  ``to_numpy``, turns it into a failed import and carries on). Every signal
  is therefore also recorded, and :func:`check` raises again for a recorded
  one: :func:`eascal.io.atomic_outputs` calls it before publishing anything,
  and the command before it returns.
- Some sections must not be split: reserving a temporary file and noting
  its name, the renames that publish a set of outputs, removing the
  temporary files. Inside :func:`held` a signal is recorded and raised only
  when the section ends. (``pthread_sigmask`` would not do: it blocks only
  the calling thread, and the kernel hands the signal to any other thread,
  whose C handler then wakes the Python handler in the main thread anyway.)

Outside the command (a library user, the tests) nothing is installed, and
:func:`held` and :func:`check` do nothing that a plain ``KeyboardInterrupt``
would not.

This module imports only the interpreter's built-ins ``_signal`` and ``sys``: it comes
before the handlers, and ``signal`` would first import ``enum``.
"""

from __future__ import annotations

import _signal
import sys

__all__ = ["SIGINT", "SIGTERM", "SIGNALS", "Interrupted", "install", "ignore", "held", "check",
           "received", "begin_run", "record_written", "written"]

SIGINT, SIGTERM = _signal.SIGINT, _signal.SIGTERM
#: The signals that end a run with clean-up (docs/conventions.md §5), by name.
SIGNALS = {SIGINT: "SIGINT", SIGTERM: "SIGTERM"}


class Interrupted(KeyboardInterrupt):
    """A run ended by the signal ``signum``.

    >>> import signal
    >>> err = Interrupted(signal.SIGTERM)
    >>> err.name, isinstance(err, KeyboardInterrupt)
    ('SIGTERM', True)
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(self.name)

    @property
    def name(self) -> str:
        """The signal's name, e.g. ``SIGINT``."""
        return SIGNALS.get(self.signum, f"signal {self.signum}")


class _State:
    """The signals received and the sections held, of this process."""

    def __init__(self):
        self.received: list[int] = []
        self.holding = 0
        self.deferred = False
        self.written: list[str] = []


_state = _State()


def _handler(signum, frame):
    _state.received.append(signum)
    if _state.holding:
        _state.deferred = True
        return
    raise Interrupted(signum)


def install() -> None:
    """Turn SIGINT and SIGTERM into :class:`Interrupted` in the main thread.

    Forgets the signals received and the outputs written before; does
    nothing outside the main thread (where Python cannot set handlers).

    >>> import os, signal
    >>> previous = [signal.getsignal(s) for s in SIGNALS]
    >>> install()
    >>> try:
    ...     os.kill(os.getpid(), signal.SIGTERM)
    ...     for _ in range(10**6): pass   # the handler runs between two bytecodes
    ... except Interrupted as err:
    ...     print(err.name, received())
    SIGTERM 15
    >>> for s, h in zip(SIGNALS, previous):
    ...     _ = signal.signal(s, h)
    >>> _state.__init__()
    """
    _state.__init__()
    try:
        for signum in SIGNALS:
            _signal.signal(signum, _handler)
    except ValueError:  # not the main thread: Python keeps the handlers it has
        return
    if getattr(sys.unraisablehook, "__wrapped__", None) is None:
        sys.unraisablehook = _quiet_unraisable(sys.unraisablehook)


def _quiet_unraisable(previous):
    """The hook of exceptions Python cannot raise (in ``__del__``, e.g. of
    llvmlite's objects while numba compiles), silent for :class:`Interrupted`:
    the signal is recorded, and :func:`check` ends the run with it at the next
    pass, chunk or commit; Python would print its traceback.

    >>> import types
    >>> seen = []
    >>> hook = _quiet_unraisable(lambda u: seen.append(type(u.exc_value).__name__))
    >>> hook(types.SimpleNamespace(exc_value=Interrupted(SIGINT)))
    >>> hook(types.SimpleNamespace(exc_value=ValueError()))
    >>> seen
    ['ValueError']
    """
    def hook(unraisable):
        if not isinstance(unraisable.exc_value, Interrupted):
            previous(unraisable)

    hook.__wrapped__ = previous
    return hook


def ignore() -> None:
    """Ignore SIGINT and SIGTERM from now on: the run is over, its outputs
    stand, and the process only exits (a signal now must not turn into a
    traceback during the interpreter's shut-down)."""
    try:
        for signum in SIGNALS:
            _signal.signal(signum, _signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass


def received() -> int | None:
    """The first signal received since :func:`install` (None: none).

    >>> received() is None
    True
    """
    return _state.received[0] if _state.received else None


def check() -> None:
    """Raise :class:`Interrupted` if a signal was received, even one whose
    exception some code swallowed.

    >>> check()   # no signal received: nothing happens
    """
    signum = received()
    if signum is not None:
        raise Interrupted(signum)


class held:
    """A section that a signal does not split: one received inside is raised
    when the section ends (after a normal end or an exception alike).

    >>> import os, signal
    >>> install()
    >>> steps = []
    >>> try:
    ...     with held():
    ...         os.kill(os.getpid(), signal.SIGINT)
    ...         for _ in range(10**5): pass
    ...         steps.append("the section ran to its end")
    ... except Interrupted as err:
    ...     steps.append(f"then {err.name}")
    >>> steps
    ['the section ran to its end', 'then SIGINT']
    >>> _ = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> _ = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    >>> _state.__init__()
    """

    def __enter__(self) -> "held":
        _state.holding += 1
        return self

    def __exit__(self, *exc) -> None:
        _state.holding -= 1
        if not _state.holding and _state.deferred:
            _state.deferred = False
            check()


def begin_run() -> None:
    """Forget the outputs published by an earlier run of this process (a
    Python caller's earlier ``eascal.cli.main``); the signals received stay.

    >>> record_written(["a.csv"]); begin_run(); written()
    []
    """
    _state.written.clear()


def record_written(paths) -> None:
    """Note outputs that were published (for the message of an interrupt
    that comes after them)."""
    _state.written.extend(str(p) for p in paths)


def written() -> list[str]:
    """The outputs published since :func:`install`, in order.

    >>> written()
    []
    """
    return list(_state.written)
