"""Loaders, the native format round trip, the registry, and every shipped track."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lapkit.errors import OutputExistsError, TrackError
from lapkit.track import (
    DATA_DIR,
    Track,
    import_track,
    list_tracks,
    load_track,
    load_track_file,
    save_user_track,
)

RDB = DATA_DIR / "racetrack_database"
D3 = DATA_DIR / "3d"


def polygon_length(x, y, closed=True):
    d = np.hypot(np.diff(x), np.diff(y)).sum()
    if closed:
        d += math.hypot(x[0] - x[-1], y[0] - y[-1])
    return float(d)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def circle_rows(R=80.0, n=120):
    u = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return R * np.cos(u), R * np.sin(u), u


# ---------------------------------------------------------------- formats
def test_tumftm_file(tmp_path):
    x, y, _ = circle_rows()
    lines = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"]
    lines += [f"{a:.6f},{b:.6f},4.0,6.0" for a, b in zip(x, y, strict=True)]
    p = write(tmp_path / "MyRing.csv", "\n".join(lines) + "\n")
    t = load_track_file(p)
    assert t.name == "my_ring" and t.closed
    assert np.allclose(t.width_left_m, 6.0) and np.allclose(t.width_right_m, 4.0)
    assert np.allclose(t.z_m, 0.0) and np.allclose(t.bank_rad, 0.0)
    assert t.length_m == pytest.approx(2 * math.pi * 80, rel=1e-4)
    assert t.metadata["format"] == "tumftm"


def test_centreline_with_banking_file(tmp_path):
    x, y, u = circle_rows()
    bank = -0.1 - 0.05 * np.cos(u)
    lines = ["x_m,y_m,w_tr_right_m,w_tr_left_m,banking_rad"]
    lines += [f"{a},{b},5,5,{c}" for a, b, c in zip(x, y, bank, strict=True)]
    p = write(tmp_path / "oval.csv", "\n".join(lines) + "\n")
    t = load_track_file(p, smooth_bank_m=0.0)
    # bank used unchanged (lapkit convention); compare at the same angle u
    uu = np.arctan2(t.y_m, t.x_m)
    assert np.allclose(t.bank_rad, -0.1 - 0.05 * np.cos(uu), atol=2e-3)


def test_native_format_metadata_and_roundtrip(tmp_path):
    x, y, u = circle_rows(R=100.0, n=300)
    z = 30 + 5 * np.sin(u)
    lines = [
        "# origin_lat_deg=39.53",
        "# origin_lon_deg=-122.33",
        "# source=synthetic test ring",
        "# licence=CC0",
        "x_m,y_m,z_m,w_tr_right_m,w_tr_left_m,banking_rad",
    ]
    lines += [f"{a},{b},{c},4,5,0.02" for a, b, c in zip(x, y, z, strict=True)]
    p = write(tmp_path / "ring.csv", "\n".join(lines) + "\n")
    t = load_track_file(p)
    assert t.metadata["origin_lat_deg"] == pytest.approx(39.53)
    assert t.metadata["source"] == "synthetic test ring" and t.metadata["licence"] == "CC0"
    assert t.summary()["source"] == "synthetic test ring"
    assert float(np.ptp(t.z_m)) == pytest.approx(10.0, rel=0.05)

    out = t.save_csv(tmp_path / "saved.csv")
    with pytest.raises(OutputExistsError):
        t.save_csv(out)
    t2 = load_track_file(out)
    assert t2.name == t.name and t2.closed
    assert t2.length_m == pytest.approx(t.length_m, rel=1e-7)
    assert len(t2.s_m) == len(t.s_m)
    for f in ("x_m", "y_m", "z_m", "width_left_m", "width_right_m", "bank_rad"):
        assert np.allclose(getattr(t2, f), getattr(t, f), atol=2e-6), f
    assert np.allclose(t2.curvature_1pm, t.curvature_1pm, atol=1e-6)
    assert np.allclose(t2.grade_rad, t.grade_rad, atol=1e-5)
    assert t2.metadata["origin_lon_deg"] == pytest.approx(-122.33)


def test_open_track_metadata(tmp_path):
    lines = ["# closed=false", "x_m,y_m,z_m,w_tr_right_m,w_tr_left_m,banking_rad"]
    lines += [f"{i * 5.0},0,{i * 0.25},3,3,0" for i in range(40)]
    p = write(tmp_path / "hillclimb.csv", "\n".join(lines) + "\n")
    t = load_track_file(p)
    assert not t.closed and t.length_m == pytest.approx(195.0)
    assert np.allclose(t.grade_rad, -math.atan(0.05), atol=1e-6)  # uphill: theta < 0


def test_bounds_file_either_column_order(tmp_path):
    R, hw = 100.0, 5.0
    u = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    L = np.column_stack([(R - hw) * np.cos(u), (R - hw) * np.sin(u), np.full(u.size, 2.0)])
    Rt = np.column_stack([(R + hw) * np.cos(u), (R + hw) * np.sin(u), np.full(u.size, 1.0)])
    cols_a = ["right_bound_x", "right_bound_y", "right_bound_z"]
    cols_b = ["left_bound_x", "left_bound_y", "left_bound_z"]
    df = pd.DataFrame(np.hstack([Rt, L]), columns=cols_a + cols_b)
    df = pd.concat([df.iloc[:10], df.iloc[5:10], df.iloc[10:]])  # duplicated rows
    p1 = tmp_path / "b1.csv"
    df.to_csv(p1, index=False)
    p2 = tmp_path / "b2.csv"
    df[cols_b + cols_a].to_csv(p2, index=False)
    for p in (p1, p2):
        t = load_track_file(p)
        assert t.metadata["format"] == "bounds3d"
        assert np.allclose(t.width_left_m, hw, atol=0.01)
        assert np.allclose(t.width_right_m, hw, atol=0.01)
        assert np.allclose(t.bank_rad, math.asin(1.0 / math.hypot(2 * hw, 1.0)), atol=1e-4)
        assert np.allclose(t.z_m, 1.5)


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "text, match",
    [
        ("x_m,y_m,w_tr_left_m\n0,0,1\n1,0,1\n2,1,1\n3,3,1\n", "missing column.*w_tr_right_m"),
        ("x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,1\n1,0,1,1\n2,1,1,1\n", "too few points"),
        (
            "x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,1\n1,,1,1\n2,1,1,1\n3,3,1,1\n4,2,1,1\n",
            "y_m.*NaN",
        ),
        ("time,lat,lon\n0,1,2\n", "unknown track format.*time, lat, lon"),
        ("x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,a\n", "non-numeric"),
        ("", "no header"),
        (
            "left_bound_x,left_bound_y,left_bound_z,right_bound_x,right_bound_y\n0,0,0,1,1\n",
            "missing column.*right_bound_z",
        ),
    ],
)
def test_bad_files(tmp_path, text, match):
    p = write(tmp_path / "bad_track.csv", text)
    with pytest.raises(TrackError, match=match) as exc:
        load_track_file(p)
    assert "bad_track.csv" in str(exc.value)
    assert "\n" not in str(exc.value)


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(TrackError, match=r"nope.csv"):
        load_track_file(tmp_path / "nope.csv")
    with pytest.raises(TrackError, match=r"unknown track 'xyz'; available: .*monza"):
        load_track("xyz")


def test_nan_inside_bounds_is_an_error(tmp_path):
    rows = ["left_bound_x,left_bound_y,left_bound_z,right_bound_x,right_bound_y,right_bound_z"]
    for i in range(20):
        a = 2 * math.pi * i / 20
        lx = "nan" if i == 7 else f"{95 * math.cos(a)}"
        rows.append(f"{lx},{95 * math.sin(a)},0,{105 * math.cos(a)},{105 * math.sin(a)},0")
    p = write(tmp_path / "holes.csv", "\n".join(rows) + "\n")
    with pytest.raises(TrackError, match=r"holes.csv.*left boundary.*row 8"):
        load_track_file(p)


# ---------------------------------------------------------------- registry
def test_list_tracks_contents():
    rows = list_tracks()
    names = [r.name for r in rows]
    for n in (
        "monza",
        "spa",
        "brands_hatch",
        "mexico_city",
        "ims",
        "mount_panorama",
        "thunderhill_east",
        "lvms",
    ):
        assert n in names
    assert len(names) == len(set(names))
    kinds = {r.name: r.kind for r in rows}
    assert kinds["monza"] == "flat" and kinds["lvms"] == "banked"
    assert kinds["mount_panorama"] == "3d"
    assert ("thunderhill_west" in names) == (DATA_DIR / "thunderhill_west.csv").is_file()
    _name, desc, _kind, source = rows[0]
    assert source and desc


def test_user_tracks(tmp_path, monkeypatch):
    monkeypatch.setenv("LAPKIT_TRACK_DIR", str(tmp_path / "tracks"))
    x, y, _ = circle_rows()
    lines = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"]
    lines += [f"{a},{b},4,4" for a, b in zip(x, y, strict=True)]
    src = write(tmp_path / "Club Circuit.csv", "\n".join(lines) + "\n")
    t = import_track(src)
    assert t.name == "club_circuit"
    path = save_user_track(t)
    assert path == tmp_path / "tracks" / "club_circuit.csv"
    assert "club_circuit" in [r.name for r in list_tracks()]
    t2 = load_track("club_circuit")
    assert t2.length_m == pytest.approx(t.length_m, rel=1e-7)
    with pytest.raises(OutputExistsError):
        save_user_track(t)
    save_user_track(t, force=True)
    t3 = import_track(src, name="Monza")
    with pytest.raises(TrackError, match=r"shipped"):
        save_user_track(t3)
    # a path works as well as a name
    assert load_track(str(path)).length_m == pytest.approx(t.length_m, rel=1e-7)


def test_load_track_is_cached():
    assert load_track("monza") is load_track("monza")


# ---------------------------------------------------------------- shipped tracks
RDB_FILES = sorted(RDB.glob("*.csv"))


def spike_free(t: Track):
    dk = np.abs(np.diff(t.curvature_1pm)) / t.ds_m
    assert dk.max() < 0.03, f"{t.name}: max |dkappa/ds| = {dk.max():.3g} 1/m^2"
    assert np.abs(t.dgrade_1pm).max() < 0.01, t.name
    db = np.abs(np.diff(t.bank_rad)) / t.ds_m
    assert db.max() < 0.02, t.name


def test_racetrack_database_tracks():
    assert len(RDB_FILES) == 25
    for f in RDB_FILES:
        raw = np.loadtxt(f, delimiter=",", comments="#")
        raw_len = polygon_length(raw[:, 0], raw[:, 1])
        from lapkit.track.loaders import snake_name

        t = load_track(snake_name(f.stem))
        # the spline is slightly longer than the chord polygon, smoothing shortens it a bit
        assert t.length_m == pytest.approx(raw_len, rel=3e-3), f.stem
        assert 2000 < t.length_m < 7100
        assert t.closed and np.allclose(t.z_m, 0) and np.allclose(t.grade_rad, 0)
        assert t.summary()["min_radius_m"] > 5.0
        w = t.width_left_m + t.width_right_m
        raw_w = raw[:, 2] + raw[:, 3]
        assert w.min() >= raw_w.min() - 0.1 and w.max() <= raw_w.max() + 0.1
        spike_free(t)


def test_monza_length():
    raw = np.loadtxt(RDB / "Monza.csv", delimiter=",", comments="#")
    t = load_track("monza")
    assert t.length_m == pytest.approx(polygon_length(raw[:, 0], raw[:, 1]), rel=2e-3)
    assert 5700 < t.length_m < 5900


def test_mount_panorama():
    raw = pd.read_csv(D3 / "mount_panorama_bounds_3d.csv")
    zc = 0.5 * (raw["left_bound_z"] + raw["right_bound_z"])
    t = load_track("mount_panorama")
    sm = t.summary()
    assert sm["elevation_range_m"] > 150
    assert sm["elevation_range_m"] == pytest.approx(float(np.ptp(zc)), rel=0.03)
    assert 0.05 < sm["max_grade_rad"] < 0.35
    cx = 0.5 * (raw["left_bound_x"] + raw["right_bound_x"]).to_numpy()
    cy = 0.5 * (raw["left_bound_y"] + raw["right_bound_y"]).to_numpy()
    assert t.length_m == pytest.approx(polygon_length(cx[:-1], cy[:-1]), rel=5e-3)
    # widths: the raw row-pair distance is the total width
    wraw = np.hypot(
        raw["left_bound_x"] - raw["right_bound_x"], raw["left_bound_y"] - raw["right_bound_y"]
    )
    w = t.width_left_m + t.width_right_m
    assert np.median(w) == pytest.approx(float(np.median(wraw)), rel=0.02)
    # the track climbs and descends: integral of -tan(theta) ds returns to the start height
    assert abs(np.sum(-np.tan(t.grade_rad)) * t.ds_m) < 1.0
    spike_free(t)


def test_thunderhill_east():
    t = load_track("thunderhill_east")
    sm = t.summary()
    assert 4400 < t.length_m < 4800
    assert sm["elevation_min_m"] > 20 and sm["elevation_max_m"] < 60
    assert sm["max_grade_rad"] > 0.02
    assert sm["width_min_m"] > 5
    spike_free(t)


def test_lvms_bank():
    raw = pd.read_csv(D3 / "LVMS_2d_centerline_banking.csv")
    t = load_track("lvms")
    assert t.length_m == pytest.approx(
        polygon_length(raw["x_m"].to_numpy(), raw["y_m"].to_numpy()), rel=2e-3
    )
    assert np.degrees(t.bank_rad).min() >= -21 and np.degrees(t.bank_rad).max() <= -5
    # counter-clockwise oval: the corners turn left and are banked into the turn (psi < 0)
    corner = t.curvature_1pm > 0.5 * t.curvature_1pm.max()
    assert t.interp("heading_rad", t.length_m) - t.heading_rad[0] == pytest.approx(2 * math.pi)
    straight = np.abs(t.curvature_1pm) < 0.1 * t.curvature_1pm.max()
    assert np.mean(t.bank_rad[corner]) < np.radians(-15) < np.mean(t.bank_rad[straight])
    assert np.all(t.bank_rad < 0)
    spike_free(t)


def test_format_option(tmp_path):
    x, y, _ = circle_rows()
    lines = ["x_m,y_m,z_m,w_tr_right_m,w_tr_left_m,banking_rad"]
    lines += [f"{a},{b},0,4,4,0" for a, b in zip(x, y, strict=True)]
    p = write(tmp_path / "ring.csv", "\n".join(lines) + "\n")
    for fmt in ("native", "banking", "centreline"):
        assert load_track_file(p, fmt=fmt).length_m == pytest.approx(2 * math.pi * 80, rel=1e-4)
    with pytest.raises(TrackError, match=r"ring\.csv.*unknown track format 'gpx'"):
        load_track_file(p, fmt="gpx")


def test_thunderhill_west_if_shipped():
    if not (DATA_DIR / "thunderhill_west.csv").is_file():
        pytest.skip("thunderhill_west.csv not built yet")
    t = load_track("thunderhill_west")
    assert t.closed and 2300 < t.length_m < 2800
    assert t.metadata.get("origin_lat_deg") is not None
    spike_free(t)
