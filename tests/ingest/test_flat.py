"""A log on no track (``--track flat``, or no ``--track``): the shipped calibration manoeuvre
(straight-line full-throttle runs and brake steps on a flat pad) goes on a local plane at the
first fix, checked against its NavSatFix fixes converted here (hand-written WGS-84 → ECEF →
ENU, not lapkit's geodesy) and the simulator's truth; ``Session.load``, ``calibrate`` (k from
the pitch, tyres from a ramp-steer on the pad) and the refusals of replay and report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lapkit.errors import InputError
from lapkit.ingest.session import Session
from tests._cli import run_main
from tests._mcap import lapkit_rows

LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "manoeuvre_steps.mcap"
TRACK_COLUMNS = ("s_m", "e_m", "dphi_rad", "s_unwrapped_m", "lap_distance_m")

# WGS-84, written out here so that the expected positions owe nothing to lapkit.track.geodesy
A_M = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)


def _ecef(lat_deg, lon_deg, h_m):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    return np.array([(n + h_m) * np.cos(lat) * np.cos(lon),
                     (n + h_m) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - E2) + h_m) * np.sin(lat)])


def _enu(lat_deg, lon_deg, h_m, lat0, lon0, h0):
    d = _ecef(lat_deg, lon_deg, h_m) - _ecef(lat0, lon0, h0)[:, None]
    la, lo = np.radians(lat0), np.radians(lon0)
    east = -np.sin(lo) * d[0] + np.cos(lo) * d[1]
    north = -np.sin(la) * np.cos(lo) * d[0] - np.sin(la) * np.sin(lo) * d[1] + np.cos(la) * d[2]
    return east, north


def _fixes(log: Path) -> np.ndarray:
    """(UNIX s, lat, lon, alt, status) of every NavSatFix, read with mcap_ros2's decoder."""
    rows = []
    with log.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        messages = [m for *_, m in reader.iter_decoded_messages(topics=["/ins/nav_sat_fix"])]
    for msg in messages:
        rows.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, msg.latitude,
                     msg.longitude, msg.altitude, msg.status.status))
    return np.array(rows)


def _truth(log: Path) -> dict[str, np.ndarray]:
    rows = lapkit_rows(log, "/lapkit/truth")
    return {k: np.array([r[k] for r in rows], float) for k in rows[0]}


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    """The manoeuvre ingested with no --track and with --track flat (paths)."""
    d = tmp_path_factory.mktemp("flat")
    out = {}
    for name, extra in (("none", ()), ("flat", ("--track", "flat"))):
        out[name] = d / f"{name}.parquet"
        code, err = run_main("ingest", LOG, *extra, "-o", out[name])
        assert code == 0, err
    return out


def test_no_track_and_track_flat_are_one_thing(flat):
    a, b = pd.read_parquet(flat["none"]), pd.read_parquet(flat["flat"])
    pd.testing.assert_frame_equal(a, b)


def test_positions_are_enu_about_the_first_fix(flat):
    tab = pd.read_parquet(flat["none"])
    meta = json.loads(flat["none"].with_suffix(".json").read_text())
    fixes = _fixes(LOG)
    first = fixes[fixes[:, 4] == 0][0]  # NavSatFix status 0: a fix
    o = meta["origin"]
    # the origin is the log's first fix (this log's NCOM and NavSatFix carry the same fixes)
    assert (o["origin_lat_deg"], o["origin_lon_deg"]) == pytest.approx(
        (first[1], first[2]), abs=1e-9)  # 1e-9 deg ≈ 0.1 mm
    assert o["origin_alt_m"] == pytest.approx(first[3], abs=0.01)
    assert meta["origin_t_s"] == pytest.approx(first[0] - meta["t0_unix_s"], abs=0.01)
    east, north = _enu(fixes[:, 1], fixes[:, 2], fixes[:, 3], first[1], first[2], first[3])
    t = fixes[:, 0] - meta["t0_unix_s"]
    x = np.interp(t, tab["t_s"], tab["x_m"])
    y = np.interp(t, tab["t_s"], tab["y_m"])
    assert east[-1] > 1000.0  # the runs cover a kilometre: a flat-earth error would show
    assert np.max(np.abs(x - east)) < 0.01 and np.max(np.abs(y - north)) < 0.01
    assert tab["x_m"].iloc[0] == pytest.approx(0.0, abs=1e-6)
    # against the simulator's truth: the pad's x east is the truth's s, y north its e (about
    # the track origin; the first fix is off it by the 2 cm position noise)
    truth = _truth(LOG)
    x_t = np.interp(truth["t_s"], tab["t_s"], tab["x_m"]) - truth["s_m"]
    y_t = np.interp(truth["t_s"], tab["t_s"], tab["y_m"]) - truth["e_m"]
    for err in (x_t, y_t):
        assert np.sqrt(np.mean(err**2)) < 0.04 and np.max(np.abs(err)) < 0.15


def test_the_sidecar_says_flat_and_there_is_no_s_e_or_lap(flat):
    meta = json.loads(flat["none"].with_suffix(".json").read_text())
    assert meta["track"] == "flat" and meta["track_length_m"] is None
    assert meta["frame"].startswith("local plane at the first fix (39.5356")
    assert meta["laps"] == [] and meta["turns_m"] == {}
    assert "on_track_fraction" not in meta
    tab = pd.read_parquet(flat["none"])
    for col in TRACK_COLUMNS:
        assert tab[col].isna().all(), col
    assert tab["lap"].isna().all()
    assert tab["speed_mps"].max() > 30.0 and tab["pitch_rad"].notna().all()


def test_session_load_round_trip(flat):
    s = Session.load(flat["none"])
    assert s.track.flat and s.track.name == "flat" and len(s.laps) == 0
    pd.testing.assert_frame_equal(s.table, pd.read_parquet(flat["none"]))
    assert s.track.origin[:2] == (s.meta["origin"]["origin_lat_deg"],
                                  s.meta["origin"]["origin_lon_deg"])
    assert s.track.interp("grade_rad", [0.0, 500.0]).tolist() == [0.0, 0.0]
    assert np.isinf(s.track.interp("width_left_m", 10.0))
    with pytest.raises(InputError, match="flat-plane session"):
        Session.load(flat["none"], track="thunderhill_west")
    with pytest.raises(InputError, match="no turns"):
        s.partial_times("T1", "T2")


def test_the_adapter_and_the_road_of_a_flat_session(flat):
    from lapkit.model import IP
    from lapkit.replay.adapter import signals_from_session

    s = Session.load(flat["none"])
    sig = signals_from_session(s)
    assert set(sig.reason) == {"no_track"} and not sig.valid.any()
    assert np.all(sig.e_m == 0.0) and np.all(sig.dphi_rad == 0.0)
    p = s.track.road_sampler().model_parameters(np.array([0.0, 1e4, np.nan]), mu_front=0.9,
                                                mu_rear=1.1)
    for name in ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm", "ay_ff_mps2"):
        assert np.all(p[:, IP[name]] == 0.0), name
    assert np.all(p[:, IP["mu_front"]] == 0.9) and np.all(p[:, IP["mu_rear"]] == 1.1)


def test_calibrate_fits_k_on_the_pad(flat, tmp_path, lc500):
    out = tmp_path / "car.toml"
    code, err = run_main("calibrate", flat["none"], "-o", out)
    assert code == 0, err
    meta = json.loads(out.with_name("car.calibration.json").read_text())
    k = meta["parameters"]["load_transfer.k_1ps"]["value"]
    # independent: the plant's true dF_z regressed on d(dF_z)/dt = k (h/L m a_x − dF_z)
    truth = _truth(LOG)
    c = lc500.chassis
    x = c.cg_height_m / c.wheelbase_m * c.mass_kg * truth["ax_tyre_mps2"] - truth["dfz_n"]
    k_truth = float(x @ np.gradient(truth["dfz_n"], truth["t_s"]) / (x @ x))
    assert k == pytest.approx(k_truth, rel=0.10)
    assert k == pytest.approx(3.01, rel=0.10)  # the LC 500's, the plant of this log
    # a straight line: no cornering for the tyres, said with what it lacks
    assert meta["not_fitted"]["tyres"].startswith("tyres not fitted: the sessions corner at "
                                                  "|a_y| > 0.3 g for 0.0 s")


def test_calibrate_fits_the_tyres_on_a_ramp_steer_on_the_pad(tmp_path, lc500):
    log = tmp_path / "ramp.mcap"
    code, err = run_main("simulate", "--manoeuvre", "ramp-steer", "--duration", "25",
                         "--seed", "4", "-o", log)
    assert code == 0, err
    session = tmp_path / "ramp.parquet"
    code, err = run_main("ingest", log, "-o", session)
    assert code == 0, err
    out = tmp_path / "car.toml"
    code, err = run_main("calibrate", session, "--only", "tyres", "-o", out)
    assert code == 0, err
    p = json.loads(out.with_name("car.calibration.json").read_text())["parameters"]
    # the plant is the LC 500 preset (load-proportional stiffness about its nominal loads)
    for axle in ("front", "rear"):
        c = p[f"tyres.cornering_stiffness_{axle}_npr"]["value"]
        assert c == pytest.approx(getattr(lc500.tyres, f"cornering_stiffness_{axle}_npr"),
                                  rel=0.10)


def test_replay_and_report_refuse_a_flat_session_in_one_line(flat, tmp_path):
    code, err = run_main("replay", flat["none"], "--reference", tmp_path / "ref.parquet",
                         "-o", tmp_path / "r.parquet")
    assert code == 2 and err.count("\n") == 1
    assert "a flat-plane session has no track to drive: replay needs a track" in err
    code, err = run_main("report", flat["none"], "-o", tmp_path / "r.html")
    assert code == 2 and err.count("\n") == 1 and "the report needs a track" in err
    assert not list(tmp_path.iterdir())


def test_odometry_positions_go_on_the_plane_at_their_first_fix(flat, tmp_path):
    from tests.ingest.test_nav_sources import copy_mcap

    log = copy_mcap(LOG, tmp_path / "odom.mcap",
                    ["/ins/imu", "/ins/odometry", "/ins/velocity", "/can/rx"])
    out = tmp_path / "odom.parquet"
    code, err = run_main("ingest", log, "--track", "flat", "-o", out)
    assert code == 0, err
    s = Session.load(out)
    assert s.meta["nav"]["positions"].startswith("odometry pose")
    assert s.meta["origin"] is None and "map frame" in s.meta["frame"]
    tab, ncom = s.table, pd.read_parquet(flat["none"])
    assert tab["lat_rad"].isna().all() and tab[["x_m", "y_m"]].iloc[0].tolist() == [0, 0]
    # the same car on the same plane: the two first fixes differ by the position noise
    # (2 cm), the 10 Hz pose interpolated to 100 Hz by a few cm more at 30 m/s
    t = ncom["t_s"].to_numpy()
    for col in ("x_m", "y_m"):
        err = np.interp(t, tab["t_s"], tab[col]) - ncom[col].to_numpy()
        assert np.median(np.abs(err)) < 0.06, col
