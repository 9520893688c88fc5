"""Steady cornering of the model, found with scipy (a test helper, not library code)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import fsolve

from lapkit.model import IX, NumericModel, default_parameters, state_vector


def steady_corner(vehicle, speed_mps, radius_m, **params):
    """State on a left circle of radius R at speed V (e = Δφ = 0, no brakes).

    Unknowns β, δ, ω_r, τ, dF_z; equations ṙ = V̇ = β̇ = ω̇_r = dḞ_z = 0 with r = V/R.
    """
    model = NumericModel(vehicle)
    p = default_parameters(vehicle, curvature_1pm=1.0 / radius_m, **params)
    r_w = vehicle.tyres.radius_m

    def state(z):
        beta, steer, omega, tau, dfz = z
        return state_vector(yaw_rate_radps=speed_mps / radius_m, speed_mps=speed_mps,
                            sideslip_rad=beta, rear_wheel_speed_radps=omega, steer_rad=steer,
                            drive_torque_nm=tau, dfz_n=dfz)

    def residual(z):
        xdot = model.time_derivative(state(z), np.zeros(4), p)[0]
        scale = np.array([1.0, 1.0, 1.0, 1e-2, 1e-2])
        return xdot[[IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"],
                     IX["rear_wheel_speed_radps"], IX["dfz_n"]]] * scale

    guess = [0.0, vehicle.chassis.wheelbase_m / radius_m, speed_mps / r_w, 100.0, 0.0]
    z, _info, ok, msg = fsolve(residual, guess, full_output=True, xtol=1e-12)
    assert ok == 1, msg
    x = state(z)
    return x, model.output_dict(x, p), p
