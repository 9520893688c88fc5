"""Navigation from the driver topics a foreign car records: Odometry and Imu without NavSatFix,
topics at the OxTS driver's rates, renamed topics read through a mapping file."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from lapkit.errors import InputError
from lapkit.ingest import ingest
from tests._mcap import copy_messages


def copy_mcap(src, dst, keep, every=None):
    """``src`` with only the channels ``keep`` (mcap's reader and writer); ``every``: topic ->
    keep every n-th message (a lower publish rate)."""
    from mcap.writer import Writer

    every = every or {}
    with open(dst, "wb") as g:
        w = Writer(g)
        w.start(profile="ros2", library="test")
        copy_messages(w, src, lambda ch, n: ch.topic in keep and n % every.get(ch.topic, 1) == 0)
        w.finish()
    return dst


def truth_error(table, truth, col):
    t = table["unix_time_s"].to_numpy() - 1_700_000_000.0  # the synthetic run's start
    return table[col].to_numpy() - np.interp(t, truth["t_s"], truth[col])


def test_positions_from_odometry_without_navsatfix(written, synthetic, track, tmp_path):
    log = copy_mcap(written["mcap"], tmp_path / "odom.mcap",
                    ["/ins/imu", "/ins/odometry", "/ins/velocity", "/can/rx"])
    s = ingest([log], track=track)
    assert s.meta["nav"]["source"] == "driver"
    assert s.meta["nav"]["positions"].startswith("odometry pose (/ins/odometry")
    tb = s.table
    assert np.isfinite(tb["x_m"]).all() and not tb["gnss_gap"].any()
    for col in ("x_m", "y_m", "e_m"):  # the written noise: 2 cm
        err = truth_error(tb, synthetic.truth, col)
        assert np.median(np.abs(err)) < 0.03, col
    # lat/lon recovered from the track-frame positions: the NavSatFix the log was cut from
    full = ingest([written["mcap"]], track=track, mapping={**_driver_mapping()})
    assert np.nanmax(np.abs(tb["lat_rad"] - full.table["lat_rad"])) < 5e-8  # 0.3 m
    assert len(s.laps) == 1
    assert s.laps["lap_time_s"].iloc[0] == pytest.approx(full.laps["lap_time_s"].iloc[0],
                                                         abs=0.02)


def _driver_mapping():
    from lapkit.ingest import load_mapping

    mp = load_mapping()
    mp["nav"]["source"] = "driver"
    return mp


def test_driver_topics_at_oxts_rates_are_not_dropouts(written, synthetic, track, tmp_path):
    # the OxTS driver's defaults: NavSatFix 5 Hz, velocity 10 Hz (the IMU at 100 Hz)
    log = copy_mcap(written["mcap"], tmp_path / "rates.mcap",
                    ["/ins/imu", "/ins/nav_sat_fix", "/ins/velocity", "/can/rx"],
                    every={"/ins/nav_sat_fix": 20, "/ins/velocity": 10})
    s = ingest([log], track=track)
    tb = s.table
    assert s.meta["time"]["nav_gap_limit_s"] == pytest.approx(0.3, abs=1e-6)
    assert not tb["gnss_gap"].any() and s.meta["gnss_dropouts"] == []
    assert np.isfinite(tb["speed_mps"]).all()
    # 5 Hz positions interpolated linearly: the truth's every 20th sample interpolated the
    # same way (chords of 8 m, up to 0.4 m off the curve) plus the written 2 cm noise
    tr = synthetic.truth
    t = tb["unix_time_s"].to_numpy() - 1_700_000_000.0
    for col in ("x_m", "y_m"):
        chord = np.interp(t, tr["t_s"][::20], tr[col][::20])
        assert np.max(np.abs(chord - np.interp(t, tr["t_s"], tr[col]))) > 0.2  # a real test
        assert np.max(np.abs(tb[col].to_numpy() - chord)) < 0.1, col


def renamed_bag(src, bag, rename):
    """The ROS 1 bag ``src`` with only the topics of ``rename``, under their new names
    (rosbags' reader and writer)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer

    from lapkit.logs import msgdefs

    store = msgdefs.typestore_ros1()
    with AnyReader([src], default_typestore=store) as reader, Writer(bag) as w:
        conns = {}
        for c in reader.connections:
            if c.topic in rename:
                conns[c.id] = w.add_connection(rename[c.topic], c.msgtype, typestore=store)
        for c, t, raw in reader.messages([c for c in reader.connections if c.id in conns]):
            w.write(conns[c.id], t, raw)
    return bag


def test_ros1_bag_with_renamed_topics_through_a_mapping(written, synthetic, tmp_path):
    from lapkit.cli import app

    rename = {"/ins/imu": "/imu/data", "/ins/odometry": "/wheel/odom", "/can/rx": "/can/rx"}
    bag = renamed_bag(written["bag"], tmp_path / "foreign.bag", rename)
    mapping = tmp_path / "car.toml"
    mapping.write_text('[nav]\nimu = "/imu/data"\nodometry = "/wheel/odom"\n')
    out = tmp_path / "s.parquet"
    r = CliRunner().invoke(app, ["ingest", str(bag), "--track", "thunderhill_west",
                                 "--mapping", str(mapping), "-o", str(out)])
    assert r.exit_code == 0, r.output
    import pandas as pd

    tb = pd.read_parquet(out)
    assert np.median(np.abs(truth_error(tb, synthetic.truth, "y_m"))) < 0.03
    # without the mapping: one line naming what is missing and the topics found
    with pytest.raises(InputError, match=r"no navigation data.*topics found: /can/rx.*"
                                         r"/imu/data \(sensor_msgs/msg/Imu"):
        ingest([bag], track="thunderhill_west")


def test_the_error_gives_the_mapping_lines_that_read_a_foreign_bag(written, synthetic,
                                                                    tmp_path):
    """A ROS 1 driver's names (/fix, /imu/data, /vel): the message names what lapkit expects
    and the mapping lines; those lines, written to a file, read the bag."""
    rename = {"/ins/nav_sat_fix": "/fix", "/ins/imu": "/imu/data", "/ins/velocity": "/vel",
              "/can/rx": "/can/rx"}
    bag = renamed_bag(written["bag"], tmp_path / "ros1_driver.bag", rename)
    with pytest.raises(InputError) as info:
        ingest([bag], track="thunderhill_west")
    msg = str(info.value)
    assert "\n" not in msg
    assert 'lapkit reads [nav] nav_sat_fix = "/ins/nav_sat_fix", imu = "/ins/imu"' in msg
    hint = msg.split("a --mapping file with [nav] ")[1].split(" (one key a line)")[0]
    assert hint == 'nav_sat_fix = "/fix", imu = "/imu/data", velocity = "/vel"'
    mapping = tmp_path / "ros1.toml"
    mapping.write_text("[nav]\n" + "\n".join(hint.split(", ")) + "\n")
    s = ingest([bag], track="thunderhill_west", mapping=mapping)
    assert s.meta["nav"]["topics"] == ["/fix", "/imu/data", "/vel"]
    assert np.median(np.abs(truth_error(s.table, synthetic.truth, "x_m"))) < 0.03
