"""Ingest: truth reproduced, formats agree, laps, and each kind of bad input."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from lapkit.errors import InputError
from lapkit.ingest import ingest
from lapkit.logs import ncom as ncom_mod
from lapkit.logs import write_can_log, write_ncom


@pytest.fixture(scope="module")
def session(written, track):
    return ingest([written["mcap"]], track=track)


def test_round_trip_reproduces_truth(session, synthetic):
    tb, tr = session.table, synthetic.truth
    assert session.meta["nav"]["source"] == "ncom"
    # noise written: position 2 cm, velocity 2 cm/s, yaw rate 0.002 rad/s
    for col, sigma in (("speed_mps", 0.02), ("yaw_rate_radps", 0.002),
                       ("sideslip_rad", float(np.hypot(0.001, 0.02 / 35))),
                       ("s_m", 0.02), ("e_m", 0.02)):
        truth = np.interp(tb["t_s"], tr["t_s"], tr[col])
        d = tb[col].to_numpy() - truth
        if col == "s_m":
            d = (d + 1000) % track_len(session) - 1000
        assert abs(np.nanmean(d)) < 0.1 * sigma + 1e-4, col
        assert np.nanstd(d) < 1.3 * sigma, col


def track_len(session):
    return session.track.length_m


def test_lap_time_matches_closed_form(session, synthetic, track):
    # t_lap = ∫ |dP/ds| / V(s) ds over one lap (make_run's defaults)
    L, h = track.length_m, 0.01

    def integrand(s):
        def P(x):
            e = 1.5 * np.sin(2 * np.pi * 5 * x / L)
            return np.array(track.to_xy(x, e))
        d = (P(s + h) - P(s - h)) / (2 * h)
        return np.hypot(*d) / (40.0 + 6.0 * np.cos(2 * np.pi * 3 * s / L))

    sg = np.linspace(0.0, L, 200_001)
    t_lap = float(np.trapezoid(integrand(sg), sg))
    laps = session.laps
    assert len(laps) == 1 and laps["lap"].iloc[0] == 1
    assert laps["lap_time_s"].iloc[0] == pytest.approx(t_lap, abs=0.01)
    assert laps[["sector_1_s", "sector_2_s", "sector_3_s"]].sum(axis=1).iloc[0] == (
        pytest.approx(t_lap, abs=0.01))
    part = session.partial_times("T2", "T9")
    assert len(part) == 1 and 0 < part["time_s"].iloc[0] < t_lap
    # 150 m out-lap (0), the full lap (1), the start of the next (2)
    assert session.table["lap"].min() == 0 and session.table["lap"].max() == 2


def test_same_table_from_every_format(written, session, track):
    ref = session.table
    for key in (("bag",), ("ros2_sqlite3",), ("ros2_mcap",), ("ncom", "candump")):
        tb = ingest([written[k] for k in key], track=track).table
        # NCOM + candump carry no /lapkit/truth topic: no true-friction columns
        truth = ["true_mu_front", "true_mu_rear"] if "ncom" in key else []
        assert not set(truth) & set(tb.columns)
        assert list(tb.columns) == [c for c in ref.columns if c not in truth]
        num = [c for c in ref.select_dtypes("number").columns if c not in truth]
        a, b = tb[num].to_numpy(float), ref[num].to_numpy(float)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        # candump keeps microseconds: CAN channels move by < 1 µs of signal
        assert np.nanmax(np.abs(a - b)) < 5e-3, key


def test_filtered_acceleration_is_closer_to_truth(session, synthetic):
    tb, tr = session.table, synthetic.truth
    truth = np.interp(tb["t_s"], tr["t_s"], tr["ay_mps2"])
    raw = tb["ay_mps2"].to_numpy() - truth
    filt = tb["ay_filt_mps2"].to_numpy() - truth
    assert np.nanstd(raw) == pytest.approx(0.05, rel=0.1)  # the written noise
    assert np.nanstd(filt[50:-50]) < 0.5 * np.nanstd(raw)  # 9 Hz of 50 Hz: ~sqrt(0.18)


def test_write_parquet_and_sidecar(session, tmp_path):
    p, side = session.write(tmp_path / "s.parquet")
    back = pd.read_parquet(p)
    pd.testing.assert_frame_equal(back, session.table)  # every column, dtype and value
    meta = json.loads(side.read_text())
    assert meta["sources"][0]["sha256"] and meta["rate_hz"] == 100.0
    assert meta["columns"]["speed_mps"]["unit"] == "m/s"
    assert meta["can"]["unknown_ids"] == {"0x3a0": 80, "0x7df": 80}
    with pytest.raises(Exception, match="--force"):
        session.write(tmp_path / "s.parquet")


def test_gnss_dropout_flagged_not_bridged(synthetic, track, tmp_path, written):
    packets = np.frombuffer(written["ncom"].read_bytes(), np.uint8).reshape(-1, 72)
    cut = np.r_[packets[:2000], packets[2150:]]  # 1.5 s without navigation
    p = tmp_path / "drop.ncom"
    p.write_bytes(cut.tobytes())
    tb = ingest([p, written["candump"]], track=track).table
    gap = tb["gnss_gap"].to_numpy()
    assert 145 <= gap.sum() <= 151
    assert np.all(np.isnan(tb["x_m"].to_numpy()[gap]))
    assert not tb["nav_valid"].to_numpy()[gap].any()


def test_ncom_with_garbage_and_bad_checksums(written, track, tmp_path):
    packets = np.frombuffer(written["ncom"].read_bytes(), np.uint8).reshape(-1, 72).copy()
    packets[100, 40] ^= 0x55  # bad checksum
    blob = b"".join([packets[:500].tobytes(), b"\xe7garbage\x00\xe7", packets[500:].tobytes()])
    p = tmp_path / "noisy.ncom"
    p.write_bytes(blob)
    s = ingest([p, written["candump"]], track=track)
    stats = s.meta["sources"][0]["stats"]["ncom"]
    assert stats["packets"] == packets.shape[0] - 1
    assert stats["bad_checksum"] >= 2 and stats["garbage_bytes"] == 72 + 10
    assert len(s.table) == 8000


def test_timestamps_backwards_and_jumping(written, track, tmp_path):
    lines = written["candump"].read_text().splitlines()
    lines[100], lines[101] = lines[101], lines[100]  # one step backwards
    p = tmp_path / "swapped.log"
    p.write_text("\n".join(lines) + "\n")
    s = ingest([written["ncom"], p], track=track)
    assert s.meta["can"]["time_backwards_steps"] >= 1
    assert np.isfinite(s.table["wheel_speed_fl_radps"]).mean() > 0.99


def test_log_that_never_touches_the_track(synthetic, track, tmp_path):
    import dataclasses

    run = dataclasses.replace(synthetic.run, lat_deg=synthetic.run.lat_deg + 0.05)
    write_ncom(tmp_path / "far.ncom", run)
    write_can_log(tmp_path / "far.log", run)
    with pytest.raises(InputError, match="never comes within"):
        ingest([tmp_path / "far.ncom", tmp_path / "far.log"], track=track)


def test_required_channels_missing(written, track):
    with pytest.raises(InputError, match=r"required channels missing: roadwheel_angle_rad.*"
                                         r"topics found: ncom \(oxts_msgs/msg/Ncom"):
        ingest([written["ncom"]], track=track)


def test_driver_topics_only(written, track, session):
    mapping = {**__import__("lapkit.ingest", fromlist=["x"]).load_mapping()}
    mapping["nav"] = {**mapping["nav"], "source": "driver"}
    s = ingest([written["mcap"]], track=track, mapping=mapping)
    assert s.meta["nav"]["source"] == "driver"
    d = s.table["speed_mps"] - session.table["speed_mps"]
    assert np.nanmax(np.abs(d)) < 1e-3  # NCOM quantises velocity to 0.1 mm/s


def test_cli_ingest_and_info(written, tmp_path):
    from lapkit.cli import app

    r = CliRunner().invoke(app, ["ingest", str(written["mcap"]), "--track", "thunderhill_west",
                                 "-o", str(tmp_path / "s.parquet")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s.json").exists()
    r = CliRunner().invoke(app, ["info", str(written["mcap"]), "--json"])
    data = json.loads(r.output)
    assert data["can_ids_seen"] == 9 and data["can_ids_known"] == 7
    assert {t["topic"] for t in data["topics"]} >= {"/ins/ncom", "/can/rx", "/lapkit/truth"}


def test_gps_time_offset_is_utc():
    """GPS time counts from 1980-01-06 00:00 UTC without leap seconds: 18 ahead of UTC since
    2017-01-01 (IERS Bulletin C). The GPS seconds of 2023-11-14 22:13:20 UTC, by datetime."""
    from datetime import UTC, datetime

    utc = datetime(2023, 11, 14, 22, 13, 20, tzinfo=UTC)
    gps = (utc - datetime(1980, 1, 6, tzinfo=UTC)).total_seconds() + 18
    assert gps == 1_384_035_218
    assert ncom_mod.unix_to_gps_s(utc.timestamp()) == gps
    assert ncom_mod.gps_to_unix_s(gps) == utc.timestamp() == 1.7e9
