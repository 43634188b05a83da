"""Assertions shared by the I/O tests."""

from eascal import Hits, InputError
import numpy as np


def assert_input_error(info, file, *, column=None, row=None, text=None):
    """The error is an InputError of one line naming the file, column and row."""
    err = info.value
    assert type(err) is InputError
    message = str(err)
    assert "\n" not in message
    assert str(file) in message
    if column is not None:
        assert err.column == column, message
        assert f"column '{column}'" in message
    if row is not None:
        assert err.row == row, message
        assert f"row {row}" in message
    if text is not None:
        assert text in message, message


def assert_hits_equal(a: Hits, b: Hits):
    """The same hits, float64 times and charges bit for bit."""
    np.testing.assert_array_equal(a.event_offsets, b.event_offsets)
    np.testing.assert_array_equal(a.event_id, b.event_id)
    np.testing.assert_array_equal(a.detector_index, b.detector_index)
    assert a.time_ns.tobytes() == b.time_ns.tobytes()
    assert (a.charge is None) == (b.charge is None)
    if a.charge is not None:
        assert a.charge.tobytes() == b.charge.tobytes()


def assert_refused(capsys, command: str, code: int, fragment: str, out, inputs, **places):
    """Run one row of the fault matrix (tests/fault_matrix.py): ``command``,
    its {placeholders} filled from ``places`` and ``out`` (an empty folder),
    exits with ``code`` and prints one line holding ``fragment``, no
    traceback; nothing is written into ``out`` and every file under the
    folder ``inputs`` is unchanged (name, size and modification time)."""
    import shlex
    from pathlib import Path

    from eascal.cli import main

    def state():
        return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in Path(inputs).rglob("*")}

    capsys.readouterr()
    before = state()
    assert main(shlex.split(command.format(out=out, **places))) == code
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert fragment in err, err
    assert list(Path(out).iterdir()) == []          # nothing written
    assert state() == before                        # nothing the user gave is touched
