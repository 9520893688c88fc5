"""Logs read by what they contain, not only by their names; the CAN log formats python-can
and cantools read (candump -L / -ta, CAN FD lines, PEAK TRC, gzip-compressed ASC); a clear
line, with the line number, for what lapkit cannot read."""

from __future__ import annotations

import gzip
import re
import shutil
from pathlib import Path

import numpy as np

from lapkit.logs.readers import read_log

FOREIGN = Path(__file__).resolve().parents[1] / "data" / "foreign"


def candump_frames(path):
    """(t, id, data hex) of a candump -L log, parsed with a regex (not python-can)."""
    rows = re.findall(r"^\((\d+\.\d+)\) \S+ ([0-9A-F]+)#([0-9A-F]*)", path.read_text(), re.M)
    return [(float(t), int(i, 16), d.lower()) for t, i, d in rows]


def lapkit_frames(log):
    c = log.topics["can"].columns
    t = log.topics["can"].log_time_ns * 1e-9
    return [(float(a), int(i), bytes(row[:n]).hex())
            for a, i, row, n in zip(t, c["id"], c["data"], c["dlc"], strict=True)]


# ---------------------------------------------------------------------- format by content
def test_ros1_bag_named_dat(written, tmp_path):
    from rosbags.highlevel import AnyReader

    dat = tmp_path / "run.dat"
    shutil.copy(written["bag"], dat)
    with AnyReader([written["bag"]]) as r:
        expected = {c.topic: c.msgcount for c in r.connections}
    log = read_log(dat)
    assert log.format == "ros1bag"
    assert {t.name: t.count for t in log.topics.values()} == expected


def test_mcap_named_bag(written, tmp_path):
    from mcap.reader import make_reader

    bag = tmp_path / "run.bag"
    shutil.copy(written["mcap"], bag)
    with open(bag, "rb") as f:
        expected = sum(make_reader(f).get_summary().statistics.channel_message_counts.values())
    log = read_log(bag)
    assert log.format == "mcap" and log.message_count == expected
    assert log.warnings[0] == f"{bag}: named .bag but its content is MCAP (mcap); read as such"


def test_ncom_named_log(written, tmp_path):
    log_path = tmp_path / "nav.log"
    shutil.copy(written["ncom"], log_path)
    log = read_log(log_path)
    assert log.format == "ncom"
    assert log.message_count == written["ncom"].stat().st_size // 72
    assert "named .log but its content is NCOM" in log.warnings[0]


def test_blf_named_asc(synthetic, tmp_path):
    import can

    from lapkit.logs import write_can_log

    blf = write_can_log(tmp_path / "run.blf", synthetic.run)
    asc = tmp_path / "run.asc"
    shutil.copy(blf, asc)
    log = read_log(asc)
    assert log.format == "can-blf"
    assert log.message_count == sum(1 for _ in can.BLFReader(str(blf)))
    assert "named .asc but its content is Vector BLF" in log.warnings[0]


def test_empty_and_unknown_files(tmp_path, cli):
    empty = tmp_path / "empty.blf"
    empty.write_bytes(b"")
    code, _, err = cli("info", empty)
    assert code == 2 and err == f"error: {empty}: empty file (0 bytes)\n"
    stub = tmp_path / "stub.blf"
    stub.write_bytes((FOREIGN / "python-can" / "issue_1905.blf").read_bytes()[:50])
    code, _, err = cli("info", stub)
    assert code == 2 and err == (f"error: {stub}: BLF cut inside its 144-byte file header "
                                 "(50 bytes): no frame\n")
    junk = tmp_path / "junk.dat"
    junk.write_bytes(b"\x00\x01 not a log")
    code, _, err = cli("info", junk)
    assert code == 2 and err.count("\n") == 1 and "unknown log format" in err


# -------------------------------------------------------------------------- candump formats
def to_candump_ta(src, dst):
    """candump -L lines rewritten in candump's console format with absolute time (-ta)."""
    out = []
    for t, i, d in candump_frames(src):
        ident = f"{i:08X}" if i > 0x7FF else f"{i:03X}"
        data = " ".join(d[k:k + 2].upper() for k in range(0, len(d), 2))
        out.append(f" ({t:.6f})  can0  {ident}   [{len(d) // 2}]  {data}")
    dst.write_text("\n".join(out) + "\n")
    return dst


def test_candump_ta_reads_like_the_log_format(written, tmp_path):
    ta = to_candump_ta(written["candump"], tmp_path / "ta.log")
    log = read_log(ta)
    assert log.format == "can-candump-ta"
    got, expected = lapkit_frames(log), candump_frames(written["candump"])
    assert len(got) == len(expected) == 44_160
    assert [g[1:] for g in got] == [e[1:] for e in expected]
    np.testing.assert_allclose([g[0] for g in got], [e[0] for e in expected], atol=1e-6)


def test_candump_fd_remote_and_extended_lines(tmp_path):
    p = tmp_path / "fd.log"
    p.write_text("(1700000000.001000) can0 123##1AABBCCDD\n"
                 "(1700000000.002000) can0 12345678#DEADBEEF\n"
                 "(1700000000.003000) can0 100#R\n")
    log = read_log(p)
    c = log.topics["can"].columns
    assert c["id"].tolist() == [0x123, 0x12345678, 0x100]
    assert c["is_extended"].tolist() == [False, True, False]
    assert c["is_rtr"].tolist() == [False, False, True]
    assert bytes(c["data"][0][:4]) == bytes.fromhex("AABBCCDD")


def test_candump_without_timestamps_and_a_bad_line(written, tmp_path, cli):
    plain = tmp_path / "plain.log"
    plain.write_text("  can0  123   [4]  AA BB CC DD\n  can0  124   [2]  DE AD\n")
    code, _, err = cli("info", plain)
    assert code == 2 and err.count("\n") == 1
    assert "line 1: candump output without timestamps" in err and "candump -L" in err
    lines = written["candump"].read_text().splitlines()
    lines[4] = "(1700000000.0042) can0 this is not a frame"
    bad = tmp_path / "bad.log"
    bad.write_text("\n".join(lines) + "\n")
    code, _, err = cli("info", bad)
    assert code == 2 and err.count("\n") == 1
    assert "line 5 ('(1700000000.0042) can0 this is not a frame')" in err


# ------------------------------------------------------------------------ TRC, compressed ASC
def test_peak_trc():
    trc = FOREIGN / "python-can" / "test_CanMessage_V2_1.trc"
    rows = re.findall(r"^\s+\d+\s+[\d.]+\s+(DT|RR)\s+\d+\s+([0-9A-F]+)\s", trc.read_text(), re.M)
    log = read_log(trc)
    assert log.format == "can-trc"
    c = log.topics["can"].columns
    assert c["id"].tolist() == [int(i, 16) for _, i in rows] and len(rows) == 11
    assert c["is_rtr"].tolist() == [kind == "RR" for kind, _ in rows]
    # message offsets (ms) in the file: the times keep their spacing
    offsets = [float(m) for m in re.findall(r"^\s+\d+\s+([\d.]+)\s+(?:DT|RR)", trc.read_text(),
                                            re.M)]
    t = log.topics["can"].log_time_ns * 1e-9
    np.testing.assert_allclose(np.diff(t), np.diff(offsets) * 1e-3, atol=2e-6)


def test_gzip_compressed_asc(synthetic, written, tmp_path):
    from lapkit.logs import write_can_log

    asc = write_can_log(tmp_path / "run.asc", synthetic.run)
    gz = tmp_path / "run.asc.gz"
    gz.write_bytes(gzip.compress(asc.read_bytes()))
    log = read_log(gz)
    assert log.format == "can-asc"
    got, expected = lapkit_frames(log), candump_frames(written["candump"])
    assert [g[1:] for g in got] == [e[1:] for e in expected]
    # absolute times; float64 at 1.7e9 s resolves 0.24 µs, ASC stores µs after the header
    np.testing.assert_allclose([g[0] for g in got], [e[0] for e in expected], rtol=0,
                               atol=2e-6)
