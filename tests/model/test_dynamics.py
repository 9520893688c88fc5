"""The 11-state model against closed forms: steady cornering, bank, grade, crest."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.model import IX, NumericModel, default_parameters, state_vector

from .steady_state import steady_corner

G = 9.81


def test_steady_cornering_force_split_and_total(lc500_no_resistance):
    v = lc500_no_resistance
    m, a, b = v.chassis.mass_kg, v.chassis.cg_to_front_axle_m, v.chassis.cg_to_rear_axle_m
    L = a + b
    speed, radius = 20.0, 80.0  # 5 m/s^2, about half the grip
    x, out, _ = steady_corner(v, speed, radius)
    centripetal = m * speed**2 / radius
    steer = x[IX["steer_rad"]]
    fy_f, fy_r = out["fy_front_n"], out["fy_rear_n"]
    # the lateral forces carry m V^2 / R, split b/L : a/L (small angles: cos(delta) ~ 1)
    assert fy_f[0] * np.cos(steer) + fy_r[0] == pytest.approx(centripetal, rel=2e-3)
    assert fy_f[0] * np.cos(steer) == pytest.approx(b / L * centripetal, rel=2e-3)
    assert fy_r[0] == pytest.approx(a / L * centripetal, rel=2e-3)


def test_low_g_steer_angle_matches_linear_bicycle(lc500_no_resistance):
    """delta = L/R + K a_y/g and beta = b/R - a m V^2/(L C_r R) (Gillespie, ch. 6)."""
    v = lc500_no_resistance
    m, a, b = v.chassis.mass_kg, v.chassis.cg_to_front_axle_m, v.chassis.cg_to_rear_axle_m
    L = a + b
    cf, cr = v.tyres.cornering_stiffness_front_npr, v.tyres.cornering_stiffness_rear_npr
    speed, radius = 8.0, 150.0  # a_y = 0.43 m/s^2
    x, _, _ = steady_corner(v, speed, radius)
    ay = speed**2 / radius
    understeer = m * G * (b / L / cf - a / L / cr)
    assert x[IX["steer_rad"]] == pytest.approx(L / radius + understeer * ay / G, rel=3e-3)
    beta_linear = b / radius - a * m * speed**2 / (L * cr * radius)
    assert x[IX["sideslip_rad"]] == pytest.approx(beta_linear, rel=1e-2)


def test_bank_into_the_turn_lowers_the_friction_needed(lc500_no_resistance):
    v = lc500_no_resistance
    speed, radius, bank = 25.0, 90.0, -0.12  # left turn banked into it: bank < 0
    _, flat, _ = steady_corner(v, speed, radius)
    _, banked, _ = steady_corner(v, speed, radius, bank_rad=bank)

    def needed(out):
        force = np.hypot(out["fx_front_n"], out["fy_front_n"]) + np.hypot(
            out["fx_rear_n"], out["fy_rear_n"])
        return float(force[0] / (out["fz_front_n"][0] + out["fz_rear_n"][0]))

    assert needed(banked) < needed(flat)
    # classic banked curve: mu = (V^2/R cos|psi| - g sin|psi|) / (g cos psi + V^2/R sin|psi|);
    # the model takes the whole V^2/R in the road plane, so agree to within ~1 %
    c = speed**2 / radius
    classic = (c * np.cos(bank) - G * np.sin(-bank)) / (G * np.cos(bank) + c * np.sin(-bank))
    assert needed(banked) == pytest.approx(classic, rel=1.5e-2)
    assert needed(flat) == pytest.approx(c / G, rel=1e-2)


@pytest.mark.parametrize("grade", [-0.08, -0.02, 0.03, 0.1])
def test_grade_sign_and_coasting_deceleration(lc500_no_resistance, grade):
    """Coasting (no torque, free-rolling rear wheel): dV/dt = g sin(theta); uphill theta < 0."""
    v = lc500_no_resistance
    model = NumericModel(v)
    speed = 25.0
    x = state_vector(speed_mps=speed, rear_wheel_speed_radps=speed / v.tyres.radius_m)
    p = default_parameters(v, grade_rad=grade)
    xdot = model.time_derivative(x, np.zeros(4), p)[0]
    out = model.output_dict(x, p)
    assert xdot[IX["speed_mps"]] == pytest.approx(G * np.sin(grade), rel=1e-9)
    assert np.sign(out["fgx_n"][0]) == np.sign(grade)  # uphill (theta < 0) pulls back


def test_crest_unloads_the_car(lc500_no_resistance):
    v = lc500_no_resistance
    model = NumericModel(v)
    speed, dgrade = 30.0, 0.002  # crest: theta goes from uphill (<0) to downhill (>0)
    x = state_vector(speed_mps=speed, rear_wheel_speed_radps=speed / v.tyres.radius_m)
    out = model.output_dict(x, default_parameters(v, dgrade_1pm=dgrade))
    total = out["fz_front_n"][0] + out["fz_rear_n"][0]
    assert total == pytest.approx(v.chassis.mass_kg * (G - dgrade * speed**2), rel=1e-12)
    flat = model.output_dict(x, default_parameters(v))
    b_over_l = v.chassis.cg_to_rear_axle_m / v.chassis.wheelbase_m
    assert flat["fz_front_n"][0] == pytest.approx(v.chassis.mass_kg * G * b_over_l, rel=1e-12)


def test_spatial_form_is_time_form_over_progress_rate(lc500):
    model = NumericModel(lc500)
    x = state_vector(speed_mps=30.0, sideslip_rad=0.02, yaw_rate_radps=0.2, e_m=1.5,
                     dphi_rad=0.05, rear_wheel_speed_radps=85.0, steer_rad=0.03)
    kappa = 0.01
    p = default_parameters(lc500, curvature_1pm=kappa)
    ratio = model.spatial_derivative(x, np.ones(4), p) / model.time_derivative(x, np.ones(4), p)
    sdot = 30.0 * np.cos(0.05) / (1 - kappa * 1.5)
    np.testing.assert_allclose(ratio, 1.0 / sdot, rtol=1e-12)


def test_vectorised_evaluation_matches_row_by_row(lc500):
    model = NumericModel(lc500)
    rng = np.random.default_rng(0)
    n = 50
    x = np.tile(state_vector(speed_mps=20.0, rear_wheel_speed_radps=57.0), (n, 1))
    x[:, IX["steer_rad"]] = rng.uniform(-0.1, 0.1, n)
    x[:, IX["brake_torque_front_nm"]] = rng.uniform(-3000, 0, n)
    p = default_parameters(lc500, curvature_1pm=0.01, ay_ff_mps2=4.0)
    batch = model.time_derivative(x, np.zeros(4), p)
    rows = np.vstack([model.time_derivative(row, np.zeros(4), p) for row in x])
    np.testing.assert_array_equal(batch, rows)
