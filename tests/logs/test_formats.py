"""Every written format read back by the independent library readers, and by lapkit's."""

from __future__ import annotations

import can
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from lapkit.logs import LogError, cdr, msgdefs
from lapkit.logs.readers import read_log


def test_mcap_decodes_with_mcap_ros2(written, synthetic):
    run = synthetic.run
    seen: dict[str, list] = {}
    with open(written["mcap"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = ["/ins/nav_sat_fix", "/ins/imu", "/can/rx", "/ins/ncom"]
        for _, ch, _, msg in reader.iter_decoded_messages(topics=topics):
            seen.setdefault(ch.topic, []).append(msg)
    fixes = seen["/ins/nav_sat_fix"]
    assert len(fixes) == run.n
    lat = np.array([m.latitude for m in fixes])
    assert np.max(np.abs(lat - run.lat_deg)) == 0.0
    wz = np.array([m.angular_velocity.z for m in seen["/ins/imu"]])
    assert np.max(np.abs(wz - run.rate_body_radps[:, 2])) == 0.0
    assert len(seen["/ins/ncom"][0].raw_packet) == 72
    # batch columns agree with mcap_ros2's own objects
    cols = cdr.object_columns(msgdefs.CAN_FRAME, seen["/can/rx"][:50])
    log = read_log(written["mcap"])
    for k, v in cols.items():
        np.testing.assert_array_equal(log.topics["/can/rx"].columns[k][:50], v)
    assert log.topics["/lapkit/truth"].json_rows[5]["speed_mps"] == pytest.approx(
        synthetic.truth["speed_mps"][5])


@pytest.mark.parametrize("key", ["bag", "ros2_sqlite3", "ros2_mcap"])
def test_bags_open_with_rosbags(written, synthetic, key):
    with AnyReader([written[key]], default_typestore=msgdefs.typestore_ros2()) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        conn = next(c for c in r.connections if c.topic == "/ins/velocity")
        msgs = [r.deserialize(raw, conn.msgtype) for _, _, raw in r.messages([conn])]
    assert counts["/ins/imu"] == synthetic.run.n and counts["/lapkit/controller"] > 0
    vx = np.array([m.twist.linear.x for m in msgs])
    assert np.max(np.abs(vx - synthetic.run.vel_body_mps[:, 0])) == 0.0
    if key.startswith("ros2"):  # the storage file carries the bag's name, not a temp name
        folder = written[key]
        files = sorted(p.name for p in folder.iterdir() if p.name != "metadata.yaml")
        assert files == [f"{folder.name}.{'db3' if key == 'ros2_sqlite3' else 'mcap'}"]


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_can_logs_read_with_python_can(tmp_path, synthetic, suffix):
    from lapkit.logs import write_can_log
    from lapkit.logs.writer import can_frames

    p = write_can_log(tmp_path / f"c{suffix}", synthetic.run)
    msgs = list(can.ASCReader(str(p), relative_timestamp=False) if suffix == ".asc"
                else can.LogReader(str(p)))
    ref = can_frames(synthetic.run)
    assert len(msgs) == ref.t_ns.size
    assert [m.arbitration_id for m in msgs[:20]] == ref.frame_id[:20].tolist()
    assert bytes(msgs[7].data) == bytes(ref.data[7][: ref.dlc[7]])
    # absolute times as written (the run starts 1 ms past a second: python-can's ASC header
    # would say .1 = 100 ms unpadded)
    assert ref.t_ns[0] % 1_000_000_000 == 1_000_000
    np.testing.assert_allclose([m.timestamp for m in msgs], ref.t_ns * 1e-9, rtol=0, atol=2e-6)
    log = read_log(p)
    assert log.topics["can"].count == ref.t_ns.size


def test_truncated_mcap_keeps_what_is_valid(written, tmp_path):
    data = written["mcap"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = read_log(cut)
    # lost: the partial chunk at the cut (chunks are 1 MiB), nothing before it
    lost = log.lost["file_bytes"] - log.lost["stopped_at_byte"]
    assert 0 < lost <= (1 << 20) + 4096
    full = read_log(written["mcap"]).message_count
    assert 0.3 * full < log.message_count < 0.6 * full
    assert "truncated or corrupt MCAP" in log.warnings[0]


def test_corrupt_mcap_header_and_bag_fail_clearly(written, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    with pytest.raises(LogError, match=r"bad\.mcap"):
        read_log(bad)
    data = written["bag"].read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match=r"cut\.bag: .*reindex"):
        read_log(cut)


def test_driver_topic_rates_and_json_precision(track, tmp_path):
    """OxTS driver default rates (5 Hz NavSatFix, 10 Hz velocity/odometry, 100 Hz IMU and
    NCOM) and JSON floats to 7 significant digits, read back with the mcap reader."""
    import dataclasses
    import json

    from lapkit.logs import OXTS_DRIVER_RATES_HZ, write_mcap
    from lapkit.logs.synthetic import make_run

    run = make_run(track, duration_s=3.0, seed=1).run
    truth = {"t_s": np.array([0.1, 0.2, 1 / 3]), "value": np.array([1 / 3, 2e4 / 3, 2 / 3e-9]),
             "plan": np.array([[1 / 7, 5311.8887331], [0.0, -1.5]] * 2)[:3]}
    run = dataclasses.replace(run, topic_rates_hz=OXTS_DRIVER_RATES_HZ, truth=truth)
    path = write_mcap(tmp_path / "r.mcap", run)
    times: dict[str, list[int]] = {}
    rows = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, msg, ros in reader.iter_decoded_messages():
            times.setdefault(ch.topic, []).append(msg.log_time)
            if ch.topic == "/lapkit/truth":
                rows.append(json.loads(ros.data))
    assert run.n == 300
    for topic, every in (("/ins/imu", 1), ("/ins/ncom", 1), ("/ins/nav_sat_fix", 20),
                         ("/ins/velocity", 10), ("/ins/odometry", 10)):
        assert times[topic] == run.unix_ns[::every].tolist(), topic
    assert [r["t_s"] for r in rows] == [0.1, 0.2, 1 / 3]  # the stamp keeps full precision
    assert [r["value"] for r in rows] == [0.3333333, 6666.667, 666666700.0]
    assert rows[0]["plan"] == [0.1428571, 5311.889]
