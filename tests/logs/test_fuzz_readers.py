"""Mutated valid files fed to each binary reader (NCOM, BLF, MCAP records, CDR messages):
lapkit's own error or a log, never another exception; each read in bounded time."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lapkit.logs import LogError
from lapkit.logs.readers import read_log

FUZZ = settings(max_examples=100, deadline=5000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@pytest.fixture(scope="module")
def seeds(tmp_path_factory, track):
    """Small valid files: 2 s of a synthetic run as NCOM, BLF and MCAP (zstd chunks; and
    uncompressed without CRCs, so that mutations reach the CDR messages themselves)."""
    from lapkit.logs import write_can_log, write_mcap, write_ncom
    from lapkit.logs.synthetic import make_run

    run = make_run(track, duration_s=2.0, seed=5).run
    d = tmp_path_factory.mktemp("fuzz-seeds")
    raw_mcap = d / "raw.mcap"
    write_mcap(raw_mcap, run, compression="none", chunk_size=4096)
    _strip_crcs(raw_mcap)
    return {"ncom": write_ncom(d / "run.ncom", run), "blf": write_can_log(d / "run.blf", run),
            "mcap": write_mcap(d / "run.mcap", run, chunk_size=16384), "cdr": raw_mcap}


def _strip_crcs(path: Path) -> None:
    """Rewrite an MCAP with chunk CRCs off (mcap's writer), so that a mutated message is read
    and decoded rather than stopped at the chunk's CRC."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    data = path.read_bytes()
    import io

    out = io.BytesIO()
    w = Writer(out, compression=CompressionType.NONE, chunk_size=4096, enable_crcs=False)
    w.start(profile="ros2", library="test")
    schemas, channels = {}, {}
    for schema, ch, msg in make_reader(io.BytesIO(data)).iter_messages():
        if ch.id not in channels:
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                 schemas[schema.id])
        w.add_message(channels[ch.id], log_time=msg.log_time, data=msg.data,
                      publish_time=msg.publish_time)
    w.finish()
    path.write_bytes(out.getvalue())


mutations = st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 255)),
                     min_size=1, max_size=8)


def _mutate(data: bytes, edits, cut: float | None) -> bytes:
    b = bytearray(data)
    for where, value in edits:
        b[int(where * len(b))] = value
    return bytes(b[: max(1, int(cut * len(b)))] if cut is not None else b)


def _read(tmp_path: Path, name: str, data: bytes) -> None:
    p = tmp_path / name
    p.write_bytes(data)
    try:
        log = read_log(p)
    except LogError as err:
        assert "\n" not in str(err) and str(p) in str(err)
        return
    assert log.message_count >= 0


@pytest.mark.parametrize("kind,name", [("ncom", "f.ncom"), ("blf", "f.blf"), ("mcap", "f.mcap"),
                                       ("cdr", "g.mcap")])
@FUZZ
@given(edits=mutations, cut=st.one_of(st.none(), st.floats(0.0, 1.0)))
def test_mutated_file(seeds, tmp_path, kind, name, edits, cut):
    _read(tmp_path, name, _mutate(seeds[kind].read_bytes(), edits, cut))


# ------------------------------------------------------- what the fuzzing found, kept as tests
def test_mcap_log_time_beyond_int64_is_skipped(tmp_path):
    """A damaged uint64 log time (> 2^63 ns) was an OverflowError traceback."""
    from mcap.writer import Writer

    p = tmp_path / "late.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        ch = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        for t in (1_700_000_000_000_000_000, 2**64 - 1, 1_700_000_000_100_000_000):
            w.add_message(ch, log_time=t, data=b"{}", publish_time=t)
        w.finish()
    log = read_log(p)
    assert log.topics["/x"].log_time_ns.tolist() == [1_700_000_000_000_000_000,
                                                      1_700_000_000_100_000_000]
    assert len(log.topics["/x"].json_rows) == 2
    assert "1 messages with impossible log times" in log.warnings[0]


def test_can_frame_time_beyond_int64_is_skipped(tmp_path):
    """A timestamp beyond int64 nanoseconds was cast with a RuntimeWarning to garbage."""
    p = tmp_path / "far.log"
    p.write_text("(1700000000.000000) can0 123#00\n(99999999999999999999.000000) can0 124#00\n")
    log = read_log(p)
    assert log.topics["can"].columns["id"].tolist() == [0x123]
    assert log.topics["can"].log_time_ns.tolist() == [1_700_000_000_000_000_000]
    assert "1 frames with impossible timestamps" in log.warnings[0]


def test_python_can_log_lines_become_one_warning(tmp_path, cli):
    """A BLF object with an unknown header version: python-can logs a line to stderr through
    ``logging``; it is one warning naming the file, and the frame count is checked."""
    import struct

    import can

    p = tmp_path / "v0.blf"
    w = can.BLFWriter(str(p), compression_level=0)
    for i in range(3):
        w.on_message_received(can.Message(timestamp=1_700_000_000 + i * 0.01,
                                          arbitration_id=0x123, data=bytes([i] * 8),
                                          is_extended_id=False))
    w.stop()
    b = bytearray(p.read_bytes())
    objects = [i for i in range(len(b)) if b[i:i + 4] == b"LOBJ"]  # container, 3 frames
    assert len(objects) == 4
    struct.pack_into("<H", b, objects[2] + 6, 0)  # the second frame's header version
    p.write_bytes(bytes(b))
    log = read_log(p)
    assert log.message_count == 2
    assert log.warnings[0] == f"{p}: python-can: Unknown object header version (0)"
    assert "header states 3 objects, 2 CAN frames read" in log.warnings[1]
    code, _, err = cli("info", p)
    assert code == 0 and err == ""
