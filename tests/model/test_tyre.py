"""Fiala tyre against hand calculations and its defining properties."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lapkit.model import tyre

C, MU_FZ = 100_000.0, 5_000.0  # N/rad, N
SIGMA_SL = 3 * MU_FZ / C  # 0.15


def _coupled():
    ta, k, c, mf = (ca.SX.sym(n) for n in ("ta", "k", "c", "mf"))
    fy, fx = tyre.fiala_coupled(ta, k, c, mf)
    return ca.Function("f", [ta, k, c, mf], [fy, fx])


COUPLED = _coupled()


def forces(tan_alpha, kappa, c=C, mu_fz=MU_FZ):
    fy, fx = COUPLED(tan_alpha, kappa, c, mu_fz)
    return float(fy), float(fx)


def test_slope_at_zero_slip_is_cornering_stiffness():
    h = 1e-6
    fy_plus, _ = forces(h, 0.0)
    fy_minus, _ = forces(-h, 0.0)
    assert (fy_plus - fy_minus) / (2 * h) == pytest.approx(-C, rel=1e-4)
    _, fx_plus = forces(0.0, h)
    _, fx_minus = forces(0.0, -h)
    assert (fx_plus - fx_minus) / (2 * h) == pytest.approx(C, rel=1e-4)


def test_hand_calculated_point():
    # tan(alpha) = 0.05: x = C*0.05/(3*mu*Fz) = 1/3, F = mu*Fz*(1 - (1 - x)^3) = 5000*19/27
    fy, fx = forces(0.05, 0.0)
    assert fy == pytest.approx(-5000.0 * 19.0 / 27.0, rel=1e-9)
    assert fx == 0.0


@pytest.mark.parametrize("angle", [0.0, 0.7, 1.6, 3.0, -2.2])
@pytest.mark.parametrize("scale", [1.0001, 1.5, 4.0, 30.0])
def test_saturates_at_mu_fz_beyond_sigma_sl(angle, scale):
    sigma = SIGMA_SL * scale
    fy, fx = forces(sigma * np.cos(angle), sigma * np.sin(angle))
    assert np.hypot(fx, fy) == pytest.approx(MU_FZ, rel=1e-9)


def test_continuous_with_zero_slope_at_sigma_sl():
    eps = 1e-7
    below = -forces(SIGMA_SL * (1 - eps), 0.0)[0]
    above = -forces(SIGMA_SL * (1 + eps), 0.0)[0]
    assert below == pytest.approx(MU_FZ, rel=1e-9)
    assert above == pytest.approx(MU_FZ, rel=1e-9)
    # slope just below saturation is C (1 - x)^2 -> 0
    d = 1e-5
    slope = (-forces(SIGMA_SL * (1 - d), 0.0)[0] + forces(SIGMA_SL * (1 - 2 * d), 0.0)[0]) / (
        SIGMA_SL * d)
    assert abs(slope) < C * 1e-8 * 1e3


def test_paper_arctan_sigma_sl_would_be_discontinuous():
    """The printed sigma_sl = arctan(3 mu Fz / C) is not where the cubic meets mu Fz.

    For a stiff tyre arctan(z) ~ z hides it; a soft one (3 mu Fz / C = 1) shows a 1 % jump.
    """
    soft_c = 3 * MU_FZ
    x = soft_c * np.arctan(1.0) / (3 * MU_FZ)
    cubic = MU_FZ * (3 * x - 3 * x**2 + x**3)
    assert (MU_FZ - cubic) / MU_FZ == pytest.approx((1 - np.pi / 4) ** 3, rel=1e-9)
    assert -forces(1.0 - 1e-9, 0.0, soft_c)[0] == pytest.approx(MU_FZ, rel=1e-8)


@settings(max_examples=200, deadline=None)
@given(ta=st.floats(-1.5, 1.5), kappa=st.floats(-1.0, 1.0),
       mu_fz=st.floats(500.0, 20_000.0), c=st.floats(2e4, 4e5))
def test_force_opposes_slip_and_stays_on_friction_circle(ta, kappa, mu_fz, c):
    fy, fx = forces(ta, kappa, c, mu_fz)
    assert np.hypot(fx, fy) <= mu_fz * (1 + 1e-9)
    sigma = np.hypot(ta, kappa)
    if sigma > 1e-4:
        # parallel to (-tan(alpha), kappa), pointing the same way
        direction = np.array([-ta, kappa]) / sigma
        force = np.array([fy, fx])
        assert force @ direction == pytest.approx(np.hypot(fx, fy), rel=1e-9, abs=1e-6)
        if abs(ta) > 1e-6:
            assert np.sign(fy) == -np.sign(ta)
        if abs(kappa) > 1e-6:
            assert np.sign(fx) == np.sign(kappa)


def test_force_driven_axle_derates_lateral_peak():
    ta, fxd, c, mf = (ca.SX.sym(n) for n in ("ta", "fxd", "c", "mf"))
    fy, fx = tyre.fiala_force_driven(ta, fxd, c, mf)
    f = ca.Function("f", [ta, fxd, c, mf], [fy, fx])
    # small demand passes through; lateral peak is sqrt(1 - 0.6^2) = 0.8 of mu Fz
    _fy0, fx0 = (float(v) for v in f(1.0, -0.3 * MU_FZ, C, MU_FZ))
    assert fx0 == pytest.approx(-0.3 * MU_FZ, rel=1e-4)
    fy1, fx1 = (float(v) for v in f(1.0, -0.6 * MU_FZ, C, MU_FZ))
    # the DERATE_EPS floor lets |F| exceed mu Fz by at most sqrt(1 + eps) - 1 = 5e-5
    assert np.hypot(fx1, fy1) <= MU_FZ * np.sqrt(1 + tyre.DERATE_EPS)
    assert -fy1 == pytest.approx(np.sqrt(MU_FZ**2 - fx1**2), rel=1e-3)
    # an impossible demand saturates at mu Fz instead of leaving the circle
    _fy2, fx2 = (float(v) for v in f(0.0, -5 * MU_FZ, C, MU_FZ))
    assert -MU_FZ <= fx2 < -0.99 * MU_FZ
