"""Unit checks of the filter's numerics against closed forms and numpy/filterpy."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints

from lapkit.errors import LapkitError
from lapkit.ukf import FrictionUKF, UkfError, UkfSettings, repair_covariance
from lapkit.ukf.core import chol_lower

W_CORNER = [62.0, 0.1, 0.01, 0.06, 800.0, 0.0, 0.0, 0.015, 0.0, 0.0, 0.0, 7.0]


def _chol(A, floor=1e-12):
    S = ca.SX.sym("A", *A.shape)
    return np.asarray(ca.Function("c", [S], [chol_lower(S, floor)])(A))


def test_merwe_weights_equal_filterpy():
    s = UkfSettings(alpha=0.3, beta=2.0, kappa=1.0)
    _, wm, wc = s.merwe_weights()
    peer = MerweScaledSigmaPoints(5, alpha=0.3, beta=2.0, kappa=1.0)
    np.testing.assert_allclose(wm, peer.Wm, rtol=1e-15)
    np.testing.assert_allclose(wc, peer.Wc, rtol=1e-15)


def test_cholesky_matches_numpy_and_survives_indefinite():
    rng = np.random.default_rng(0)
    B = rng.standard_normal((5, 5))
    A = B @ B.T + 0.1 * np.eye(5)
    np.testing.assert_allclose(_chol(A), np.linalg.cholesky(A), rtol=1e-12, atol=1e-14)
    bad = A - 2.0 * np.max(np.linalg.eigvalsh(A)) * np.outer([0, 0, 1, 0, 0], [0, 0, 1, 0, 0])
    L = _chol(bad)
    assert np.all(np.isfinite(L)) and np.all(np.diag(L) > 0)
    P = repair_covariance(bad)
    assert np.min(np.linalg.eigvalsh(P)) > 0


def test_settings_errors_are_one_line_lapkit_errors():
    for kwargs in (
        {"measurement_std": (0.1, 0.1)},
        {"friction_bounds": (1.2, 0.5)},
        {"alpha": 0.0},
        {"input_hold": "linear"},
        {"process_noise_psd": (1,) * 4 + (-1,)},
    ):
        with pytest.raises(UkfError) as info:
            UkfSettings(**kwargs)
        assert isinstance(info.value, LapkitError) and "\n" not in str(info.value)


def test_random_walk_adds_q_dt_to_the_friction_variance(lc500):
    # Friction sigma points are not moved by the prediction, so the unscented transform
    # returns their covariance exactly: P_μμ(prior) = P_μμ + q dt (closed form).
    ukf = FrictionUKF(lc500)
    ukf.reset(0.35, 22.0, -0.01, 0.9, 0.95)
    P0 = ukf.P
    dt = 0.03
    ukf.predict(W_CORNER, dt)
    q = np.array(ukf.settings.process_noise_psd)
    np.testing.assert_allclose(np.diag(ukf.P)[3:], np.diag(P0)[3:] + q[3:] * dt, rtol=1e-12)
    np.testing.assert_allclose(ukf.x[3:], [0.9, 0.95], rtol=0, atol=1e-15)


def test_nan_measurement_skips_the_update_per_channel(lc500):
    ukf = FrictionUKF(lc500)
    ukf.reset(0.35, 22.0, -0.01, 0.9, 0.95)
    prior = ukf.predict(W_CORNER)
    P_prior = ukf.P
    assert np.array_equal(ukf.update([np.nan, np.nan, np.nan]), prior)
    assert np.array_equal(ukf.update(None), prior)
    # Only V measured: the Kalman update of a single scalar channel, in closed form.
    z_v = prior[1] + 0.2
    post = ukf.update({"speed_mps": z_v, "yaw_rate_radps": np.nan})
    r_v = ukf.settings.measurement_std[1] ** 2
    gain = P_prior[:, 1] / (P_prior[1, 1] + r_v)
    np.testing.assert_allclose(post, prior + gain * 0.2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        ukf.P, P_prior - np.outer(gain, gain) * (P_prior[1, 1] + r_v), rtol=1e-9, atol=1e-18
    )


def test_step_equals_predict_then_update(lc500):
    a, b = FrictionUKF(lc500), FrictionUKF(lc500)
    for f in (a, b):
        f.reset(0.35, 22.0, -0.01, 0.9, 0.95)
    z = [0.36, 22.01, -0.012]
    a.step(W_CORNER, z, 0.016)
    b.predict(W_CORNER, 0.016)
    b.update(z)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-13)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-10, atol=1e-20)


def test_friction_is_kept_in_its_physical_range(lc500):
    s = UkfSettings(friction_bounds=(0.5, 1.2), initial_friction_variance=0.5)
    ukf = FrictionUKF(lc500, s)
    ukf.reset(0.35, 22.0, -0.01, 0.55, 1.15)
    for _ in range(50):  # wild measurements push the estimate hard
        ukf.step(W_CORNER, [1.5, 22.0, -0.3])
        assert np.all((ukf.x[3:] >= 0.5) & (ukf.x[3:] <= 1.2))
        assert np.all(np.isfinite(ukf.P))


def test_non_finite_inputs_do_not_poison_the_state(lc500):
    ukf = FrictionUKF(lc500)
    ukf.reset(0.35, 22.0, -0.01, 0.9, 0.95)
    bad = list(W_CORNER)
    bad[0] = np.nan  # a glitch of the wheel-speed sensor
    ukf.step(bad, [0.35, 22.0, -0.01])
    assert ukf.n_fallbacks >= 1
    assert np.all(np.isfinite(ukf.x)) and np.all(np.isfinite(ukf.P))
    assert np.min(np.linalg.eigvalsh(ukf.P)) > 0
    ukf.step(W_CORNER, [0.35, 22.0, -0.01])  # and it carries on normally
    assert np.all(np.isfinite(ukf.x))


def test_log_errors(lc500):
    ukf = FrictionUKF(lc500)
    with pytest.raises(UkfError, match="missing column"):
        ukf.run({"t_s": [0.0, 0.016]})
