"""The paths of a command, checked before any work: no input is ever written.

:func:`check_paths` takes a command's inputs and outputs, each with the
option that names it, resolves them (relative paths, ``..``, symlinks) and
refuses, with one line that names both options and the file:

- an output that *is* an input (the same resolved path, or the same file
  under another name: a hard link);
- an output inside an input directory (a directory of hits files: every
  ``*.parquet`` in it is read, so an output there could become an input);
- an input inside an output directory (``eascal simulate --output DIR``);
- two outputs that are the same file;
- an output whose suffix does not match the format written (where the
  suffix chooses the format, one that chooses none);
- then, touching the disk last, an output that cannot be created: a
  temporary file is made and removed where it will be written
  (:func:`eascal.io.atomic.check_writable`, the test the writers use).

:func:`existing_input` checks that an input exists, as a file, a directory,
or either (a hits input). :mod:`eascal.cli.preflight` says what the inputs
and outputs of each command are.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from eascal.errors import InputError

__all__ = ["Input", "Output", "resolved", "check_paths", "existing_input", "writable_directory"]


@dataclass(frozen=True)
class Input:
    """A path a command reads.

    Parameters
    ----------
    option : str
        How the command line names it: ``"HITS"``, ``"--geometry"``, …
    path : pathlib.Path
    """

    option: str
    path: Path


@dataclass(frozen=True)
class Output:
    """A path a command writes.

    Parameters
    ----------
    option : str
        How the command line names it: ``"--output"``, ``"DST"``, …
    path : pathlib.Path
    what : str
        What is written there, for the message on a wrong suffix
        (``"the offsets CSV"``).
    suffixes : tuple of str
        The suffixes the name may end in (any letter case); empty for a
        directory.
    directory : bool
        Whether the output is a directory (of files named by the command).
    """

    option: str
    path: Path
    what: str = ""
    suffixes: tuple[str, ...] = ()
    directory: bool = False


def resolved(path) -> Path:
    """``path`` absolute, with ``..`` and symlinks resolved (it need not exist).

    Raises
    ------
    InputError
        For a symlink loop.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "hits.parquet").write_bytes(b"")
    ...     (Path(d) / "link.csv").symlink_to(Path(d) / "hits.parquet")
    ...     print(resolved(Path(d) / "sub" / ".." / "link.csv").name)
    hits.parquet
    """
    try:
        return Path(path).resolve()
    except (OSError, RuntimeError) as err:  # RuntimeError: a symlink loop (Python < 3.13)
        raise InputError(f"cannot resolve the path: {err}", file=path) from None


def _same_file(a: Path, b: Path) -> bool:
    """Whether two resolved paths are one file: equal, or one inode (a hard link)."""
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): not the same
        return False


def _inside(path: Path, directory: Path) -> bool:
    return path != directory and path.is_relative_to(directory)


def check_paths(inputs, outputs) -> None:
    """Refuse outputs that would write an input, collide, or have the wrong
    suffix; then check that each output can be created.

    Parameters
    ----------
    inputs : iterable of Input
        Those with a path of None are left out (an option not given).
    outputs : iterable of Output
        Likewise.

    Raises
    ------
    InputError
        The first fault, in the order of the module's docstring.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     hits = Path(d) / "hits.parquet"
    ...     _ = hits.write_bytes(b"")
    ...     check_paths([Input("HITS", hits)],
    ...                 [Output("--output", Path(d) / "o.csv", "the offsets CSV", (".csv",))])
    ...     check_paths([Input("HITS", hits)], [Output("--output", hits, "CSV", (".csv",))])
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: .../hits.parquet: --output and HITS name the same file (an input is never written)
    >>> check_paths([], [Output("--summary", Path("s.csv"), "the summary JSON", (".json",))])
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: s.csv: --summary writes the summary JSON: its name must end in .json
    """
    inputs = [(i, resolved(i.path)) for i in inputs if i.path is not None]
    outputs = [(o, resolved(o.path)) for o in outputs if o.path is not None]
    for out, where in outputs:
        for inp, source in inputs:
            if _same_file(where, source):
                raise InputError(f"{out.option} and {inp.option} name the same file (an input "
                                 "is never written)", file=out.path)
            if source.is_dir() and _inside(where, source):
                raise InputError(f"{out.option} lies inside the input directory of "
                                 f"{inp.option} ({inp.path}): write it elsewhere", file=out.path)
            if out.directory and _inside(source, where):
                raise InputError(f"the input {inp.option} lies inside the output directory of "
                                 f"{out.option} ({out.path})", file=inp.path)
    seen: dict[Path, Output] = {}
    for out, where in outputs:
        first = next((o for w, o in seen.items() if _same_file(where, w)), None)
        if first is not None:
            raise InputError(f"{first.option} and {out.option} name the same file",
                             file=out.path)
        seen[where] = out
    for out, _ in outputs:
        if out.suffixes and out.path.suffix.lower() not in out.suffixes:
            ends = ", ".join(out.suffixes[:-1]) + (" or " if len(out.suffixes) > 1 else "")
            raise InputError(f"{out.option} writes {out.what}: its name must end in "
                             f"{ends}{out.suffixes[-1]}", file=out.path)
    from eascal.io.atomic import check_writable

    for out, _ in outputs:
        if out.directory:
            writable_directory(out.path)
        else:
            check_writable(out.path)


def writable_directory(directory: Path) -> None:
    """Raise InputError unless files can be created in ``directory``, or in
    the nearest folder above it that exists (where it will be made).

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "a_file").write_text("x")
    ...     writable_directory(Path(d) / "run" / "new")
    ...     writable_directory(Path(d) / "a_file" / "run")
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: .../a_file/run: cannot write here: '.../a_file' is not a directory
    """
    from eascal.io.atomic import check_writable

    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise InputError("exists and is not a directory", file=directory)
    base = directory
    while not base.exists() and base.parent != base:
        base = base.parent
    if not base.is_dir():
        raise InputError(f"cannot write here: '{base}' is not a directory", file=directory)
    try:
        check_writable(base / ".eascal-write-test")
    except InputError as err:
        raise InputError(err.reason, file=directory) from None


def existing_input(item: Input, kind: str = "file") -> Path:
    """The path of ``item``, refused unless it exists as ``kind``.

    Parameters
    ----------
    item : Input
    kind : {'file', 'directory', 'any'}
        'any' for a hits input: a file, or a directory of files.

    Raises
    ------
    InputError
        Naming the path and the option.

    Examples
    --------
    >>> existing_input(Input("--events", Path("no/e.parquet")))
    Traceback (most recent call last):
    ...
    eascal.errors.InputError: no/e.parquet: no such file (--events)
    """
    path = Path(item.path)
    if not path.exists():
        what = {"file": "file", "directory": "directory"}.get(kind, "file or directory")
        raise InputError(f"no such {what} ({item.option})", file=path)
    if kind == "file" and path.is_dir():
        raise InputError(f"is a directory, expected a file ({item.option})", file=path)
    if kind == "directory" and not path.is_dir():
        raise InputError(f"is not a directory ({item.option})", file=path)
    return path
