"""Outputs that appear whole or not at all.

Use :func:`atomic_output` for one file and :func:`atomic_outputs` for a set
of files that belong together (all or none). Both write into a temporary
file next to the target, created at once (the one test of writability that
also holds for root, read-only mounts and full inodes), flush it to disk
and rename it onto the target. Every writer of :mod:`eascal.io` uses them.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

from eascal import interrupts
from eascal.errors import InputError

__all__ = ["atomic_output", "atomic_outputs", "check_writable"]


#: The target sets of the atomic_outputs blocks open now, outermost first.
_open_sets: list[list[Path]] = []


def _check_writable_target(path: Path) -> None:
    """Raise InputError unless ``path`` can be created in its directory."""
    directory = path.parent
    if not directory.exists():
        reason = f"directory '{directory}' does not exist"
    elif not directory.is_dir():
        reason = f"'{directory}' is not a directory"
    elif path.is_dir():
        reason = "the path is an existing directory"
    else:
        return
    raise InputError(f"cannot write here: {reason}", file=path)


def _reserve_temp(path: Path) -> Path:
    """Create an empty temporary file next to ``path`` and return its name.

    Creating it (rather than only checking permissions) is the one test of
    writability that also holds for root, read-only mounts and full inodes.
    The mode 0o666 lets the umask decide, as for any file the user creates.
    """
    _check_writable_target(path)
    while True:
        temp = path.with_name(f".{path.name}.tmp-{secrets.token_hex(4)}")
        try:
            fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise InputError(f"cannot write here: {err.strerror or err}", file=path) from None
        os.close(fd)
        return temp


def _sync(path: Path) -> None:
    """Flush a finished file to disk, so that the rename never publishes a
    file whose data is still only in the page cache when the machine stops."""
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _remove_quietly(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


@contextlib.contextmanager
def atomic_output(path):
    """Write one file so that it appears whole or not at all.

    Yields a temporary path in the directory of ``path`` (named
    ``.{name}.tmp-XXXXXXXX``, already created and empty); write the output
    there. On normal exit the temporary file is flushed and renamed onto
    ``path`` (``os.replace``: atomic on POSIX, an old file is replaced). On any
    exception, including ``KeyboardInterrupt`` and ``OSError`` such as a full
    disk, the temporary file is removed, ``path`` is left as it was, and the
    exception propagates. The signals of :mod:`eascal.interrupts` are held
    as in :func:`atomic_outputs`.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.

    Yields
    ------
    pathlib.Path
        The temporary file to write into.

    Raises
    ------
    InputError
        Before anything is written, when the directory of ``path`` does not
        exist, is not a directory, or does not accept a new file.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     target = Path(d) / "offsets.csv"
    ...     with atomic_output(target) as tmp:
    ...         _ = tmp.write_text("detector_id,offset_ns\\n")
    ...         print(target.exists())
    ...     print(target.read_text(), end="")
    False
    detector_id,offset_ns
    """
    with atomic_outputs([path]) as (temp,):
        yield temp


@contextlib.contextmanager
def atomic_outputs(paths):
    """Write several files all-or-nothing, like :func:`atomic_output`.

    Yields one temporary path per target, in the same order. The targets are
    replaced only if the block finishes; otherwise every temporary file is
    removed and no target is touched. Should a rename itself fail (the block
    having succeeded), the targets already renamed are removed too, so that
    no incomplete set of outputs is left behind.

    Under the ``eascal`` command (:func:`eascal.interrupts.install`), a
    SIGINT or SIGTERM received at any time before the renames publishes
    nothing, even when some library swallowed its exception; one received
    during the renames is raised once they are all done, the outputs
    standing complete. Reserving and removing the temporary files are not
    split by a signal either, so none is left behind.

    Parameters
    ----------
    paths : iterable of str or os.PathLike
        The files to write; they must be distinct.

    Yields
    ------
    list of pathlib.Path

    Raises
    ------
    InputError
        Before anything is written, when one of the targets cannot be created.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     try:
    ...         with atomic_outputs([Path(d) / "a.txt", Path(d) / "b.txt"]) as (a, b):
    ...             _ = a.write_text("a")
    ...             raise KeyboardInterrupt  # before b is written: neither appears
    ...     except KeyboardInterrupt:
    ...         pass
    ...     print(sorted(p.name for p in Path(d).iterdir()))
    []
    """
    targets = [Path(p) for p in paths]
    if len({os.path.abspath(t) for t in targets}) != len(targets):
        raise ValueError("atomic_outputs needs distinct paths")
    temps: list[Path] = []
    _open_sets.append(targets)
    try:
        for target in targets:
            # A temp created but not yet in the list would escape the clean-up.
            with interrupts.held():
                temps.append(_reserve_temp(target))
        yield list(temps)
        for temp in temps:
            _sync(temp)
        _commit(temps, targets)
    except BaseException:
        with interrupts.held():
            for temp in temps:
                _remove_quietly(temp)
        raise
    finally:
        _open_sets.pop()


def check_writable(path) -> None:
    """Raise InputError unless ``path`` can be written: the test of
    :func:`atomic_output`, run ahead of the work (a temporary file is created
    next to ``path`` and removed at once; ``path`` is not touched).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     check_writable(Path(d) / "o.csv")
    ...     print(list(Path(d).iterdir()))
    []
    >>> check_writable("no/such/dir/o.csv")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: no/such/dir/o.csv: cannot write here: directory 'no/such/dir' does not exist
    """
    _remove_quietly(_reserve_temp(Path(path)))


def _commit(temps: list[Path], targets: list[Path]) -> None:
    """Rename every temporary file onto its target: all or none.

    A signal received before the first rename (even one whose exception
    some code swallowed) publishes nothing. The renames themselves are one
    section that a signal does not split: one received during them is raised
    after the last, and the outputs stand (docs/conventions.md §5). Should a
    rename fail, the targets already renamed are removed.
    """
    with interrupts.held():
        interrupts.check()
        renamed: list[Path] = []
        try:
            for temp, target in zip(temps, targets):
                os.replace(temp, target)
                renamed.append(target)
        except BaseException:
            for target in renamed:
                _remove_quietly(target)
            raise
        if len(_open_sets) == 1:
            # Only the outermost set is published: a writer's own atomic file
            # inside it lands on a temporary file of that set.
            interrupts.record_written(targets)
