"""The synthetic-data generator: its integrator against scipy's Radau, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lapkit.model import IX, NX, NumericModel, VehicleModel, default_parameters
from lapkit.ukf.synthetic import _integrator, simulate


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_rk4_steps_match_radau_on_the_stiff_model(lc500):
    # 0.1 s of limit cornering with wheel spin-up (stiff rear wheel-speed mode): the
    # generator's 0.5 ms RK4 against scipy's implicit Radau on the same equations.
    model = VehicleModel(lc500)
    numeric = NumericModel(lc500)
    x0 = np.zeros(NX)
    x0[[IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"]]] = 0.5, 18.0, -0.02
    x0[IX["rear_wheel_speed_radps"]] = 18.0 / lc500.tyres.radius_m
    x0[IX["steer_rad"]] = 0.1
    cmd = np.array([0.12, 2500.0, 0.0, 0.0])
    lags = np.array([0.05, 0.08, 0.08, 0.08])
    p = np.array(
        default_parameters(lc500, mu_front=0.95, mu_rear=1.0, curvature_1pm=0.03, ay_ff_mps2=8.0)
    )
    act = [
        IX["steer_rad"],
        IX["drive_torque_nm"],
        IX["brake_torque_front_nm"],
        IX["brake_torque_rear_nm"],
    ]

    def f(_t, x):
        u = (cmd - x[act]) / lags
        return numeric.time_derivative(x, u, p)[0]

    ref = solve_ivp(f, (0.0, 0.1), x0, method="Radau", rtol=1e-9, atol=1e-9)
    step = _integrator(model, 200)
    x, _ = step(x0, 0.0, cmd, lags, p, 0.1)
    x = np.asarray(x).ravel()
    assert abs(ref.y[IX["rear_wheel_speed_radps"], -1] - x0[IX["rear_wheel_speed_radps"]]) > 1
    np.testing.assert_allclose(x, ref.y[:, -1], rtol=1e-6, atol=1e-6)


def test_seeded_and_deterministic(lc500):
    a = simulate(lc500, duration_s=2.0, track=None, speed_mps=30.0, seed=5)
    b = simulate(lc500, duration_s=2.0, track=None, speed_mps=30.0, seed=5)
    c = simulate(lc500, duration_s=2.0, track=None, speed_mps=30.0, seed=6)
    assert np.array_equal(a.log["yaw_rate_radps"], b.log["yaw_rate_radps"])
    assert not np.array_equal(a.log["yaw_rate_radps"], c.log["yaw_rate_radps"])
    np.testing.assert_array_equal(a.truth["speed_mps"], c.truth["speed_mps"])  # noise only
    noise = a.log["speed_mps"] - a.truth["speed_mps"]
    assert 0.03 < np.std(noise) < 0.07  # the configured 0.05 m/s
