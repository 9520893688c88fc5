"""Importing a single KML centre line as a track."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.errors import TrackError
from lapkit.track import DATA_DIR, import_track
from lapkit.track.kml import read_kml_linestrings

CENTRE = DATA_DIR / "thunderhill_west" / "center_rtk.kml"


def test_centre_trace_imports_with_constant_width():
    track = import_track(CENTRE, name="th_centre", width_m=9.0)
    seg = max(read_kml_linestrings(CENTRE), key=len)
    # independent length: haversine sum over the raw points plus the closing chord
    lat, lon = np.radians(seg.lat_deg), np.radians(seg.lon_deg)
    lat = np.append(lat, lat[0])
    lon = np.append(lon, lon[0])
    a = np.sin(np.diff(lat) / 2) ** 2 + np.cos(lat[:-1]) * np.cos(lat[1:]) * np.sin(
        np.diff(lon) / 2) ** 2
    raw_length = float(np.sum(2 * 6_371_000.0 * np.arcsin(np.sqrt(a))))
    assert track.closed
    assert track.length_m == pytest.approx(raw_length, rel=0.01)
    np.testing.assert_allclose(track.width_left_m + track.width_right_m, 9.0, atol=1e-6)
    assert track.metadata["origin_lat_deg"] == pytest.approx(seg.lat_deg[0])


def test_bad_width_is_an_error():
    with pytest.raises(TrackError, match="width must be > 0"):
        import_track(CENTRE, width_m=0.0)
