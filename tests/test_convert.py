"""Tests of eascal.io.convert and eascal.cli.convert: every pair of formats
round-trips exactly, a bad input or an interruption leaves no output, and the
``eascal convert`` options (add_parser / run) parse, check and document
themselves.

Hits are built in the tests with float64 times that a float32 or a short
decimal text would change (0.1 + 0.2, 1e4 + 1/3, 5e-324), so that "equal"
means bit for bit.
"""

from __future__ import annotations

import argparse

import numpy as np
import pytest

pytest.importorskip("uproot")
pytest.importorskip("awkward")

from eascal.cli import convert as conv  # noqa: E402 - after the skip
from eascal import io  # noqa: E402
from eascal.io.convert import convert  # noqa: E402
from eascal.errors import InputError  # noqa: E402
from eascal.geometry import ArrayGeometry  # noqa: E402
from eascal.hits import Hits  # noqa: E402
from eascal.textformat import count  # noqa: E402

from helpers import assert_hits_equal


@pytest.fixture
def geometry():
    return ArrayGeometry(50 + np.arange(8), np.arange(8.0), np.ones(8))


def random_hits(seed, n_events, geometry, *, charge=True):
    rng = np.random.default_rng(seed)
    counts = rng.integers(1, 5, n_events)
    event_id = rng.permutation(4 * n_events)[:n_events]
    detector_index = np.concatenate([rng.permutation(len(geometry))[:c] for c in counts])
    time_ns = rng.normal(0.0, 100.0, counts.sum())
    time_ns[:3] = [0.1 + 0.2, 1e4 + 1.0 / 3.0, 5e-324]
    q = rng.exponential(2.0, counts.sum()) if charge else None
    return Hits.from_rows(np.repeat(event_id, counts), detector_index, time_ns, q,
                          n_detectors=len(geometry))



# Each format: the file name and the layout to read and write it with.
FORMATS = {
    "parquet": ("h.parquet", None),
    "root-flat": ("h.root", None),
    "root-jagged": ("h.root", io.RootLayout(kind="jagged")),
    "csv": ("h.csv", None),
}


def write_as(fmt, hits, geometry, directory):
    name, layout = FORMATS[fmt]
    directory.mkdir(exist_ok=True)
    path = directory / name
    if fmt == "parquet":
        io.write_hits(hits, geometry, path, row_group_size=7)
    elif fmt == "csv":
        io.write_hits_csv(hits, geometry, path)
    else:
        io.write_hits_root(hits, geometry, path, layout)
    return path, layout


def listing(directory):
    return sorted(p.name for p in directory.iterdir())


# ============================================================ round trips
@pytest.mark.parametrize("dst_fmt", list(FORMATS))
@pytest.mark.parametrize("src_fmt", list(FORMATS))
def test_every_pair_round_trips_exactly(tmp_path, geometry, src_fmt, dst_fmt):
    hits = random_hits(1, 60, geometry)
    src, src_layout = write_as(src_fmt, hits, geometry, tmp_path / "src")
    name, dst_layout = FORMATS[dst_fmt]
    (tmp_path / "dst").mkdir()
    dst = tmp_path / "dst" / name
    done = convert(src, dst, geometry, src_layout=src_layout, dst_layout=dst_layout,
                        chunk_hits=13)
    assert (done.n_events, done.n_hits, done.has_charge) == (hits.n_events, hits.n_hits, True)
    assert done.n_chunks >= hits.n_hits // 13
    assert_hits_equal(io.read_hits(dst, geometry, layout=dst_layout), hits)
    # ... and back again.
    back = tmp_path / "back" / FORMATS[src_fmt][0]
    (tmp_path / "back").mkdir()
    convert(dst, back, geometry, src_layout=dst_layout, dst_layout=src_layout)
    assert_hits_equal(io.read_hits(back, geometry, layout=src_layout), hits)
    assert listing(tmp_path / "dst") == [name]  # no temporary file left


def test_directory_source(tmp_path, geometry):
    hits = random_hits(2, 30, geometry)
    (tmp_path / "d").mkdir()
    for k in range(3):
        mask = (np.arange(30) // 10) == k
        io.write_hits(hits.select_events(mask), geometry, tmp_path / "d" / f"part-{k}.parquet")
    done = convert(tmp_path / "d", tmp_path / "all.root", geometry, chunk_hits=5)
    assert done.source_format == "parquet" and done.output_format == "root"
    assert_hits_equal(io.read_hits(tmp_path / "all.root", geometry), hits)


def test_renamed_branches_both_ways(tmp_path, geometry):
    hits = random_hits(3, 20, geometry)
    layout = io.RootLayout(tree="T", kind="jagged", event_id="evt", detector_id="pmt",
                           time_ns="t", charge="q")
    src, _ = write_as("parquet", hits, geometry, tmp_path)
    convert(src, tmp_path / "h.root", geometry, dst_layout=layout)
    assert io.root_branches(tmp_path / "h.root", "T") == ["evt", "n_hits", "pmt", "t", "q"]
    convert(tmp_path / "h.root", tmp_path / "back.csv", geometry, src_layout=layout)
    assert_hits_equal(io.read_hits(tmp_path / "back.csv", geometry), hits)


def test_without_charge(tmp_path, geometry):
    hits = random_hits(4, 10, geometry)
    src, _ = write_as("parquet", hits, geometry, tmp_path)
    done = convert(src, tmp_path / "h.root", geometry, use_charge=False)
    assert not done.has_charge
    assert io.root_branches(tmp_path / "h.root") == ["event_id", "detector_id", "time_ns"]
    # A layout that asks for a charge branch the conversion does not carry.
    with pytest.raises(InputError, match="names a charge branch 'q'"):
        convert(src, tmp_path / "other.root", geometry, use_charge=False,
                     dst_layout=io.RootLayout(charge="q"))
    assert not (tmp_path / "other.root").exists()


def test_layout_for_an_output_that_is_not_root(tmp_path, geometry):
    src, _ = write_as("parquet", random_hits(5, 5, geometry), geometry, tmp_path)
    with pytest.raises(InputError, match="not a .root file"):
        convert(src, tmp_path / "h.csv", geometry, dst_layout=io.RootLayout())
    assert listing(tmp_path) == ["h.parquet"]


# =========================================================== no output
def bad_source(fmt, tmp_path, geometry):
    """A source whose last event has a detector id outside the geometry, so
    that several chunks were written before the fault is met."""
    hits = random_hits(6, 40, geometry, charge=False)
    wide = ArrayGeometry(np.append(geometry.detector_id, 999), np.arange(9.0), np.zeros(9))
    index = hits.detector_index.copy()
    index[-1] = 8  # detector 999: in `wide`, not in `geometry`
    spoilt = Hits(hits.event_offsets, index, hits.time_ns, hits.event_id)
    return write_as(fmt, spoilt, wide, tmp_path / "src")


@pytest.mark.parametrize("dst_fmt", list(FORMATS))
@pytest.mark.parametrize("src_fmt", ["parquet", "root-jagged", "csv"])
def test_bad_input_leaves_no_output(tmp_path, geometry, src_fmt, dst_fmt):
    src, src_layout = bad_source(src_fmt, tmp_path, geometry)
    (tmp_path / "dst").mkdir()
    name, dst_layout = FORMATS[dst_fmt]
    with pytest.raises(InputError) as info:
        convert(src, tmp_path / "dst" / name, geometry, src_layout=src_layout,
                     dst_layout=dst_layout, chunk_hits=4)
    assert "999 is not in the geometry" in str(info.value)
    assert listing(tmp_path / "dst") == []


def test_interrupt_keeps_the_old_output(tmp_path, geometry, monkeypatch):
    src, _ = write_as("parquet", random_hits(7, 40, geometry), geometry, tmp_path / "src")
    (tmp_path / "dst").mkdir()
    dst = tmp_path / "dst" / "h.root"
    dst.write_bytes(b"old")
    written = []
    original = io.HitsWriter.write

    def write_then_interrupt(self, hits):
        written.append(hits.n_hits)
        if len(written) == 3:  # two chunks reached the temporary file
            raise KeyboardInterrupt
        return original(self, hits)

    monkeypatch.setattr(io.HitsWriter, "write", write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        convert(src, dst, geometry, chunk_hits=5)
    assert len(written) == 3
    assert listing(tmp_path / "dst") == ["h.root"]
    assert dst.read_bytes() == b"old"


def test_unwritable_output_fails_before_reading(tmp_path, geometry):
    src, _ = write_as("parquet", random_hits(8, 5, geometry), geometry, tmp_path)
    with pytest.raises(InputError, match="cannot write here"):
        convert(src, tmp_path / "missing" / "h.csv", geometry)


# ============================================================== command
class _Parser(argparse.ArgumentParser):
    """As eascal.cli's parser: usage errors raise InputError."""

    def error(self, message):
        raise InputError(message)


def parser():
    return conv.add_parser(_Parser(prog="eascal").add_subparsers(parser_class=_Parser))


def test_every_option_is_documented():
    p = parser()
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help and len(action.help) > 15, action.dest
    text = p.format_help()
    for option in ("--geometry", "--tree", "--layout", "--branch", "--out-tree", "--out-layout",
                   "--out-branch", "--no-charge", "--chunk-hits", "SRC", "DST"):
        assert option in text
    assert "eascal convert daq.root" in text  # the epilog's examples, kept as written


def test_run_converts_with_options(tmp_path, geometry, capsys, monkeypatch):
    import eascal.io.convert

    done = []
    real = eascal.io.convert.convert
    monkeypatch.setattr(eascal.io.convert, "convert",
                        lambda *a, **k: done.append(real(*a, **k)) or done[-1])
    hits = random_hits(9, 25, geometry)
    io.write_geometry(geometry, tmp_path / "g.csv")
    layout = io.RootLayout(tree="T", kind="jagged", event_id="evt", detector_id="pmt",
                           time_ns="t", charge="q")
    io.write_hits_root(hits, geometry, tmp_path / "in.root", layout)
    args = parser().parse_args([
        str(tmp_path / "in.root"), str(tmp_path / "out.root"), "--geometry",
        str(tmp_path / "g.csv"), "--tree", "T", "--layout", "jagged", "--branch", "event_id=evt",
        "--branch", "detector_id=pmt", "--branch", "time_ns=t", "--branch", "charge=q",
        "--out-tree", "flat", "--out-branch", "charge=Q", "--chunk-hits", "1e1"])
    assert args.chunk_hits == 10
    assert conv.run(args) == 0
    assert done[0].n_chunks >= hits.n_hits // 10  # --chunk-hits reached the conversion
    out = capsys.readouterr().out
    assert f"converted {count(hits.n_events)} events, {count(hits.n_hits)} hits (with charge)" in out
    back_layout = io.RootLayout(tree="flat", charge="Q")
    assert_hits_equal(io.read_hits(tmp_path / "out.root", geometry, layout=back_layout), hits)


def test_run_without_charge(tmp_path, geometry, capsys):
    hits = random_hits(10, 5, geometry)
    io.write_geometry(geometry, tmp_path / "g.csv")
    io.write_hits(hits, geometry, tmp_path / "in.parquet")
    conv.run(parser().parse_args([str(tmp_path / "in.parquet"), str(tmp_path / "out.csv"),
                                  "--geometry", str(tmp_path / "g.csv"), "--no-charge"]))
    assert "(without charge)" in capsys.readouterr().out
    assert (tmp_path / "out.csv").read_text().splitlines()[0] == "event_id,detector_id,time_ns"


@pytest.mark.parametrize("argv, words", [
    (["in.parquet", "out.root", "--tree", "T"], "--tree, --layout and --branch apply to a .root"),
    (["in.parquet", "out.csv", "--out-layout", "jagged"], "--out-tree, --out-layout and"),
    (["in.root", "out.root", "--branch", "time_ns=a", "--branch", "time_ns=b"],
     "two branches given for time_ns: 'a' and 'b'"),
])
def test_run_rejects_options_that_do_not_apply(tmp_path, geometry, argv, words):
    io.write_geometry(geometry, tmp_path / "g.csv")
    argv = [str(tmp_path / argv[0]), str(tmp_path / argv[1]), *argv[2:],
            "--geometry", str(tmp_path / "g.csv")]
    with pytest.raises(InputError, match=words):
        conv.run(parser().parse_args(argv))
    assert listing(tmp_path) == ["g.csv"]


@pytest.mark.parametrize("argv, words", [
    (["--branch", "time_ns"], "is not FIELD=NAME"),
    (["--branch", "energy=e"], "'energy' is not a field of a hit"),
    (["--out-layout", "ragged"], "invalid choice"),
    (["--chunk-hits", "0"], "must be at least 1"),
    (["--chunk-hits", "many"], "is not a whole number"),
])
def test_bad_option_values(argv, words):
    with pytest.raises(InputError, match=words):
        parser().parse_args(["a.root", "b.parquet", "--geometry", "g.csv", *argv])


def test_missing_geometry_option():
    with pytest.raises(InputError, match="--geometry"):
        parser().parse_args(["a.root", "b.parquet"])


def test_through_the_cli(tmp_path, geometry, capsys):
    # Exit 0 on success; exit 2 with one line on stderr naming the file and
    # the row for a bad input, and no output.
    from eascal import cli

    io.write_geometry(geometry, tmp_path / "g.csv")
    hits = random_hits(11, 20, geometry)
    io.write_hits(hits, geometry, tmp_path / "in.parquet")
    assert cli.main(["convert", str(tmp_path / "in.parquet"), str(tmp_path / "out.root"),
                     "--geometry", str(tmp_path / "g.csv"), "--out-layout", "jagged"]) == 0
    capsys.readouterr()
    assert_hits_equal(io.read_hits(tmp_path / "out.root", geometry,
                                   layout=io.RootLayout(kind="jagged")), hits)

    bad = tmp_path / "bad.csv"
    bad.write_text("event_id,detector_id,time_ns\n1,50,0.0\n1,51,nan\n")
    assert cli.main(["convert", str(bad), str(tmp_path / "out.parquet"),
                     "--geometry", str(tmp_path / "g.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(bad) in err and "row 1" in err and "time is nan" in err
    assert not (tmp_path / "out.parquet").exists()
    assert cli.main(["convert", str(bad), str(tmp_path / "out.parquet")]) == 2  # no --geometry
