"""Track construction: curvature, length, grade, bank, widths, interpolation (analytic shapes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapkit.errors import TrackError
from lapkit.track import Track


def noisy_circle(R: float, seed: int, noise: float = 0.01, ccw: bool = True):
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.uniform(0.5, 2.0, int(4 * math.pi * R)))  # uneven 0.5-2 m steps
    u = u[u < 2 * math.pi * R] / R
    if not ccw:
        u = -u
    x = R * np.cos(u) + rng.normal(0.0, noise, u.size)
    y = R * np.sin(u) + rng.normal(0.0, noise, u.size)
    # duplicated rows, as in real files
    dup = rng.choice(u.size, 20, replace=False)
    order = np.sort(np.concatenate([np.arange(u.size), dup]))
    return x[order], y[order]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_circle_curvature_and_length(seed):
    R = 50.0
    x, y = noisy_circle(R, seed)
    t = Track.from_centreline("circle", x, y, 5.0, 4.0, smooth_m=10.0)
    assert abs(t.length_m / (2 * math.pi * R) - 1) < 1e-3
    assert np.max(np.abs(t.curvature_1pm * R - 1.0)) < 5e-3  # every grid point within 0.5 %
    assert t.curvature_1pm.min() > 0  # counter-clockwise = left turn
    # uniform grid, s[0] = 0, periodic (s = length excluded)
    assert t.s_m[0] == 0.0
    assert np.allclose(np.diff(t.s_m), t.ds_m)
    assert t.s_m[-1] < t.length_m
    assert abs(t.ds_m - 1.0) < 0.01
    # heading unwrapped, gaining 2 pi over the lap
    assert np.all(np.diff(t.heading_rad) > 0)
    assert abs(t.interp("heading_rad", t.length_m) - t.heading_rad[0] - 2 * math.pi) < 1e-6
    assert np.allclose(t.width_left_m, 5.0) and np.allclose(t.width_right_m, 4.0)


def test_clean_circle_default_smoothing_exact():
    R = 30.0
    u = np.linspace(0, 2 * math.pi, 60, endpoint=False)  # 3.1 m spacing, no noise
    t = Track.from_centreline("c", R * np.cos(u), R * np.sin(u), 3.0, 3.0)
    assert np.max(np.abs(t.curvature_1pm * R - 1.0)) < 5e-3
    assert abs(t.length_m / (2 * math.pi * R) - 1) < 1e-4


def test_clockwise_circle_negative_curvature():
    R = 40.0
    x, y = noisy_circle(R, 3, ccw=False)
    t = Track.from_centreline("cw", x, y, 5.0, 5.0, smooth_m=10.0)
    assert np.all(t.curvature_1pm < 0)
    assert abs(np.mean(t.curvature_1pm) * R + 1.0) < 5e-3
    assert np.all(np.diff(t.heading_rad) < 0)


@pytest.mark.parametrize("alpha", [0.05, -0.08])
def test_straight_ramp_grade(alpha):
    # points along the road at pitch alpha (road distance u): dz/dl = sin(alpha)
    u = np.arange(0.0, 600.0, 2.0)
    x = u * math.cos(alpha) * math.cos(0.3)
    y = u * math.cos(alpha) * math.sin(0.3)
    z = 10.0 + u * math.sin(alpha)
    t = Track.from_centreline("ramp", x, y, 4.0, 4.0, z=z, closed=False)
    assert t.length_m == pytest.approx(600.0 * math.cos(alpha) - 2 * math.cos(alpha), rel=1e-6)
    # uphill (alpha > 0) must give theta < 0: theta = -arcsin(dz/dl)
    assert np.allclose(t.grade_rad, -math.asin(math.sin(alpha)), atol=1e-6)
    assert np.allclose(t.dgrade_1pm, 0.0, atol=1e-6)
    assert np.allclose(t.curvature_1pm, 0.0, atol=1e-9)
    assert np.allclose(t.heading_rad, 0.3)


def test_sinusoidal_hill_crest_has_positive_dgrade():
    R, A, k = 200.0, 3.0, 4
    u = np.linspace(0, 2 * math.pi, 800, endpoint=False)
    z = A * np.cos(k * u)  # crests at u = 0, pi/2, ...
    t = Track.from_centreline("hill", R * np.cos(u), R * np.sin(u), 5.0, 5.0, z=z, smooth_z_m=5.0)
    crest = t.s_m[np.argmax(t.z_m)]
    kk = k / R  # spatial wavenumber along s
    expect = A * kk**2  # -z'' at the crest
    assert t.interp("dgrade_1pm", crest) == pytest.approx(expect, rel=0.02)
    assert t.interp("grade_rad", crest) == pytest.approx(0.0, abs=1e-3)
    # quarter wavelength after the crest the road descends (theta > 0), max slope A*kk
    s_down = crest + 0.25 * 2 * math.pi / kk
    assert t.interp("grade_rad", s_down) == pytest.approx(math.atan(A * kk), rel=0.02)
    assert float(np.ptp(t.z_m)) == pytest.approx(2 * A, rel=0.01)


def circle_bounds(R, half_width, dz, n_left, n_right, phase=0.0):
    """Counter-clockwise circle; left = inside. Widths vary with u; right edge lower by dz."""
    ul = np.linspace(0, 2 * math.pi, n_left, endpoint=False) + phase
    ur = np.linspace(0, 2 * math.pi, n_right, endpoint=False)

    def w(u):
        return half_width + 1.0 * np.sin(2 * u)

    left = np.column_stack(
        [(R - w(ul)) * np.cos(ul), (R - w(ul)) * np.sin(ul), 5.0 + 0.5 * dz + 0 * ul]
    )
    right = np.column_stack(
        [(R + w(ur)) * np.cos(ur), (R + w(ur)) * np.sin(ur), 5.0 - 0.5 * dz + 0 * ur]
    )
    return left, right, w


@pytest.mark.parametrize("aligned", [True, False])
def test_banked_boundaries(aligned):
    R, hw, dz = 120.0, 6.0, 0.8
    if aligned:
        left, right, w = circle_bounds(R, hw, dz, 400, 400)
    else:
        left, right, w = circle_bounds(R, hw, dz, 350, 520, phase=0.004)
    t = Track.from_bounds("banked", left, right)
    u = np.arctan2(t.y_m, t.x_m)
    W = 2 * w(u)  # total horizontal width at the centreline point
    assert np.allclose(t.width_left_m, w(u), atol=0.03)
    assert np.allclose(t.width_right_m, w(u), atol=0.03)
    psi = np.arcsin(dz / np.hypot(W, dz))
    assert np.all(t.bank_rad > 0)  # right edge lower
    assert np.allclose(t.bank_rad, psi, rtol=0.02)
    assert np.allclose(t.z_m, 5.0)
    assert abs(t.length_m / (2 * math.pi * R) - 1) < 1e-3


def test_bank_sign_follows_edges_on_a_left_corner():
    # a left corner banked into the turn: inside (left) edge lower -> psi < 0
    left, right, _ = circle_bounds(100.0, 6.0, -1.0, 300, 300)
    t = Track.from_bounds("oval", left, right)
    assert np.all(t.bank_rad < 0) and np.all(t.curvature_1pm > 0)


def test_interp_periodic_and_vectorised():
    R = 50.0
    u = np.linspace(0, 2 * math.pi, 200, endpoint=False)
    z = np.sin(u)
    t = Track.from_centreline("c", R * np.cos(u), R * np.sin(u), 4.0, 4.0, z=z, smooth_z_m=0.0)
    s = np.array([[0.3, 17.0], [t.length_m - 0.2, 55.5]])
    for f in ("z_m", "curvature_1pm", "width_left_m", "x_m"):
        v = t.interp(f, s)
        assert v.shape == s.shape
        assert np.allclose(t.interp(f, s + t.length_m), v)
        assert np.allclose(t.interp(f, s - 3 * t.length_m), v)
    # at grid points interp returns the arrays
    assert np.allclose(t.interp("z_m", t.s_m), t.z_m)
    _zz, kk = t.at(t.s_m, "z_m", "curvature_1pm")
    assert np.allclose(kk, t.curvature_1pm)
    # continuity across the start/finish line
    eps = 1e-6
    for f in ("x_m", "y_m", "z_m", "curvature_1pm", "grade_rad"):
        assert abs(t.interp(f, -eps) - t.interp(f, eps)) < 1e-4
    # arrays are read-only
    with pytest.raises(ValueError):
        t.x_m[0] = 1.0


def test_casadi_interpolant_matches_and_wraps():
    import casadi as ca

    a, b = 150.0, 80.0
    u = np.linspace(0, 2 * math.pi, 600, endpoint=False)
    z = 4.0 * np.sin(u)
    t = Track.from_centreline("ell", a * np.cos(u), b * np.sin(u), 5.0, 5.0, z=z)
    L = t.length_m
    sv = np.array([0.0, 3.3, 200.7, L - 0.5, L + 10.0, -0.5, -L + 3.3])
    for f in ("curvature_1pm", "grade_rad", "width_left_m", "heading_rad", "z_m"):
        fn = t.casadi_interpolant(f)
        got = np.array([float(fn(v)) for v in sv])
        ref = t.interp(f, sv)
        scale = max(float(np.max(np.abs(getattr(t, f)))), 1e-9)
        assert np.allclose(got, ref, atol=2e-3 * scale), f
    # differentiable in s and smooth across the line
    s = ca.MX.sym("s")
    k = t.casadi_interpolant("curvature_1pm")
    dk = ca.Function("dk", [s], [ca.jacobian(k(s), s)])
    assert abs(float(dk(1e-4)) - float(dk(L - 1e-4))) < 1e-3


def test_summary_keys_and_values():
    R = 60.0
    u = np.linspace(0, 2 * math.pi, 300, endpoint=False)
    t = Track.from_centreline(
        "c", R * np.cos(u), R * np.sin(u), 4.0, 6.0, z=2 + np.cos(u), metadata={"source": "test"}
    )
    sm = t.summary()
    for key in [
        "name",
        "length_m",
        "closed",
        "ds_m",
        "min_radius_m",
        "max_curvature_1pm",
        "elevation_min_m",
        "elevation_max_m",
        "elevation_range_m",
        "max_grade_rad",
        "max_abs_bank_rad",
        "width_min_m",
        "width_max_m",
        "mean_width_m",
        "n_points",
        "source",
    ]:
        assert key in sm
    assert sm["min_radius_m"] == pytest.approx(R, rel=5e-3)
    assert sm["width_min_m"] == pytest.approx(10.0) and sm["mean_width_m"] == pytest.approx(10.0)
    assert sm["n_points"] == len(t.s_m) and sm["source"] == "test"
    df = t.to_dataframe()
    assert list(df.columns)[:3] == ["s_m", "x_m", "y_m"] and len(df) == sm["n_points"]


@settings(max_examples=15, deadline=None)
@given(
    R=st.floats(20.0, 300.0),
    n=st.integers(40, 400),
    ds=st.sampled_from([0.5, 1.0, 2.0]),
)
def test_circle_any_sampling(R, n, ds):
    u = np.linspace(0, 2 * math.pi, n, endpoint=False) + 0.1
    t = Track.from_centreline("c", R * np.cos(u), R * np.sin(u), 3.0, 3.0, ds=ds)
    assert abs(t.length_m / (2 * math.pi * R) - 1) < 1e-3
    assert abs(np.mean(t.curvature_1pm) * R - 1) < 5e-3
    assert abs(t.ds_m - ds) < 0.01 * ds  # n = round(L / ds) points, L / n apart


def test_bad_inputs():
    with pytest.raises(TrackError, match=r"mytrack.*at least 4"):
        Track.from_centreline("mytrack", [0, 1, 2], [0, 1, 0], 1, 1)
    with pytest.raises(TrackError, match=r"mytrack.*NaN"):
        Track.from_centreline("mytrack", [0, 1, np.nan, 3, 4], [0, 1, 0, 1, 0], 1, 1)
    with pytest.raises(TrackError, match=r"distinct"):
        Track.from_centreline("mytrack", [0, 0, 0, 0, 0], [1, 1, 1, 1, 1], 1, 1)
    with pytest.raises(TrackError, match=r"widths"):
        Track.from_centreline("mytrack", [0, 10, 10, 0], [0, 0, 10, 10], -1, 1)
