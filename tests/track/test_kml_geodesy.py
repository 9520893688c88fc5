"""KML reader and WGS-84 ENU geodesy, checked against independent formulas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

from lapkit.errors import TrackError
from lapkit.track.geodesy import (
    WGS84_A,
    WGS84_E2,
    ecef_to_geodetic,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_enu,
)
from lapkit.track.kml import read_kml_arrays, read_kml_linestrings

KML_DIR = Path(__file__).resolve().parents[2] / "src/lapkit/track/data/thunderhill_west"
LAT0, LON0, ALT0 = 39.535623, -122.338478, 88.0  # Thunderhill West


# ----------------------------------------------------------------------------- geodesy


def _ecef_distance(lat1, lon1, h1, lat2, lon2, h2):
    a = np.stack(geodetic_to_ecef(lat1, lon1, h1))
    b = np.stack(geodetic_to_ecef(lat2, lon2, h2))
    return np.linalg.norm(a - b, axis=0)


def test_round_trip_geodetic_enu_geodetic():
    rng = np.random.default_rng(1)
    lat = LAT0 + rng.uniform(-0.05, 0.05, 500)
    lon = LON0 + rng.uniform(-0.05, 0.05, 500)
    alt = rng.uniform(-50.0, 500.0, 500)
    x, y, z = geodetic_to_enu(lat, lon, alt, LAT0, LON0, ALT0)
    lat2, lon2, alt2 = enu_to_geodetic(x, y, z, LAT0, LON0, ALT0)
    assert np.max(_ecef_distance(lat, lon, alt, lat2, lon2, alt2)) < 1e-6
    assert np.max(np.abs(alt2 - alt)) < 1e-6


def test_round_trip_enu_geodetic_enu_and_origin():
    x = np.array([0.0, 1234.5, -800.0, 3.0])
    y = np.array([0.0, -300.0, 2500.0, 4.0])
    z = np.array([0.0, 12.0, -7.5, 10.0])
    lat, lon, alt = enu_to_geodetic(x, y, z, LAT0, LON0, ALT0)
    x2, y2, z2 = geodetic_to_enu(lat, lon, alt, LAT0, LON0, ALT0)
    assert np.max(np.abs(np.stack([x2 - x, y2 - y, z2 - z]))) < 1e-6
    # the origin itself, and a point straight above it
    e, n, u = geodetic_to_enu([LAT0, LAT0], [LON0, LON0], [ALT0, ALT0 + 10.0], LAT0, LON0, ALT0)
    np.testing.assert_allclose(np.stack([e, n, u]), [[0, 0], [0, 0], [0, 10.0]], atol=1e-9)


def test_ecef_to_geodetic_known_points():
    lat, lon, h = ecef_to_geodetic(
        [WGS84_A, 0.0], [0.0, 0.0], [0.0, WGS84_A * (1 - 1 / 298.257223563)]
    )
    np.testing.assert_allclose(lat, [0.0, 90.0], atol=1e-12)
    np.testing.assert_allclose(lon, [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(h, [0.0, 0.0], atol=1e-6)


def _meridian_arc(lat1_deg: float, lat2_deg: float) -> float:
    """Meridian arc length by numerical integration of M(φ) = a(1-e²)/(1-e² sin²φ)^1.5."""

    def m(phi):
        return WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * np.sin(phi) ** 2) ** 1.5

    return quad(m, np.radians(lat1_deg), np.radians(lat2_deg), epsabs=1e-9)[0]


def test_1000_m_north_matches_meridian_arc():
    lat, lon, h = enu_to_geodetic(0.0, 1000.0, 0.0, LAT0, LON0, ALT0)
    assert abs(float(lon) - LON0) < 1e-12
    # Arc length along the meridian at the origin's height: tangent-plane distance d maps to
    # the arc R*atan(d/R) = d - 8e-6 m at this scale, so 1000 m to well within a millimetre.
    arc = _meridian_arc(LAT0, float(lat))
    m0 = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * np.sin(np.radians(LAT0)) ** 2) ** 1.5
    arc_at_height = arc * (m0 + ALT0) / m0
    assert arc_at_height == pytest.approx(1000.0, abs=1e-3)
    # The tangent plane rises above the curved surface by d^2 / (2 R).
    assert float(h) - ALT0 == pytest.approx(1000.0**2 / (2 * m0), abs=1e-3)


def test_1000_m_north_matches_one_degree_series():
    # Length of one degree of latitude on WGS-84 (standard series), at the mid latitude.
    lat, _, _ = enu_to_geodetic(0.0, 1000.0, 0.0, LAT0, LON0, ALT0)
    phi = np.radians(0.5 * (LAT0 + float(lat)))
    one_deg = (
        111132.954 - 559.822 * np.cos(2 * phi) + 1.175 * np.cos(4 * phi) - 0.0023 * np.cos(6 * phi)
    )
    assert (float(lat) - LAT0) * one_deg == pytest.approx(1000.0, abs=0.02)


def test_east_offset_matches_parallel_radius():
    lat, lon, _ = enu_to_geodetic(1000.0, 0.0, 0.0, LAT0, LON0, ALT0)
    phi = np.radians(LAT0)
    n_radius = WGS84_A / np.sqrt(1 - WGS84_E2 * np.sin(phi) ** 2)
    parallel = (n_radius + ALT0) * np.cos(phi)
    assert np.radians(float(lon) - LON0) * parallel == pytest.approx(1000.0, abs=1e-3)
    # Going east along the tangent plane leaves the parallel towards the equator (~6 cm).
    assert 0 < (LAT0 - float(lat)) * 111_000 < 0.2


# ----------------------------------------------------------------------------- KML


@pytest.mark.parametrize(
    ("fname", "count"),
    [("center_rtk.kml", 1187), ("inside_rtk.kml", 7749), ("outside_rtk.kml", 2457)],
)
def test_read_shipped_kml(fname, count):
    segs = read_kml_linestrings(KML_DIR / fname)
    assert len(segs) == 1
    seg = segs[0]
    assert len(seg) == count
    assert seg.name.startswith("json-pseudo-spp")
    assert np.all(np.abs(seg.lat_deg - 39.53) < 0.02)
    assert np.all(np.abs(seg.lon_deg + 122.34) < 0.02)
    assert np.all(seg.alt_m == np.round(seg.alt_m))  # integer-quantised altitudes
    assert seg.alt_m.min() >= 75 and seg.alt_m.max() <= 105


def test_centre_trace_first_point_and_length():
    lon, lat, alt = read_kml_arrays(KML_DIR / "center_rtk.kml")[0]
    assert (lon[0], lat[0], alt[0]) == (-122.338478216, 39.5356225032, 88.0)
    x, y, _ = geodetic_to_enu(lat, lon, alt, LAT0, LON0, ALT0)
    assert np.sum(np.hypot(np.diff(x), np.diff(y))) == pytest.approx(2474.3, abs=0.5)
    assert np.hypot(x[-1] - x[0], y[-1] - y[0]) == pytest.approx(76.6, abs=0.5)


def test_several_linestrings_are_separate_segments(tmp_path):
    p = tmp_path / "two.kml"
    p.write_text(
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        "<Placemark><name>a</name><LineString><coordinates>1,2,3 4,5,6</coordinates>"
        "</LineString></Placemark>"
        "<Placemark><name>b</name><MultiGeometry><LineString><coordinates>\n 7,8 9,10,11\n"
        "</coordinates></LineString></MultiGeometry></Placemark></Document></kml>"
    )
    segs = read_kml_linestrings(p)
    assert [s.name for s in segs] == ["a", "b"]
    np.testing.assert_array_equal(segs[0].lon_deg, [1, 4])
    np.testing.assert_array_equal(segs[1].alt_m, [0, 11])


@pytest.mark.parametrize(
    "content",
    [
        b"this is not xml at all",
        b"",
        b"<kml><Placemark><name>x</name></Placemark></kml>",
        b"<kml><LineString><coordinates>  </coordinates></LineString></kml>",
        b"<kml><LineString><coordinates>1,2,3 abc,4</coordinates></LineString></kml>",
        b"<kml><LineString><coordinates>1,2,3,4</coordinates></LineString></kml>",
        b"<kml><LineString><coordinates>500,2,3</coordinates></LineString></kml>",
    ],
)
def test_bad_kml_raises_track_error_naming_the_file(tmp_path, content):
    p = tmp_path / "garbage.kml"
    p.write_bytes(content)
    with pytest.raises(TrackError) as exc:
        read_kml_linestrings(p)
    assert "garbage.kml" in str(exc.value)
    assert exc.value.source == str(p)


def test_missing_kml_raises_track_error(tmp_path):
    with pytest.raises(TrackError, match=r"nope\.kml"):
        read_kml_linestrings(tmp_path / "nope.kml")
