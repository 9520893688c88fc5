"""Load transfer dynamics and the chassis-layer brake split against closed forms."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from lapkit.model import IX, NumericModel, brakes, default_parameters, state_vector

G = 9.81


def test_load_transfer_first_order_with_time_constant_one_over_k(lc500_no_resistance):
    """Constant braking: dFz(t) = h/L F_xnet (1 - exp(-k t)), integrated by scipy."""
    v = lc500_no_resistance
    model = NumericModel(v)
    speed, tau_front = 25.0, -1000.0  # well inside the circle: F_xf = tau/r_w
    x0 = state_vector(speed_mps=speed, rear_wheel_speed_radps=speed / v.tyres.radius_m,
                      brake_torque_front_nm=tau_front)
    p = default_parameters(v)

    def rhs(_t, y):
        x = x0.copy()
        x[IX["dfz_n"]] = y[0]
        return [model.time_derivative(x, np.zeros(4), p)[0, IX["dfz_n"]]]

    k = v.load_transfer.k_1ps
    t_eval = np.array([1.0 / k, 2.0 / k, 6.0 / k])
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), [0.0], t_eval=t_eval, rtol=1e-10, atol=1e-8)
    fx_net = tau_front / v.tyres.radius_m  # front force only, wheels straight
    steady = v.chassis.cg_height_m / v.chassis.wheelbase_m * fx_net
    expected = steady * (1.0 - np.exp(-k * t_eval))
    np.testing.assert_allclose(sol.y[0], expected, rtol=1e-4)
    assert sol.y[0][0] / steady == pytest.approx(1 - np.exp(-1), rel=1e-4)  # 63.2 % at 1/k
    assert steady < 0  # braking moves load to the front


def test_load_transfer_switch_off_keeps_static_loads(lc500_no_resistance):
    v = lc500_no_resistance
    model = NumericModel(v)
    x = state_vector(speed_mps=25.0, rear_wheel_speed_radps=70.0,
                     brake_torque_front_nm=-3000.0)
    xdot = model.time_derivative(x, np.zeros(4), default_parameters(v, load_transfer_on=0.0))
    assert xdot[0, IX["dfz_n"]] == 0.0


def _split(tau_f, tau_r, ay, v):
    c = v.chassis
    out = brakes.wheel_brake_torques(tau_f, tau_r, ay, c.cg_height_m, c.track_width_front_m,
                                     c.track_width_rear_m, G)
    return np.array([float(ca.DM(o)) for o in out])


@settings(max_examples=100, deadline=None)
@given(tau_f=st.floats(-6000, 0), tau_r=st.floats(-4000, 0), ay=st.floats(-12, 12))
def test_split_sums_to_axle_and_loads_the_outside(lc500, tau_f, tau_r, ay):
    fl, fr, rl, rr = _split(tau_f, tau_r, ay, lc500)
    assert fl + fr == pytest.approx(tau_f, abs=1e-9)
    assert rl + rr == pytest.approx(tau_r, abs=1e-9)
    assert max(fl, fr, rl, rr) <= 0.0
    if ay > 0.1 and tau_f < -1:  # left turn: the right wheels are outside, brake harder
        assert fr < fl


@settings(max_examples=100, deadline=None)
@given(tau_f=st.floats(-6000, -10), tau_r=st.floats(-4000, -10), ay=st.floats(-12, 12),
       steer=st.floats(-0.4, 0.4))
def test_brake_yaw_moment_equals_sum_of_wheel_moments(lc500, tau_f, tau_r, ay, steer):
    """M_z = sum(x F_y - y F_x) over the four wheels, minus the axle-total front term that
    the model already counts through F_xf sin(delta)."""
    c, r_w = lc500.chassis, lc500.tyres.radius_m
    fl, fr, rl, rr = _split(tau_f, tau_r, ay, lc500)
    a, b, tf, tr = (c.cg_to_front_axle_m, c.cg_to_rear_axle_m, c.track_width_front_m,
                    c.track_width_rear_m)
    wheels = [  # (x, y, wheel force along the wheel heading, wheel heading)
        (a, tf / 2, fl / r_w, steer), (a, -tf / 2, fr / r_w, steer),
        (-b, tr / 2, rl / r_w, 0.0), (-b, -tr / 2, rr / r_w, 0.0)]
    moment = sum(x * f * np.sin(h) - y * f * np.cos(h) for x, y, f, h in wheels)
    moment -= a * (fl + fr) / r_w * np.sin(steer)
    tau_bb = float(brakes.brake_yaw_moment(tau_f, tau_r, steer, ay, c.cg_height_m, tf, tr,
                                           r_w, G))
    assert tau_bb == pytest.approx(moment, rel=1e-9, abs=1e-6)
    # closed form a_y h (tau_f cos(delta) + tau_r) / (g r_w)
    closed = ay * c.cg_height_m * (tau_f * np.cos(steer) + tau_r) / (G * r_w)
    assert tau_bb == pytest.approx(closed, rel=1e-9, abs=1e-6)


def test_brake_yaw_moment_opposes_the_turn(lc500):
    """Braking in a left turn (a_y > 0): the outside (right) wheels brake harder, the moment is
    clockwise (< 0). The paper: without it modelled, the car is 'prevented from rotating in the
    direction of the turn'."""
    model = NumericModel(lc500)
    x = state_vector(speed_mps=30.0, rear_wheel_speed_radps=84.0, steer_rad=0.05,
                     brake_torque_front_nm=-3000.0, brake_torque_rear_nm=-1500.0)
    on = model.output_dict(x, default_parameters(lc500, ay_ff_mps2=6.0))["tau_bb_nm"][0]
    off = model.output_dict(x, default_parameters(lc500, ay_ff_mps2=6.0, tau_bb_on=0.0))
    assert on < -100.0
    assert off["tau_bb_nm"][0] == 0.0
    right = model.output_dict(x, default_parameters(lc500, ay_ff_mps2=-6.0))["tau_bb_nm"][0]
    assert right == pytest.approx(-on, rel=1e-12)
