"""A short closed-loop run (200 m of Thunderhill West) and its logs read back in every format."""

from __future__ import annotations

import json
import struct

import can
import cantools
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from lapkit.logs import msgdefs, ncom
from lapkit.logs.dbc import shipped_dbc_path
from lapkit.sim.record import summarise


@pytest.fixture(scope="module")
def short_run(short_sim_run):
    return short_sim_run


@pytest.fixture(scope="module")
def written(short_sim_logs):
    return short_sim_logs


def test_short_run_stays_on_track_and_records_solves(short_run):
    track, vehicle, result = short_run
    summary = summarise(result, track, vehicle)
    assert summary["completed"] and summary["distance_m"] >= 199.9
    assert summary["outside_track_pct"] == 0.0
    n = result.solves["t_s"].size
    assert n == pytest.approx(result.samples["t_s"][-1] * 20.0, abs=2)  # 20 Hz
    assert set(result.solves) >= {"solve_time_s", "iterations", "status", "success"}
    assert np.all(result.solves["solve_time_s"] > 0)
    assert np.mean(result.solves["success"]) > 0.9
    assert result.ukf["t_s"].size == pytest.approx(result.samples["t_s"][-1] * 62.5, abs=2)
    assert np.diff(result.samples["t_s"]) == pytest.approx(0.01)


def test_mcap_reads_with_mcap_and_cantools(written):
    run, paths = written
    db = cantools.database.load_file(str(shipped_dbc_path()))
    counts: dict[str, int] = {}
    steer = []
    with open(paths["mcap"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _msg, ros in reader.iter_decoded_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
            if ch.topic == "/lapkit/controller" and counts[ch.topic] == 1:
                row = json.loads(ros.data)  # a ROS 2 std_msgs/String carrying a JSON row
                assert {"solve_time_s", "iterations", "status", "mu_front_est"} <= set(row)
    # the OxTS ROS 2 driver's default rates: IMU and NCOM at 100 Hz, NavSatFix 5 Hz,
    # velocity and odometry 10 Hz (every 20th / 10th sample, the first one included)
    for topic, every in (("/ins/imu", 1), ("/ins/ncom", 1), ("/ins/nav_sat_fix", 20),
                         ("/ins/velocity", 10), ("/ins/odometry", 10)):
        assert counts[topic] == -(-run.n // every), topic
    assert counts["/lapkit/truth"] > 0 and counts["/lapkit/controller"] > 0
    # CAN frames: decode the steering feedback with cantools
    with AnyReader([paths["ros2_mcap"]], default_typestore=msgdefs.typestore_ros2()) as r:
        conn = next(c for c in r.connections if c.topic == "/can/rx")
        for _, _, raw in r.messages([conn]):
            m = r.deserialize(raw, conn.msgtype)
            if m.id == 0x200:
                steer.append(db.decode_message(m.id, bytes(m.data))["ROADWHEEL_ANGLE"])
    assert len(steer) == run.n
    np.testing.assert_allclose(steer, run.roadwheel_angle_rad, atol=1e-4)


@pytest.mark.parametrize("key", ["bag", "ros2_sqlite3", "ros2_mcap"])
def test_bags_open_with_anyreader(written, key):
    run, paths = written
    with AnyReader([paths[key]], default_typestore=msgdefs.typestore_ros2()) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        conn = next(c for c in r.connections if c.topic == "/ins/nav_sat_fix")
        lat = [r.deserialize(raw, conn.msgtype).latitude for _, _, raw in r.messages([conn])]
    assert counts["/ins/imu"] == run.n and counts["/lapkit/controller"] > 0
    np.testing.assert_allclose(lat, run.lat_deg[::20], atol=1e-12)  # 5 Hz of 100 Hz
    assert 39.5 < np.mean(lat) < 39.6  # Thunderhill, California


def test_ncom_and_candump_read_back(written):
    """NCOM: latitude and longitude in radians, as OxTS's packet description puts them
    (bytes 23-30 and 31-38 of each 72-byte packet, little-endian f64), read with struct
    from the bytes and through lapkit's decoder, against the run's degrees; CAN: the wheel
    speeds through python-can and cantools."""
    run, paths = written
    data = paths["ncom"].read_bytes()
    assert len(data) == 72 * run.n and all(data[i] == 0xE7 for i in range(0, len(data), 72))
    by_hand = np.array([struct.unpack_from("<2d", data, i + 23)
                        for i in range(0, len(data), 72)])
    np.testing.assert_allclose(np.degrees(by_hand[:, 0]), run.lat_deg, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(by_hand[:, 1]), run.lon_deg, rtol=0, atol=1e-9)
    assert 39.5 < np.degrees(by_hand[:, 0]).mean() < 39.6  # Thunderhill, California
    cols, _stats = ncom.decode_stream(data)
    np.testing.assert_array_equal(cols["lat_rad"], by_hand[:, 0])
    np.testing.assert_array_equal(cols["lon_rad"], by_hand[:, 1])
    frames = list(can.LogReader(str(paths["candump"])))
    db = cantools.database.load_file(str(shipped_dbc_path()))
    wheel = [db.decode_message(f.arbitration_id, f.data) for f in frames
             if f.arbitration_id == 0x201]
    assert len(wheel) == pytest.approx(run.n / 2, abs=2)  # 50 Hz
    assert wheel[10]["WHEEL_SPEED_RL"] == pytest.approx(run.wheel_speed_radps[20, 2], abs=0.02)


def test_ukf_tuning_log_from_a_run(short_run):
    """The run as a UKF tuning log: every input and measurement, finite, 100 Hz; the speed
    channel is the truth plus the loop's 0.05 m/s noise."""
    from lapkit.sim.record import ukf_tuning_log
    from lapkit.ukf.estimator import log_arrays

    _track, vehicle, result = short_run
    log = ukf_tuning_log(result, vehicle, seed=4)
    t, W, Z = log_arrays(log)
    assert t.size == result.samples["t_s"].size and W.shape == (t.size, 12)
    assert np.all(np.isfinite(Z))
    truth = np.hypot(result.samples["vx_mps"], result.samples["vy_mps"])
    assert np.std(Z[:, 1] - truth) == pytest.approx(0.05, rel=0.15)
