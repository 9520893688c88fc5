"""Thunderhill West build: closure, length, widths, edges, z/grade, determinism, shipped CSV.

Reference numbers are computed here independently of the builder where possible (an
equirectangular projection instead of lapkit.track.geodesy, brute-force nearest points).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lapkit.errors import OutputExistsError
from lapkit.track import thunderhill as th
from lapkit.track.kml import read_kml_arrays

ROOT = Path(__file__).resolve().parents[2]
KML_DIR = ROOT / "src/lapkit/track/data/thunderhill_west"
CSV = ROOT / "src/lapkit/track/data/thunderhill_west.csv"


@pytest.fixture(scope="module")
def data() -> th.CentrelineData:
    return th.build_thunderhill_west(KML_DIR)


def _equirect(fname: str) -> np.ndarray:
    """Trace in local metres by a simple equirectangular projection (independent check)."""
    lon, lat, alt = read_kml_arrays(KML_DIR / fname)[0]
    r_m, r_n = 6_356_000.0, 6_386_000.0  # meridian / prime-vertical radii near 39.5 deg N
    phi0 = np.radians(th.ORIGIN_LAT_DEG)
    x = r_n * np.cos(phi0) * np.radians(lon - th.ORIGIN_LON_DEG)
    y = r_m * np.radians(lat - th.ORIGIN_LAT_DEG)
    return np.column_stack([x, y, alt - th.ORIGIN_ALT_M])


def _dense(data: th.CentrelineData, k: int = 8):
    """Centreline densified by linear interpolation, with normals and widths."""
    C = np.column_stack([data.x, data.y])
    n = len(C)
    t = np.arange(n * k) / k
    i0 = np.floor(t).astype(int)
    i1 = (i0 + 1) % n
    f = (t - i0)[:, None]
    D = C[i0] * (1 - f) + C[i1] * f
    T = C[i1] - C[i0]
    T /= np.linalg.norm(T, axis=1)[:, None]
    N = np.column_stack([-T[:, 1], T[:, 0]])
    wl = data.width_left[i0] * (1 - f[:, 0]) + data.width_left[i1] * f[:, 0]
    wr = data.width_right[i0] * (1 - f[:, 0]) + data.width_right[i1] * f[:, 0]
    return D, N, wl, wr


def test_lap_closes_with_uniform_spacing(data):
    C = np.column_stack([data.x, data.y])
    step = np.hypot(*np.diff(np.vstack([C, C[:1]]), axis=0).T)
    assert step[-1] == pytest.approx(2.0, abs=0.05)  # last -> first, first point not repeated
    assert np.all(np.abs(step - 2.0) < 0.05)
    assert np.hypot(*(C[-1] - C[0])) > 1.0


def test_no_heading_or_curvature_jump_at_the_seam(data):
    C = np.column_stack([data.x, data.y])
    d = np.diff(np.vstack([C, C[:2]]), axis=0)  # ..., (n-1 -> 0), (0 -> 1)
    h = np.arctan2(d[:, 1], d[:, 0])
    dh = np.angle(np.exp(1j * np.diff(h)))  # turning per 2 m step
    seam = dh[-1]  # turn at point 0, between segment n-1->0 and 0->1
    assert abs(seam) < 0.05  # < 3 deg per 2 m
    assert abs(seam - dh[-2]) < 0.015 and abs(seam - dh[0]) < 0.015  # no curvature jump
    # no rougher than the rest of the lap: second difference of the heading at the seam
    dh_closed = np.concatenate([dh[-1:], dh[:-1]])  # turn at point 0, 1, ..., n-1
    jerk = np.abs(np.roll(dh_closed, -1) - 2 * dh_closed + np.roll(dh_closed, 1))
    assert max(jerk[0], jerk[1], jerk[-1]) <= jerk[5:-5].max()
    # Closed counter-clockwise lap: total turning is +2 pi (left turns positive).
    assert np.sum(dh) == pytest.approx(2 * np.pi, abs=1e-6)


def test_length_matches_independent_closed_centre_trace(data):
    centre = _equirect("center_rtk.kml")[:, :2]
    trace_len = np.sum(np.hypot(*np.diff(centre, axis=0).T))
    # the gap, bridged along the outside trace between its nearest points to both ends
    out = _equirect("outside_rtk.kml")[:, :2]
    a = int(np.argmin(np.hypot(*(out - centre[-1]).T)))
    b = a + int(np.argmin(np.hypot(*(out[a:] - centre[0]).T)))
    gap = np.sum(np.hypot(*np.diff(out[a : b + 1], axis=0).T))
    assert 100 < gap < 180  # the 76 m chord would cut through the infield
    reference = trace_len + gap
    assert 2500 < data.length_m < 2900
    assert data.length_m == pytest.approx(reference, rel=0.04)


def test_widths_plausible_and_smooth(data):
    assert np.all(data.width_left > 0) and np.all(data.width_right > 0)
    total = data.width_left + data.width_right
    assert np.all((total >= 8.0) & (total <= 25.0))
    assert total.min() == pytest.approx(th.NOMINAL_WIDTH_M, abs=0.01)
    for w in (data.width_left, data.width_right):
        assert np.max(np.abs(np.diff(np.append(w, w[0])))) < 0.15  # per 2 m


def test_centreline_follows_centre_trace(data):
    D, N, wl, wr = _dense(data)
    Q = _equirect("center_rtk.kml")[:, :2]
    dist, j = cKDTree(D).query(Q)
    assert np.median(dist) < 3.0
    e = np.einsum("ij,ij->i", Q - D[j], N[j])
    assert np.all((e < wl[j]) & (e > -wr[j]))  # the driven lap is on the track everywhere


def test_kept_traces_lie_within_edges_and_on_the_measured_sides(data):
    D, N, wl, wr = _dense(data)
    tree = cKDTree(D)
    masks = data.diagnostics["masks"]
    traces = data.diagnostics["traces"]
    assert masks["center"].all()
    side = {}
    for key in ("inside", "outside"):
        Q = traces[key].xyz[masks[key], :2]
        assert len(Q) > 1000
        _, j = tree.query(Q)
        e = np.einsum("ij,ij->i", Q - D[j], N[j])
        clearance = np.minimum(wl[j] - e, wr[j] + e)
        assert clearance.min() > 0.5  # edges at least half the 1 m margin beyond the lines
        assert np.percentile(clearance, 1) > 0.9
        side[key] = np.mean(e > 0)
    assert side["outside"] > 0.9 and side["inside"] < 0.1  # outside = left, inside = right


def test_pit_lane_is_not_part_of_the_lap(data):
    # The pit lane runs 12 m east of the main straight; the inside trace drives it once.
    ins = data.diagnostics["traces"]["inside"].xyz[:, :2]
    kept = data.diagnostics["masks"]["inside"]
    pit = (ins[:, 0] > 5) & (ins[:, 1] > 60) & (ins[:, 1] < 250)
    assert pit.sum() > 50
    assert not kept[pit].any()


def test_z_range_and_grade(data):
    kml_z = np.concatenate([_equirect(f)[:, 2] for f in ("center_rtk.kml", "outside_rtk.kml")])
    assert data.z.min() == pytest.approx(kml_z.min(), abs=1.5)
    assert data.z.max() == pytest.approx(kml_z.max(), abs=1.5)
    C = np.column_stack([data.x, data.y, data.z])
    d = np.diff(np.vstack([C, C[:1]]), axis=0)
    grade = -d[:, 2] / np.hypot(d[:, 0], d[:, 1])  # + downhill, lap closes in z
    assert np.max(np.abs(grade)) < 0.12
    assert np.max(np.abs(np.diff(np.append(grade, grade[0])))) < 0.01  # no 1 m steps
    assert np.all(data.bank == 0.0)


def test_build_is_deterministic(data):
    again = th.build_thunderhill_west(KML_DIR)
    for name in ("x", "y", "z", "width_left", "width_right", "bank"):
        np.testing.assert_array_equal(getattr(again, name), getattr(data, name))
    assert th.native_csv_text(again) == th.native_csv_text(data)


def _read_native(text: str):
    lines = text.splitlines()
    meta = [ln for ln in lines if ln.startswith("#")]
    rest = [ln for ln in lines if not ln.startswith("#")]
    return meta, rest[0], np.loadtxt(rest[1:], delimiter=",", ndmin=2)


def test_committed_csv_equals_fresh_build(data):
    meta, header, rows = _read_native(CSV.read_text())
    fmeta, fheader, frows = _read_native(th.native_csv_text(data))
    assert meta == fmeta and header == fheader
    assert rows.shape == frows.shape
    # identical here (byte for byte); allow one unit of the last printed digit elsewhere
    assert np.max(np.abs(rows - frows)) <= 1.1e-3, "run commands/build-tracks"


def test_native_csv_format():
    text = CSV.read_text()
    meta, header, rows = _read_native(text)
    keys = dict(m[2:].split("=", 1) for m in meta)
    assert keys["name"] == "thunderhill_west"
    assert keys["closed"] == "true"
    assert keys["built_by"] == "commands/build-tracks"
    assert keys["licence"] == "no licence file; geographic facts"
    for k in ("source", "origin_lat_deg", "origin_lon_deg", "origin_alt_m", "nominal_width_m"):
        assert k in keys
    assert float(keys["origin_lat_deg"]) == pytest.approx(39.5356225032, abs=1e-6)
    assert header == "x_m,y_m,z_m,w_tr_right_m,w_tr_left_m,banking_rad"
    assert rows.shape[1] == 6 and 1250 < rows.shape[0] < 1450
    assert not np.allclose(rows[0, :2], rows[-1, :2])  # first point not repeated
    assert np.hypot(*rows[0, :2]) < 3.0  # starts at the start/finish line (origin)
    assert text.endswith("\n") and "\r" not in text


def test_write_refuses_overwrite_and_cli_errors(data, tmp_path, capsys):
    out = tmp_path / "t.csv"
    th.write_native_csv(data, out)
    with pytest.raises(OutputExistsError):
        th.write_native_csv(data, out)
    th.write_native_csv(data, out, force=True)
    assert out.read_text() == th.native_csv_text(data)
    assert th.main(["--kml-dir", str(tmp_path / "nowhere"), "-o", str(out), "--force"]) == 2
    assert "error:" in capsys.readouterr().err
