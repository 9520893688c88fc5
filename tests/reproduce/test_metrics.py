"""The experiments' channel measures, the zone finder and the findings' sign and ratio, on
hand-made inputs with hand-computed answers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapkit.errors import InputError
from lapkit.reproduce import metrics as mx
from lapkit.reproduce.metrics import Finding
from lapkit.reproduce.specs import ExperimentId
from lapkit.reproduce.zones import braking_zones, closest_zone


def test_peak_deceleration_is_the_held_deceleration_not_a_one_sample_spike():
    t = np.arange(0.0, 3.0, 0.01)
    ax = np.where((t >= 1.0) & (t < 2.0), -7.848, 0.0)  # 0.8 g for a second
    ax[50] = -30.0  # a single-sample spike, averaged away over 0.1 s (10 samples)
    frame = pd.DataFrame({"t_s": t, "ax_mps2": ax})
    assert mx.peak_deceleration_g(frame) == pytest.approx(0.8, abs=1e-9)


def test_brake_ratio_only_where_both_axles_brake():
    frame = pd.DataFrame({"brake_torque_front_nm": [-3000.0, -2000.0, -500.0, 0.0],
                          "brake_torque_rear_nm": [-1500.0, -50.0, -250.0, 0.0]})
    got = mx.brake_ratio(frame)
    assert got[0] == 2.0 and got[2] == 2.0
    assert np.isnan(got[1]) and np.isnan(got[3])


def test_bound_excess_left_and_right():
    # 6 m to the left edge and 5 m to the right, margin 1.16 m: bounds at +4.84 / −3.84 m
    frame = pd.DataFrame({"e_m": [5.0, 0.0, -4.0], "width_left_m": [6.0] * 3,
                          "width_right_m": [5.0] * 3})
    np.testing.assert_allclose(mx.bound_excess_m(frame, 1.16), [0.16, -3.84, 0.16])


@given(paper=st.floats(-10, 10).filter(lambda v: abs(v) > 1e-6),
       lapkit=st.floats(-10, 10).filter(lambda v: abs(v) > 1e-6))
@settings(max_examples=50, deadline=None)
def test_same_sign_and_ratio(paper, lapkit):
    f = Finding("E0", "q", paper, lapkit, comparison=True)
    assert f.same_sign == ((paper > 0) == (lapkit > 0))
    assert f.ratio == pytest.approx(lapkit / paper)
    assert Finding("E0", "q", paper, lapkit).same_sign is None  # not a comparison
    assert Finding("E0", "q", 1.0, lapkit, comparison=True, sign_only=True).ratio is None


def test_experiment_names():
    assert ExperimentId.parse("all") == list(ExperimentId)
    assert ExperimentId.parse("e3, E1,E3") == [ExperimentId.E1, ExperimentId.E3]
    with pytest.raises(InputError, match="E9"):
        ExperimentId.parse("E1,E9")


class _Ref:
    """A reference lap of two braking zones: V(s) piecewise linear in V² (constant a_x)."""

    def __init__(self):
        s = np.arange(0.0, 2000.0, 1.0)
        v2 = np.interp(s, [0, 300, 400, 700, 1000, 1200, 1300, 1700, 2000],
                       np.square([30, 40, 25, 25, 45, 12, 12, 30, 30]))
        v = np.sqrt(v2)
        ax = 0.5 * np.gradient(v2, s)  # a_x = d(V²/2)/ds
        self.s_m = s
        self.length_m = 2000.0
        self.table = pd.DataFrame({"s_m": s, "speed_mps": v, "ax_mps2": ax})


class _Track:
    name = "test"
    length_m = 2000.0

    def at(self, s, field):
        s = np.asarray(s, float)
        return np.full(s.shape, 0.02) if field == "curvature_1pm" else np.zeros(s.shape)


def test_braking_zones_of_a_hand_made_lap():
    zones = braking_zones(_Ref(), _Track())
    assert [(z.entry_m, z.apex_m) for z in zones] == [(300.0, 400.0), (1000.0, 1200.0)]
    first, second = zones
    assert first.entry_speed_mps == pytest.approx(40.0)
    assert first.apex_speed_mps == pytest.approx(25.0)
    # (40² − 25²) / (2 · 100 m) = 4.875 m/s²
    assert first.peak_decel_g == pytest.approx(4.875 / 9.81, rel=0.02)
    # (45² − 12²) / (2 · 200 m) = 4.7025 m/s²
    assert second.peak_decel_g == pytest.approx(4.7025 / 9.81, rel=0.02)
    assert first.turn_radius_m == pytest.approx(50.0)
    # the paper's turn 3 (40 → 25) is the first; its turn 7 (36 → 13) the second
    assert closest_zone(zones, (40.0, 25.0)) is first
    assert closest_zone(zones, (36.0, 13.0)) is second


def test_brake_ratio_onset_skips_light_pre_braking():
    t = np.arange(0.0, 2.0, 0.01)
    front = np.where(t < 0.5, -200.0, -3000.0)  # light braking, then the zone's
    rear = np.where(t < 0.5, -200.0, -2000.0)  # ratio 1.0, then 1.5
    frame = pd.DataFrame({"t_s": t, "brake_torque_front_nm": front,
                          "brake_torque_rear_nm": rear})
    assert mx.brake_ratio_onset(frame) == pytest.approx(1.5)
    assert mx.brake_ratio_high(frame) == pytest.approx(1.5)


def test_trail_braking_is_combined_g_only_while_braking_in_a_turn():
    g = 9.81
    frame = pd.DataFrame({"ax_mps2": [-0.9 * g, -0.6 * g, -0.1 * g, 0.2 * g],
                          "ay_mps2": [0.1 * g, 0.8 * g, 0.99 * g, 0.9 * g]})
    # only the second sample is braking (< −0.2 g) while cornering (> 0.3 g): 1.0 g
    assert mx.trail_braking_g(frame) == pytest.approx(1.0)


def test_agreement_distance_is_where_the_spread_last_exceeds_the_tolerance():
    s = np.array([0.0, 100.0, 200.0, 300.0, 400.0])
    traces = np.array([[0.70, 0.90, 1.00, 1.01, 1.00],
                       [1.00, 1.05, 0.96, 1.00, 1.01],
                       [0.85, 1.00, 1.00, 1.02, 1.00]])
    # spreads 0.30, 0.15, 0.04, 0.02, 0.01: beyond 0.03 last at s = 200 m
    assert mx.agreement_distance_m(s, traces, 0.03) == 300.0
    assert math.isnan(mx.agreement_distance_m(s, traces, 0.005))
