"""The Parquet layout of the files eascal writes (eascal.io.parquet_integrity.write_options)
and what ``eascal simulate`` writes in it: every column read back bit for bit.

"Same bits" is the same hits, not the same file bytes (issue 15, item 4): the
files' layout changed (plain pages, no dictionary on the times, LZ4 on the
ids) so that writing them keeps up with the kernels; what is read back may
not change by a bit. The comparisons are exact.
"""

import argparse

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from eascal import io
from eascal.cli import main
from eascal.cli.simulate import add_parser, simulation_config, simulation_geometry
from eascal.geometry import ArrayGeometry
from eascal.io.parquet_integrity import READ_OPTIONS, write_options
from eascal.runfolder import HITS_FILE, TRUTH_EVENTS_FILE
from eascal.sim.simulation import simulate

RUNS = {
    "plane": ["--grid", "5x5:40", "--events", "300", "--seed", "3",
              "--hit-probability", "0.7"],
    "realistic_noise": ["--grid", "5x5:40", "--events", "150", "--seed", "5", "--realistic",
                        "--noise-rate", "5e4", "--core-margin", "20", "--trigger-hits", "3"],
}

DICTIONARY = {"RLE_DICTIONARY", "PLAIN_DICTIONARY"}


def _in_memory(argv):
    args = add_parser(argparse.ArgumentParser().add_subparsers()).parse_args(
        ["--output", "unused", *argv])
    geometry = simulation_geometry(args)
    return geometry, simulate(geometry, simulation_config(args))


@pytest.mark.parametrize("name", list(RUNS))
def test_simulate_command_hits_read_back_are_those_of_simulate_bit_for_bit(tmp_path, name):
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--quiet", *RUNS[name]]) == 0
    geometry, sim = _in_memory(RUNS[name])
    h = sim.hits
    # Read by plain pyarrow, as any other tool would.
    table = pq.read_table(out / HITS_FILE)
    expected = {"event_id": np.repeat(h.event_id, np.diff(h.event_offsets)),
                "detector_id": geometry.detector_id[h.detector_index],
                "time_ns": h.time_ns}
    if h.charge is not None:
        expected["charge"] = h.charge
    assert table.column_names == list(expected)
    for column, values in expected.items():
        got = table.column(column).to_numpy()
        assert got.dtype.kind == np.asarray(values).dtype.kind, column
        assert got.tobytes() == np.asarray(values, dtype=got.dtype).tobytes(), column
    # And by eascal's reader, with every check.
    back = io.read_hits(out / HITS_FILE, geometry)
    assert back.time_ns.tobytes() == h.time_ns.tobytes()
    if h.charge is not None:
        assert back.charge.tobytes() == h.charge.tobytes()
    assert back.detector_index.tobytes() == h.detector_index.tobytes()
    assert back.event_offsets.tolist() == h.event_offsets.tolist()
    # The truth of every event, bit for bit.
    truth = pq.read_table(out / TRUTH_EVENTS_FILE)
    for column, values in sim.truth_events().items():
        assert truth.column(column).to_numpy().tobytes() == np.asarray(values).tobytes(), column


def test_simulate_command_writes_the_layout_of_write_options(tmp_path):
    # The options act: read from the file's footer, not from the options.
    out = tmp_path / "run"
    assert main(["simulate", "--output", str(out), "--quiet", *RUNS["realistic_noise"]]) == 0
    meta = pq.ParquetFile(out / HITS_FILE).metadata
    assert meta.num_row_groups >= 1
    for k in range(meta.num_row_groups):
        group = meta.row_group(k)
        chunks = {group.column(j).path_in_schema: group.column(j)
                  for j in range(group.num_columns)}
        assert {c: chunks[c].compression for c in chunks} == {
            "event_id": "LZ4", "detector_id": "LZ4", "time_ns": "UNCOMPRESSED",
            "charge": "LZ4"}
        for column in ("event_id", "detector_id", "time_ns"):
            assert not DICTIONARY & set(chunks[column].encodings), column
            assert not chunks[column].has_dictionary_page, column
        assert chunks["charge"].has_dictionary_page  # particle counts: few values
        # The statistics the integrity checks read, on every column.
        for column, chunk in chunks.items():
            assert chunk.is_stats_set and chunk.statistics.has_min_max, column
    truth = pq.ParquetFile(out / TRUTH_EVENTS_FILE).metadata.row_group(0)
    for j in range(truth.num_columns):
        assert not truth.column(j).has_dictionary_page, truth.column(j).path_in_schema


def test_write_options_keep_the_page_checksums(tmp_path):
    # A changed byte in a page of times is refused by the checksum, not read.
    path = tmp_path / "h.parquet"
    table = pa.table({"event_id": np.repeat(np.arange(500), 4),
                      "time_ns": np.random.default_rng(1).normal(0.0, 50.0, 2000)})
    pq.write_table(table, path, **write_options(table.schema))
    chunk = pq.ParquetFile(path).metadata.row_group(0).column(1)
    data = bytearray(path.read_bytes())
    # Past the page header, inside the values (uncompressed: any byte is a value's).
    data[chunk.data_page_offset + chunk.total_compressed_size // 2] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(OSError, match="page integrity"):
        pq.read_table(path, **READ_OPTIONS)


def test_write_options_of_other_columns():
    # Strings (no number: a dictionary pays) keep one; any column LZ4 but the floats.
    options = write_options(pa.schema({"name": pa.string(), "n": pa.int32(),
                                       "x": pa.float32()}))
    assert options["use_dictionary"] == ["name"]
    assert options["compression"] == {"name": "lz4_raw", "n": "lz4_raw", "x": "none"}


def test_write_hits_writes_the_layout(tmp_path):
    # write_hits of hits in memory, not only the chunked writer of simulate.
    geometry = ArrayGeometry.square_grid(3, side=10.0)
    hits = simulate(geometry, _in_memory(RUNS["plane"])[1].config).hits
    io.write_hits(hits, geometry, tmp_path / "h.parquet")
    column = pq.ParquetFile(tmp_path / "h.parquet").metadata.row_group(0).column(2)
    assert column.path_in_schema == "time_ns" and column.compression == "UNCOMPRESSED"
    assert not column.has_dictionary_page
