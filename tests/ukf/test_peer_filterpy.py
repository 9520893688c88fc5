"""lapkit's UKF against filterpy's UnscentedKalmanFilter + MerweScaledSigmaPoints.

Same model (the test integrates ``NumericModel.time_derivative`` with its own numpy RK4, one
sigma point at a time), same noises, same data; filterpy does the sigma points, unscented
transforms and the update. The installed filterpy redraws the sigma points from the prior
after ``predict`` (``UKF.predict`` ends with ``sigmas_f = points_fn.sigma_points(x, P)``), as
lapkit does.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from lapkit.model import IX, NumericModel
from lapkit.ukf import FrictionUKF, UkfSettings, log_arrays

N_STEPS = 300


def _peer_fx_factory(numeric, settings, dt, n_sub):
    """fx for filterpy: RK4 on (r, V, β, dF_z) with the step's inputs held; records dF_z."""
    state = {"w": None, "dfz": 0.0, "dfz_sigma": []}
    p_on = [float(settings.tau_bb_on), float(settings.load_transfer_on)]

    def deriv(y, mu, w):
        x = np.zeros(11)
        x[[IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"], IX["dfz_n"]]] = y
        x[[IX["rear_wheel_speed_radps"], IX["e_m"], IX["dphi_rad"]]] = w[0:3]
        x[
            [
                IX["steer_rad"],
                IX["drive_torque_nm"],
                IX["brake_torque_front_nm"],
                IX["brake_torque_rear_nm"],
            ]
        ] = w[3:7]
        p = np.r_[mu, w[7:12], p_on]
        xd = numeric.time_derivative(x, np.zeros(4), p)[0]
        return xd[[IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"], IX["dfz_n"]]]

    def fx(s, _dt):
        mu = s[3:5]
        assert np.all((mu > settings.friction_bounds[0]) & (mu < settings.friction_bounds[1]))
        y = np.r_[s[0:3], state["dfz"]]
        h = _dt / n_sub
        for _ in range(n_sub):
            k1 = deriv(y, mu, state["w"])
            k2 = deriv(y + 0.5 * h * k1, mu, state["w"])
            k3 = deriv(y + 0.5 * h * k2, mu, state["w"])
            k4 = deriv(y + h * k3, mu, state["w"])
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        state["dfz_sigma"].append(y[3])
        return np.r_[y[0:3], s[3:5]]

    return fx, state


@pytest.mark.parametrize("drop_channels", [False, True])
def test_matches_filterpy(lc500, lap, drop_channels):
    settings = UkfSettings()
    t, W, Z = log_arrays(lap.log)
    start = int(10 * 62.5)  # first corners: friction is moving
    t, W, Z = (
        t[start : start + N_STEPS + 1],
        W[start : start + N_STEPS + 1],
        Z[start : start + N_STEPS + 1].copy(),
    )
    if drop_channels:
        Z[::7, 2] = np.nan
        Z[::11, 1] = np.nan
        Z[::13, :] = np.nan
        Z[0] = (
            lap.log["yaw_rate_radps"][start],
            lap.log["speed_mps"][start],
            lap.log["sideslip_rad"][start],
        )
    dt = float(t[1] - t[0])
    ours = FrictionUKF(lc500, settings)
    n_sub = ours.n_substeps(dt)
    ours.reset(*Z[0], 0.7, 0.85)

    numeric = NumericModel(lc500)
    fx, fx_state = _peer_fx_factory(numeric, settings, dt, n_sub)
    points = MerweScaledSigmaPoints(
        5, alpha=settings.alpha, beta=settings.beta, kappa=settings.kappa
    )
    peer = UnscentedKalmanFilter(dim_x=5, dim_z=3, dt=dt, hx=lambda s: s[0:3], fx=fx, points=points)
    peer.x = ours.x.copy()
    peer.P = ours.P.copy()
    R = np.diag(settings.measurement_variance)
    peer.Q = np.diag(settings.process_noise_psd) * dt
    fx_state["dfz"] = 0.0
    lo, hi = settings.friction_bounds

    max_dx, max_dP = 0.0, 0.0
    for k in range(1, N_STEPS + 1):
        w = 0.5 * (W[k - 1] + W[k])
        fx_state["w"], fx_state["dfz_sigma"] = w, []
        peer.predict()
        fx_state["dfz"] = float(np.dot(peer.Wm, fx_state["dfz_sigma"]))
        ok = np.isfinite(Z[k])
        if ok.all():
            peer.update(Z[k], R=R)
        elif ok.any():
            idx = np.flatnonzero(ok)
            peer.update(Z[k][idx], R=R[np.ix_(idx, idx)], hx=lambda s, idx=idx: s[idx])
        assert np.all((peer.x[3:] > lo) & (peer.x[3:] < hi))  # clipping inactive
        ours.step(W[k - 1], Z[k], dt, inputs_end=W[k])
        max_dx = max(max_dx, float(np.max(np.abs(ours.x - peer.x))))
        max_dP = max(max_dP, float(np.max(np.abs(ours.P - peer.P))))
        assert ours.dfz_n == pytest.approx(fx_state["dfz"], abs=1e-6)
    assert max_dx < 1e-8
    assert max_dP < 1e-10
    # The comparison is not vacuous: friction moved and the covariance shrank.
    assert abs(ours.x[3] - 0.7) > 0.02
    assert ours.P[3, 3] < 0.5 * settings.initial_friction_variance
