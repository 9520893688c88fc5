"""Projection (x, y) -> (s, e, dphi): round trips, start/finish wrap, sequential continuity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapkit.errors import TrackError
from lapkit.track import Track, load_track


def wrap_ds(a, b, L):
    return (a - b + 0.5 * L) % L - 0.5 * L


@pytest.fixture(scope="module")
def ellipse() -> Track:
    # semi-axes 150 x 70 m: min radius 70^2/150 = 32.7 m > widths; start at the right end
    u = np.linspace(0, 2 * math.pi, 500, endpoint=False)
    return Track.from_centreline(
        "ellipse", 150 * np.cos(u), 70 * np.sin(u), 6.0 + np.cos(u), 5.0, z=np.sin(u)
    )


@pytest.fixture(scope="module")
def spa() -> Track:
    return load_track("spa")


def _roundtrip(t: Track, s, frac):
    w = np.where(frac >= 0, t.interp("width_left_m", s), t.interp("width_right_m", s))
    e = frac * w
    x, y = t.to_xy(s, e)
    s2, e2, _ = t.project(x, y)
    assert np.all((s2 >= 0) & (s2 < t.length_m))
    assert np.max(np.abs(wrap_ds(s2, s, t.length_m))) < 1e-3
    assert np.max(np.abs(e2 - e)) < 1e-3


@settings(max_examples=40, deadline=None)
@given(
    s=st.one_of(
        st.floats(0.0, 1.0),  # just after the line
        st.floats(-1.0, -1e-9),  # just before the line (s ~ L)
        st.floats(0.0, 1.0),
    ),
    frac=st.floats(-0.999, 0.999),
    where=st.floats(0.0, 1.0),
)
def test_roundtrip_ellipse_hypothesis(ellipse, s, frac, where):
    L = ellipse.length_m
    svals = np.array([s % L, (s + where * L) % L])
    _roundtrip(ellipse, svals, np.array([frac, -frac]))


@settings(max_examples=20, deadline=None)
@given(
    s0=st.floats(-2.0, 2.0),
    frac=st.floats(-0.95, 0.95),
    where=st.floats(0.0, 1.0),
)
def test_roundtrip_shipped_track(spa, s0, frac, where):
    L = spa.length_m
    svals = np.array([s0 % L, where * L % L])
    _roundtrip(spa, svals, np.array([frac, frac]))


def test_start_finish_wrap(ellipse):
    L = ellipse.length_m
    s = np.array([L - 0.3, L - 1e-4, 0.0, 0.2])
    x, y = ellipse.to_xy(s, np.array([1.0, -2.0, 0.5, 3.0]))
    s2, e2, _ = ellipse.project(x, y)
    assert s2[0] == pytest.approx(L - 0.3, abs=1e-6)  # before the line: s ~ L, not 0
    assert s2[1] > L - 1e-2
    assert s2[3] == pytest.approx(0.2, abs=1e-6)
    assert np.allclose(e2, [1.0, -2.0, 0.5, 3.0], atol=1e-6)


def test_lateral_offset_sign_independent():
    # counter-clockwise circle around the origin: left = towards the centre
    R = 50.0
    u = np.linspace(0, 2 * math.pi, 300, endpoint=False)
    t = Track.from_centreline("c", R * np.cos(u), R * np.sin(u), 5.0, 5.0)
    s, e, _ = t.project([0.0, 0.0, 0.0], [-47.0, -53.0, -50.0])  # below the centre
    assert np.allclose(e, [3.0, -3.0, 0.0], atol=1e-3)
    # the point (0, -R) is a quarter lap before the start (R, 0): s = 3/4 of the lap
    assert s[2] == pytest.approx(0.75 * t.length_m, abs=1e-2)


def test_dphi_is_heading_minus_reference(ellipse):
    rng = np.random.default_rng(5)
    s = rng.uniform(0, ellipse.length_m, 200)
    a = rng.uniform(-3.1, 3.1, 200)
    x, y = ellipse.to_xy(s, rng.uniform(-4, 4, 200))
    # reference heading of the ellipse x = 150 cos u, y = 70 sin u, computed analytically
    _, _, none = ellipse.project(x, y)
    assert none is None
    psi_ref = ellipse.interp("heading_rad", s)
    heading = psi_ref + a + 2 * math.pi * rng.integers(-3, 3, 200)  # any winding
    _, _, dphi = ellipse.project(x, y, heading)
    assert np.allclose(dphi, a, atol=1e-6)
    assert np.all((dphi > -math.pi) & (dphi <= math.pi))


def test_heading_matches_geometry(ellipse):
    # independent: the tangent of the parametric ellipse at angle u is (-150 sin u, 70 cos u)
    s = ellipse.s_m
    u = np.arctan2(ellipse.y_m / 70.0, ellipse.x_m / 150.0)
    ref = np.arctan2(70 * np.cos(u), -150 * np.sin(u))
    err = (ellipse.heading_rad - ref + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(err)) < 2e-3
    kappa = 150 * 70 / (150**2 * np.sin(u) ** 2 + 70**2 * np.cos(u) ** 2) ** 1.5
    assert np.allclose(ellipse.curvature_1pm, kappa, rtol=0.01, atol=1e-5)
    assert len(s) == len(u)


def hairpin_track() -> Track:
    """A long, thin stadium: two parallel straights 10 m apart joined by R = 5 m hairpins."""
    R, Ls = 5.0, 200.0
    pts = []
    for xs in np.arange(0, Ls, 0.5):  # bottom straight, eastwards
        pts.append((xs, -R))
    for a in np.linspace(-math.pi / 2, math.pi / 2, 60, endpoint=False):
        pts.append((Ls + R * math.cos(a), R * math.sin(a)))
    for xs in np.arange(Ls, 0, -0.5):  # top straight, westwards
        pts.append((xs, R))
    for a in np.linspace(math.pi / 2, 3 * math.pi / 2, 60, endpoint=False):
        pts.append((R * math.cos(a), R * math.sin(a)))
    p = np.array(pts)
    return Track.from_centreline("hairpin", p[:, 0], p[:, 1], 4.0, 4.0, smooth_m=0.5)


def test_sequential_keeps_s_continuous_on_parallel_straights():
    t = hairpin_track()
    L = t.length_m
    # drive two laps on the bottom straight with an excursion to e = +6.5 m (left, i.e. towards
    # the top straight: 3.5 m from it) in the middle of each straight
    s_true = np.linspace(20.0, 20.0 + 2 * L, 8000)
    sw = s_true % L
    on_bottom = (sw > 40) & (sw < 160)
    bump = np.clip(np.sin(np.pi * (sw - 40) / 120), 0.0, 1.0) ** 0.3
    e_true = np.where(on_bottom, 6.5 * bump, 0.0)
    x, y = t.to_xy(s_true, e_true)
    s_plain, _, _ = t.project(x, y)
    jumps_plain = np.abs(wrap_ds(s_plain[1:], s_plain[:-1], L))
    assert jumps_plain.max() > 50  # the nearest point alone jumps to the other straight
    s_seq, e_seq, _ = t.project(x, y, sequential=True)
    assert np.max(np.abs(wrap_ds(s_seq[1:], s_seq[:-1], L))) < 1.0
    assert np.max(np.abs(wrap_ds(s_seq, sw, L))) < 1e-3
    assert np.max(np.abs(e_seq - e_true)) < 1e-3
    # lap crossings: s wraps from ~L to ~0 twice
    assert np.sum(np.diff(s_seq) < -0.5 * L) == 2


def test_project_shapes_and_nan(ellipse):
    s, e, _ = ellipse.project(ellipse.x_m[0], ellipse.y_m[0])  # the start point
    assert np.shape(s) == () and np.shape(e) == ()
    assert min(float(s), ellipse.length_m - float(s)) < 1e-6 and abs(float(e)) < 1e-6
    s, _e, _ = ellipse.project(np.zeros((3, 4)) + 150.0, np.zeros((3, 4)))
    assert s.shape == (3, 4)
    with pytest.raises(TrackError, match=r"ellipse"):
        ellipse.project([np.nan], [0.0])


def test_open_track_projection():
    x = np.linspace(0, 100, 51)
    t = Track.from_centreline("line", x, 0 * x, 3, 3, closed=False)
    s, e, _ = t.project([-5.0, 50.0, 120.0], [1.0, -2.0, 0.5])
    assert np.allclose(s, [0.0, 50.0, 100.0], atol=1e-6)
    assert e[1] == pytest.approx(-2.0)
