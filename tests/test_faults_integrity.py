"""Faults of integrity (issue 12, item 3): corrupt Parquet files and a wrong truth.

Each row of FAULTS is one case of the fault matrix: a command line (with
{placeholders} for the files the fixture makes), the exit code and a fragment
of the one line on stderr. Every case also checks that no output is left.
"""

import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.cli import main
from eascal.cli.exit_codes import EXIT_BAD_INPUT
from eascal.errors import InputError
from eascal.io.parquet_integrity import DecodedCheck, check_footer
from eascal.io.run_id import RUN_ID_KEY, csv_run_id, parquet_run_id, run_id_metadata

#: Rows per row group of the faulty files: 3 row groups of a 3000-event run.
GROUP_ROWS = 100_000
#: The corruption of the issue: 1000 zeroed bytes.
ZEROED = 1000


def zero_bytes(path: Path, at: int, n: int = ZEROED) -> None:
    data = bytearray(path.read_bytes())
    data[at:at + n] = bytes(n)
    path.write_bytes(bytes(data))


def middle_of_chunk(path: Path, group: int, column: str) -> int:
    """A byte in the middle of the values of one column chunk."""
    meta = pq.ParquetFile(path).metadata.row_group(group)
    chunk = next(meta.column(j) for j in range(meta.num_columns)
                 if meta.column(j).path_in_schema == column)
    begin = min(o for o in (chunk.dictionary_page_offset, chunk.data_page_offset) if o)
    return begin + chunk.total_compressed_size // 2


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Two simulations and their hits corrupted in the ways of the issue."""
    root = tmp_path_factory.mktemp("faults")
    runs = {}
    for name, seed in (("run", 7), ("other", 8)):
        runs[name] = root / name
        assert main(["simulate", "--output", str(runs[name]), "--events", "3000",
                     "--seed", str(seed)]) == 0
    run = runs["run"]
    g = io.read_geometry(run / "geometry.csv")
    hits = io.read_hits(run / "hits.parquet", g)
    f = {"run": run, "other": runs["other"], "geometry": run / "geometry.csv", "out": root / "o"}
    f["out"].mkdir()

    # Written by eascal (page checksums), zeroed in the times of row group 2,
    # as a file and as a member of a directory.
    checked = root / "checked.parquet"
    io.write_hits(hits, g, checked, row_group_size=GROUP_ROWS,
                  metadata=run_id_metadata(parquet_run_id(run / "hits.parquet")))
    zero_bytes(checked, middle_of_chunk(checked, 2, "time_ns"))
    f["checked"] = checked
    (root / "checked_dir").mkdir()
    shutil.copy(checked, root / "checked_dir" / "part-1.parquet")
    f["checked_dir"] = root / "checked_dir"

    # Written by plain pyarrow, no checksums, uncompressed: the zeros become
    # 125 times 0.0 in a row group whose times are all above 900 ns.
    table = pq.read_table(run / "hits.parquet")
    shifted = table.set_column(2, "time_ns", pa.array(table["time_ns"].to_numpy() + 1000.0))
    plain = root / "plain.parquet"
    pq.write_table(shifted, plain, row_group_size=GROUP_ROWS, compression="none",
                   use_dictionary=False)
    zero_bytes(plain, middle_of_chunk(plain, 1, "time_ns"))
    f["plain"] = plain
    (root / "plain_dir").mkdir()
    shutil.copy(plain, root / "plain_dir" / "part-1.parquet")
    f["plain_dir"] = root / "plain_dir"

    truncated = root / "truncated.parquet"
    data = (run / "hits.parquet").read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    f["truncated"] = truncated
    footer = root / "footer.parquet"
    shutil.copy(run / "hits.parquet", footer)
    size = footer.stat().st_size
    length = int.from_bytes(footer.read_bytes()[-8:-4], "little")
    zero_bytes(footer, size - 8 - length // 2, 64)  # inside the footer's Thrift
    f["footer"] = footer

    # A truth directory whose events file is corrupt (its footer intact).
    bad_truth = root / "bad_truth"
    shutil.copytree(run, bad_truth)
    events = bad_truth / "truth_events.parquet"
    zero_bytes(events, middle_of_chunk(events, 0, "l"))
    f["bad_truth"] = bad_truth
    # The hits of the run as CSV (no run id) and converted back to Parquet.
    f["csv"] = root / "hits.csv"
    assert main(["convert", str(run / "hits.parquet"), str(f["csv"]), "--geometry",
                 str(f["geometry"])]) == 0
    # A truth of the run without run ids (as written before they existed).
    old = root / "old_truth"
    old.mkdir()
    pq.write_table(pq.read_table(run / "truth_events.parquet").replace_schema_metadata(None),
                   old / "truth_events.parquet")
    truth_csv = (run / "truth_offsets.csv").read_text().splitlines()
    (old / "truth_offsets.csv").write_text(
        "\n".join(line.rsplit(",", 1)[0] for line in truth_csv) + "\n")
    f["old_truth"] = old
    return f


def calibrate(hits, *extra):
    return ["calibrate", hits, "--geometry", "{geometry}", "--output", "{out}/o.csv",
            "--summary", "{out}/s.json", *extra]


#: (case, command line, exit code, fragment of the message)
FAULTS = [
    ("checksum mismatch, a file", calibrate("{checked}"), 2,
     "row group 2: could not verify page integrity"),
    ("checksum mismatch, in a directory", calibrate("{checked_dir}"), 2,
     "part-1.parquet, column 'time_ns': row group 2: could not verify page integrity"),
    ("checksum mismatch, out of core", calibrate("{checked_dir}", "--out-of-core"), 2,
     "part-1.parquet, column 'time_ns': row group 2: could not verify page integrity"),
    ("no checksums, values outside the footer's statistics", calibrate("{plain}"), 2,
     "column 'time_ns': row group 1: decoded minimum 0.0 below the footer's"),
    ("no checksums, in a directory, out of core",
     calibrate("{plain_dir}", "--out-of-core"), 2,
     "part-1.parquet, column 'time_ns': row group 1: decoded minimum 0.0 below"),
    ("truncated file", calibrate("{truncated}"), 2, "truncated.parquet: not a readable Parquet"),
    ("corrupt footer", calibrate("{footer}"), 2, "footer.parquet: not a readable Parquet file"),
    ("corrupt events file", calibrate("{run}/hits.parquet", "--events",
                                      "{bad_truth}/truth_events.parquet", "--window", "1h"), 2,
     "truth_events.parquet, column 'l': row group 0: could not verify page integrity"),
    ("corrupt truth events", calibrate("{run}/hits.parquet", "--truth", "{bad_truth}"), 2,
     "truth_events.parquet, column 'l': row group 0: could not verify page integrity"),
    ("truth of another simulation", calibrate("{run}/hits.parquet", "--truth", "{other}"), 2,
     "the truth is of another simulation: run id"),
    ("hits without a run id, truth with one", calibrate("{csv}", "--truth", "{run}"), 2,
     "the hits carry no run id but the truth is of run"),
    ("hits with a run id, truth without", calibrate("{run}/hits.parquet", "--truth",
                                                    "{old_truth}"), 2,
     "the truth carries no run id but the hits are of run"),
    ("convert of a corrupt file", ["convert", "{checked}", "{out}/c.parquet", "--geometry",
                                   "{geometry}"], 2, "row group 2: could not verify page"),
    ("reconstruct of a corrupt file", ["reconstruct", "{plain}", "--geometry", "{geometry}",
                                       "--output", "{out}/e.parquet"], 2,
     "row group 1: decoded minimum 0.0"),
]


@pytest.mark.parametrize("case, argv, code, fragment", FAULTS, ids=[row[0] for row in FAULTS])
def test_fault(files, capsys, case, argv, code, fragment):
    args = [a.format(**{k: str(v) for k, v in files.items()}) for a in argv]
    if "--window" in args:
        args += ["--windows-output", str(files["out"] / "w.csv")]
    assert main(args) == code == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err, err
    assert list(files["out"].iterdir()) == []  # nothing written, no temporary file


def test_wrong_truth_is_refused_before_reading_the_hits(files, capsys):
    # The data pages of `checked` are corrupt; a wrong truth is found from the
    # footers alone, so the run id is the error reported, not the checksum.
    code = main(["calibrate", str(files["checked"]), "--geometry", str(files["geometry"]),
                 "--output", str(files["out"] / "o.csv"), "--truth", str(files["other"])])
    err = capsys.readouterr().err
    assert code == 2 and "another simulation" in err, err


# ------------------------------------------------------------ run id
def test_simulate_stamps_one_deterministic_run_id(files, tmp_path):
    run = files["run"]
    run_id = parquet_run_id(run / "hits.parquet")
    assert run_id and len(run_id) == 16
    assert parquet_run_id(run / "truth_events.parquet") == run_id == csv_run_id(
        run / "truth_offsets.csv")
    assert parquet_run_id(files["other"] / "hits.parquet") != run_id  # another seed
    # The same simulation again: the same id, and bit-identical files.
    again = tmp_path / "again"
    assert main(["simulate", "--output", str(again), "--events", "3000", "--seed", "7"]) == 0
    for name in ("hits.parquet", "truth_events.parquet", "truth_offsets.csv", "geometry.csv"):
        assert (again / name).read_bytes() == (run / name).read_bytes(), name


def test_truth_run_check_leaves_missing_files_to_their_readers(files, tmp_path):
    from eascal.calib.truth import check_truth_run
    assert check_truth_run(files["run"] / "hits.parquet", tmp_path / "none") is None
    assert check_truth_run(tmp_path / "none.parquet", files["run"]) is None
    # Neither with a run id (written before they existed): nothing to compare.
    assert check_truth_run(files["csv"], files["old_truth"]) is None


def test_truth_offsets_with_run_id_still_read_as_offsets(files):
    g = io.read_geometry(files["geometry"])
    truth = io.read_offsets(files["run"] / "truth_offsets.csv", g)
    assert np.isfinite(truth).all()


def test_convert_carries_the_run_id(files, tmp_path):
    run_id = parquet_run_id(files["run"] / "hits.parquet")
    assert main(["convert", str(files["run"] / "hits.parquet"), str(tmp_path / "c.parquet"),
                 "--geometry", str(files["geometry"])]) == 0
    assert parquet_run_id(tmp_path / "c.parquet") == run_id
    meta = pq.ParquetFile(tmp_path / "c.parquet").schema_arrow.metadata
    assert meta[RUN_ID_KEY.encode()] == run_id.encode()


def test_matching_truth_is_accepted_with_its_rms(files, tmp_path, capsys):
    summary = tmp_path / "s.json"
    assert main(["calibrate", str(files["run"] / "hits.parquet"), "--geometry",
                 str(files["geometry"]), "--output", str(tmp_path / "o.csv"), "--summary",
                 str(summary), "--truth", str(files["run"])]) == 0, capsys.readouterr().err
    import json
    assert json.loads(summary.read_text())["truth"]["rms_true_minus_found_ns"] is not None


# --------------------------------------------- footer and statistics, unit
class _Meta:
    """A stand-in footer: row groups of given rows, one flat column each."""

    def __init__(self, groups, num_rows):
        from types import SimpleNamespace as NS
        self.num_rows = num_rows
        self.num_row_groups = len(groups)
        self.num_columns = 1
        self.schema = NS(column=lambda j: NS(max_repetition_level=0, path="t"))
        self._groups = [NS(num_rows=n, num_columns=1, column=lambda j, n=n: NS(
            path_in_schema="t", dictionary_page_offset=None, data_page_offset=4,
            total_compressed_size=1, num_values=n, statistics=None)) for n in groups]

    def row_group(self, k):
        return self._groups[k]


def test_footer_whose_row_groups_do_not_add_up_is_refused(tmp_path):
    path = tmp_path / "h.parquet"
    path.write_bytes(bytes(100))
    from types import SimpleNamespace as NS
    with pytest.raises(InputError, match="the row groups hold 5 rows but the footer says 6"):
        check_footer(NS(metadata=_Meta([2, 3], 6)), path)


def test_row_group_that_decodes_fewer_rows_than_its_footer_is_refused(tmp_path):
    path = tmp_path / "h.parquet"
    pq.write_table(pa.table({"t": np.arange(6.0)}), path, row_group_size=3)
    with pq.ParquetFile(path) as pf:
        check = DecodedCheck(pf, path, ["t"])
        check.check("t", pa.array(np.arange(5.0)), 0)
        with pytest.raises(InputError, match="row group 1: decoded 2 rows where the footer "
                                             "says 3"):
            check.finish()


def test_null_count_that_differs_from_the_footer_is_refused(tmp_path):
    path = tmp_path / "h.parquet"
    pq.write_table(pa.table({"t": [1.0, None, 3.0]}), path)
    with pq.ParquetFile(path) as pf:
        with pytest.raises(InputError, match="decoded 0 nulls where the footer counts 1"):
            DecodedCheck(pf, path, ["t"]).check("t", pa.array([1.0, 2.0, 3.0]), 0)


def test_decoded_values_that_miss_the_footer_maximum_are_refused(tmp_path):
    # The row group's values all within its min/max, but the max never reached.
    path = tmp_path / "h.parquet"
    pq.write_table(pa.table({"t": [1.0, 5.0, 3.0]}), path)
    with pq.ParquetFile(path) as pf:
        with pytest.raises(InputError, match="span 1.0…3.0 where the footer says 1.0…5.0"):
            DecodedCheck(pf, path, ["t"]).check("t", pa.array([1.0, 0.0 + 2.0, 3.0]), 0)


def test_a_good_file_of_many_row_groups_passes_every_check(tmp_path):
    path = tmp_path / "h.parquet"
    t = np.random.default_rng(1).normal(size=10_000)
    pq.write_table(pa.table({"t": t}), path, row_group_size=999)
    with pq.ParquetFile(path) as pf:
        check_footer(pf, path)
        check = DecodedCheck(pf, path, ["t"])
        for start in range(0, t.size, 1234):  # batches across row-group boundaries
            check.check("t", pa.array(t[start:start + 1234]), start)
        check.finish()
