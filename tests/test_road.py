"""The road sampler against the track's own splines, Reference.at and default_parameters."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapkit.model import IP, NP, PARAM_NAMES, default_parameters
from lapkit.reference.result import Reference
from lapkit.road import RoadSampler
from lapkit.track import Track, load_track
from lapkit.vehicle import load_preset

STEP_M = 0.25


@pytest.fixture(scope="module")
def track():
    return load_track("thunderhill_west")


@pytest.fixture(scope="module")
def reference(track):
    """A reference-like lap on a non-uniform grid (columns of known closed form)."""
    L = track.length_m
    rng = np.random.default_rng(1)
    s = np.sort(np.concatenate([[0.0], rng.uniform(0.0, L, 700)]))
    table = pd.DataFrame({"s_m": s, "t_s": s / 30.0,
                          "ay_mps2": 9.0 * np.sin(2 * np.pi * 7 * s / L),
                          "speed_mps": 30.0 + 5.0 * np.cos(2 * np.pi * 3 * s / L)})
    return Reference(table, {"length_m": L, "lap_time_s": L / 30.0})


@pytest.fixture(scope="module")
def sampler(track, reference):
    return RoadSampler(track, reference, step_m=STEP_M)


def _interp_bound(track, name):
    """Linear interpolation of a cubic spline on a grid of h: error <= h² max|f''| / 8."""
    spline = track._spline(name)
    f2 = spline.derivative(2)(np.linspace(0.0, track.length_m, 200_001))
    h = track.length_m / np.ceil(track.length_m / STEP_M)
    return h * h * float(np.max(np.abs(f2))) / 8.0


@pytest.mark.parametrize("name", RoadSampler.FIELDS)
def test_track_fields_match_the_splines_within_the_interpolation_bound(track, sampler, name):
    s = np.random.default_rng(2).uniform(-50.0, 2 * track.length_m, 5000)
    got = sampler.road(s)[name]
    want = track.at(s, name)
    bound = _interp_bound(track, name)
    err = np.max(np.abs(got - want))
    assert err <= 1.01 * bound + 1e-12, (err, bound)
    if name == "curvature_1pm":  # 0.25 m is dense enough: ≤ 0.1 % of the largest curvature
        assert bound < 1e-3 * np.max(np.abs(track.curvature_1pm))


def test_reference_columns_equal_reference_at(sampler, reference, track):
    s = np.random.default_rng(3).uniform(-100.0, 3 * track.length_m, 3000)
    cols = ("ay_mps2", "speed_mps", "t_s")
    np.testing.assert_allclose(sampler.reference(s, *cols), reference.at(s, *cols),
                               rtol=0, atol=1e-9)
    # t_s continues across laps; the closed form of the fixture: s / 30
    s_lap = np.array([0.5 * track.length_m, 1.5 * track.length_m])
    np.testing.assert_allclose(sampler.reference(s_lap, "t_s")[:, 0], s_lap / 30.0,
                               rtol=1e-12)
    np.testing.assert_allclose(sampler.road(s)["ay_ff_mps2"], reference.at(s, "ay_mps2")[:, 0],
                               atol=1e-9)
    with pytest.raises(KeyError):
        sampler.reference(s, "no_such_column")


def test_model_parameters_by_name_equal_default_parameters(track, reference, sampler):
    vehicle = load_preset("lc500")
    s = np.array([10.0, 900.0, 1500.3, track.length_m + 10.0])
    p = sampler.model_parameters(s, mu_front=0.91, mu_rear=0.97, tau_bb_on=0.0,
                                 load_transfer_on=1.0)
    assert p.shape == (len(s), NP) and np.all(np.isfinite(p))
    for i, si in enumerate(s):
        road = {n: float(track.at([si], n)[0]) for n in ("curvature_1pm", "grade_rad",
                                                          "bank_rad", "dgrade_1pm")}
        want = default_parameters(vehicle, mu_front=0.91, mu_rear=0.97, tau_bb_on=0.0,
                                  ay_ff_mps2=float(reference.at([si], "ay_mps2")[0, 0]), **road)
        np.testing.assert_allclose(p[i], want, atol=1e-5)
    assert p[0, IP["mu_front"]] == 0.91 and p[0, IP["tau_bb_on"]] == 0.0
    assert len(PARAM_NAMES) == NP


def test_without_a_reference_the_feed_forward_is_zero(track):
    road = RoadSampler(track).road([1.0, 2.0])
    np.testing.assert_array_equal(road["ay_ff_mps2"], 0.0)
    with pytest.raises(ValueError):
        RoadSampler(track).reference([1.0], "speed_mps")


def test_an_open_track_clips_s():
    x = np.linspace(0.0, 400.0, 81)
    y = 20.0 * np.sin(x / 60.0)
    open_track = Track.from_centreline("open", x, y, 5.0, 6.0, closed=False)
    road = RoadSampler(open_track)
    L = open_track.length_m
    before, after = road.road([-30.0, L + 30.0])["curvature_1pm"]
    assert before == pytest.approx(float(open_track.at([0.0], "curvature_1pm")[0]), abs=1e-9)
    assert after == pytest.approx(float(open_track.at([L], "curvature_1pm")[0]), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(s=st.floats(min_value=-3000.0, max_value=6000.0, allow_nan=False),
       laps=st.integers(min_value=-2, max_value=3))
def test_periodic_in_s(sampler, track, s, laps):
    L = track.length_m
    a, b = sampler.road(s), sampler.road(s + laps * L)
    for name in (*RoadSampler.FIELDS, "ay_ff_mps2"):
        assert a[name][0] == pytest.approx(b[name][0], abs=1e-9), name
    np.testing.assert_allclose(sampler.reference(s, "speed_mps"),
                               sampler.reference(s + laps * L, "speed_mps"), atol=1e-9)
