"""Isotropic coupled-slip Fiala brush tyre (paper section II-B).

Slip is measured in "tan space": ``σ = sqrt(tan²α + κ²)``. The paper's force is a cubic in σ
up to full sliding and ``μF_z`` beyond. Writing ``x = Cσ / (3μF_z)``, the cubic is
``μF_z (3x − 3x² + x³)``, which reaches ``μF_z`` with zero slope exactly at ``x = 1``, i.e. at
``σ_sl = 3μF_z / C``. The paper prints ``σ_sl = arctan(3μF_z/C)``; that is the pure-slip *angle*
at saturation (``tan α_sl = 3μF_z/C``), not the combined slip, and with it the force would jump
at the switch. lapkit uses ``σ_sl = 3μF_z/C`` (docs/model.md, "Tyre").

All functions take CasADi expressions (SX/MX/DM) or floats and return CasADi expressions, so
the same code serves the optimisers and (through :mod:`lapkit.model.numeric`) numpy.
"""

from __future__ import annotations

import casadi as ca

#: Regularisation of σ at zero slip (tan-space), keeps F/σ differentiable at σ = 0.
SLIP_EPS = 1e-6
#: Floor, as a fraction of μF_z squared, of the lateral capacity left by F_x (front axle).
DERATE_EPS = 1e-4


def fiala_force_over_slip(sigma, cornering_stiffness, mu_fz):
    """``F_total(σ) / σ`` (N per unit tan-slip); smooth at σ = 0, equals C there.

    For ``σ < σ_sl``: ``(C/3)(3 − 3x + x²)`` with ``x = Cσ/(3μF_z)``; beyond: ``μF_z/σ``.
    """
    x = cornering_stiffness * sigma / (3.0 * mu_fz)
    below = cornering_stiffness / 3.0 * (3.0 - 3.0 * x + x * x)
    above = mu_fz / sigma
    return ca.if_else(x < 1.0, below, above)


def fiala_total_force(sigma, cornering_stiffness, mu_fz):
    """Magnitude of the combined tyre force for combined slip ``σ >= 0``, N."""
    return fiala_force_over_slip(sigma, cornering_stiffness, mu_fz) * sigma


def combined_slip(tan_alpha, slip_ratio):
    """``σ = sqrt(tan²α + κ² + ε²)``, regularised by :data:`SLIP_EPS`."""
    return ca.sqrt(tan_alpha**2 + slip_ratio**2 + SLIP_EPS**2)


def fiala_coupled(tan_alpha, slip_ratio, cornering_stiffness, mu_fz):
    """Coupled-slip forces ``(F_y, F_x)`` of one axle (paper Eq. forces).

    ``F_y = −F_total tanα/σ`` and ``F_x = F_total κ/σ``: the force opposes the slip and its
    magnitude never exceeds ``μF_z``.
    """
    sigma = combined_slip(tan_alpha, slip_ratio)
    f_over_sigma = fiala_force_over_slip(sigma, cornering_stiffness, mu_fz)
    return -f_over_sigma * tan_alpha, f_over_sigma * slip_ratio


def smooth_unit_saturation(x, order: int = 8):
    """``x / (1 + x^n)^(1/n)`` for even ``n``: ≈ x for |x| < 0.5 (error < 0.05 % at n=8),
    tends to ±1, infinitely differentiable."""
    return x / (1.0 + x**order) ** (1.0 / order)


def fiala_force_driven(tan_alpha, fx_demand, cornering_stiffness, mu_fz):
    """Axle with a commanded longitudinal force and no wheel-speed state (lapkit's front axle).

    ``F_x`` follows the demand (brake torque / r_w) but is smoothly saturated at ``±μF_z``;
    the lateral force is the pure-slip Fiala force with its peak derated to what the friction
    circle leaves, ``F_y,max = sqrt((μF_z)² − F_x²)`` (the friction-ellipse derating used by
    Kritayakirana, Subosits and Goh for a force-commanded axle). Cornering stiffness is
    unchanged, so the derated tyre saturates at a smaller slip angle. Returns ``(F_y, F_x)``.
    """
    fx = mu_fz * smooth_unit_saturation(fx_demand / mu_fz)
    remaining = ca.sqrt((1.0 - (fx / mu_fz) ** 2 + DERATE_EPS) / (1.0 + DERATE_EPS))
    fy, _ = fiala_coupled(tan_alpha, 0.0, cornering_stiffness, mu_fz * remaining)
    return fy, fx
