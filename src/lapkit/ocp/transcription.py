"""Second-order implicit Runge–Kutta transcription in the spatial domain.

The paper discretises with "a second-order implicit Runge–Kutta method" (section III). lapkit
uses the two-stage, stiffly accurate SDIRK of Alexander (1977), ``γ = 1 − 1/√2``:

    K1 = f(x_k + γ h K1,                     s_k + γ h)
    K2 = f(x_k + (1 − γ) h K1 + γ h K2,      s_k + h)
    x_{k+1} = x_k + (1 − γ) h K1 + γ h K2      (= the second stage)

It is second order and **L-stable** (stability function → 0 for ``hλ → −∞``). That matters
here: the rear wheel-speed mode is stiff (``λ ≈ −C_r r_w² /(V I_w)``, about −14 1/m at
30 m/s and −75 1/m at 13 m/s, i.e. ``hλ`` of −40 to −200 on 3 m steps), where the A-stable but
not L-stable trapezoidal rule or implicit midpoint rule leave a ±0.9 zig-zag in ``ω_r``.

In an optimiser the stages are decision variables: the stage state ``ξ = x_k + γ h K1`` and
the end state ``x_{k+1}``, with the residuals of :func:`sdirk2_residuals` set to zero.
"""

from __future__ import annotations

import math

import casadi as ca

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)


def sdirk2_residuals(f, x0, xi, x1, u, p_stage, p_end, h):
    """Residuals (2·nx) of one SDIRK2 step from ``x0`` to ``x1`` with stage state ``xi``.

    ``f(x, u, p)`` is the spatial derivative; ``p_stage`` is the track at ``s + γh``,
    ``p_end`` at ``s + h``. Written so that each row has the units of the state.
    """
    k1 = (xi - x0) / (GAMMA * h)
    stage = xi - x0 - GAMMA * h * f(xi, u, p_stage)
    end = x1 - x0 - (1.0 - GAMMA) * h * k1 - GAMMA * h * f(x1, u, p_end)
    return ca.vertcat(stage, end)


def sdirk2_cost_weights():
    """Quadrature weights ``(w_stage, w_end)`` of the method, for running costs: the stage
    derivative ``K1`` is weighted ``1 − γ`` and the end derivative ``K2`` by ``γ``."""
    return 1.0 - GAMMA, GAMMA
