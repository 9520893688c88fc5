"""Navigation and CAN from different clocks: the overlap is measured and reported, the offset
named; logs that do not overlap at all are refused in one line."""

from __future__ import annotations

import re

import numpy as np
import pytest

from lapkit.ingest import ingest


def shifted_candump(src, dst, shift_s):
    """The candump log with every stamp moved by ``shift_s``; its first and last stamps."""
    text = re.sub(r"^\((\d+\.\d+)\)", lambda m: f"({float(m[1]) + shift_s:.6f})",
                  src.read_text(), flags=re.M)
    dst.write_text(text)
    stamps = [float(m) for m in re.findall(r"^\((\d+\.\d+)\)", text, flags=re.M)]
    return dst, min(stamps), max(stamps)


def nav_span(ncom_path):
    """First and last NCOM time, UNIX s, decoded with lapkit's codec from the file's bytes."""
    from lapkit.logs import ncom

    packets, stats = ncom.find_packets(ncom_path.read_bytes())
    t = ncom.gps_to_unix_s(ncom.decode_packets(packets, stats)["gps_time_s"])
    return float(t[0]), float(t[-1])


def test_same_clock_is_reported_without_a_warning(written, track, tmp_path):
    s = ingest([written["ncom"], written["candump"]], track=track)
    (sp,) = s.meta["can"]["sources"]
    a, b = nav_span(written["ncom"])
    _, first, last = shifted_candump(written["candump"], tmp_path / "same.log", 0.0)
    assert sp["start_offset_s"] == pytest.approx(first - a, abs=1e-6)
    assert sp["nav_cover_fraction"] == pytest.approx((min(last, b) - first) / (b - a), abs=1e-6)
    assert s.meta["warnings"] == []


@pytest.mark.parametrize("shift_s", [3.0, -30.0, 18.0])
def test_partial_overlap_is_a_warning_with_the_offset(written, track, tmp_path, shift_s):
    log, first, last = shifted_candump(written["candump"], tmp_path / "shifted.log", shift_s)
    a, b = nav_span(written["ncom"])
    s = ingest([written["ncom"], log], track=track)
    (sp,) = s.meta["can"]["sources"]
    cover = (min(last, b) - max(first, a)) / (b - a)
    assert sp["nav_cover_fraction"] == pytest.approx(cover, abs=1e-6)
    (w,) = s.meta["warnings"]
    assert f"{100 * cover:.1f} % of the navigation's" in w
    assert f"its clock looks {shift_s:+.2f} s off" in w
    assert ("18 s is GPS − UTC" in w) == (shift_s == 18.0)
    # the CAN columns are NaN exactly where the shifted log has no frame (wheel speeds at
    # 50 Hz, held 0.5 s at most)
    t = s.table["unix_time_s"].to_numpy()
    ws = s.table["wheel_speed_fl_radps"].to_numpy()
    outside = (t < first) | (t > last + 0.5)
    assert np.isnan(ws[outside]).all() and outside.sum() > 250
    assert np.isfinite(ws[(t > first + 0.1) & (t < last - 0.1)]).all()


def test_no_overlap_is_one_line_naming_the_offset(written, tmp_path, cli):
    log, _, _ = shifted_candump(written["candump"], tmp_path / "hour.log", 3600.0)
    out = tmp_path / "s.parquet"
    code, _, err = cli("ingest", written["ncom"], log, "--track", "thunderhill_west", "-o", out)
    assert code == 2 and err.count("\n") == 1
    assert "hour.log does not overlap the navigation in time" in err
    assert "its clock looks +3600.00 s off (both ends shifted alike; +1 h: a logger on local " \
           "time?)" in err
    assert "required channels missing" not in err
    assert not out.exists()
