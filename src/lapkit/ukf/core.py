"""The UKF step as CasADi functions built from :class:`lapkit.model.VehicleModel`.

Nothing here re-derives the physics: the prediction evaluates ``VehicleModel.time_derivative``
(the NMPC's equations) with the 11-state vector filled from the filter state and the logged
inputs. The whole step (sigma points, RK4 propagation of every sigma point, unscented
transform, masked Kalman update, clipping) is one SX function, so a step costs one call into
CasADi's virtual machine.

Layout of the packed vectors (column-major ``P``):

- filter memory ``m = [x (5), vec(P) (25), dF_z (1)]``;
- ``predict``: ``[m, w (12), dt, q (5)] → m``;
- ``update``:  ``[x, vec(P), r_var (3), z (3), mask (3)] → [x, vec(P)]``;
- ``step``:    ``[m, w, dt, q, r_var, z, mask] → m`` (predict then update).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from lapkit.model.dynamics import IX, NU, NX, VehicleModel
from lapkit.ukf.settings import NW, NY, NZ, UkfSettings

N_SIGMA = 2 * NZ + 1
#: Sizes of the packed vectors.
N_MEM = NZ + NZ * NZ + 1
N_PRED_IN = N_MEM + NW + 1 + NZ
N_UPD_IN = NZ + NZ * NZ + 3 * NY
N_STEP_IN = N_PRED_IN + 3 * NY
#: Rows of the 11-state derivative the filter integrates: r, V, β and the load-transfer state.
_ROWS = [IX["yaw_rate_radps"], IX["speed_mps"], IX["sideslip_rad"], IX["dfz_n"]]


def full_state(y, w):
    """The model's 11-state column from ``y = [r, V, β, dF_z]`` and logged inputs ``w``."""
    return ca.vertcat(y[0], y[1], y[2], w[0], w[1], w[2], y[3], w[3], w[4], w[5], w[6])


def model_parameters(mu, w, settings: UkfSettings):
    """The model's parameter column: friction, track at s, a_y,ff and the switches."""
    return ca.vertcat(
        mu[0],
        mu[1],
        w[7],
        w[8],
        w[9],
        w[10],
        w[11],
        float(settings.tau_bb_on),
        float(settings.load_transfer_on),
    )


def rk4_function(model: VehicleModel, settings: UkfSettings, n_sub: int) -> ca.Function:
    """``(y (4), μ (2), w (12), dt) → y(t + dt)``: classic RK4 with ``n_sub`` equal sub-steps.

    ``y = [r, V, β, dF_z]``; the logged inputs are held over the step and the actuator states
    (δ, τ, brakes) do not move (``u = 0``); ω_r, e, Δφ are measured, so they are inputs too.
    Friction is clamped to ``settings.friction_bounds`` before it reaches the tyre model, so a
    wide sigma point can never ask for ``μ ≤ 0``.
    """
    y, mu, w, dt = ca.SX.sym("y", 4), ca.SX.sym("mu", 2), ca.SX.sym("w", NW), ca.SX.sym("dt")
    lo, hi = settings.friction_bounds
    p = model_parameters(ca.fmin(ca.fmax(mu, lo), hi), w, settings)
    u0 = ca.SX.zeros(NU)

    def f(yy):
        return model.time_derivative(full_state(yy, w), u0, p)[_ROWS]

    h = dt / n_sub
    state = y
    for _ in range(n_sub):
        k1 = f(state)
        k2 = f(state + 0.5 * h * k1)
        k3 = f(state + 0.5 * h * k2)
        k4 = f(state + h * k3)
        state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("ukf_rk4", [y, mu, w, dt], [state], ["y", "mu", "w", "dt"], ["y_next"])


def chol_lower(A, floor_rel: float):
    """Lower Cholesky factor of a symmetric SX matrix with floored pivots (modified Cholesky).

    A pivot below ``floor_rel · max(diag A)`` is raised to it, so an indefinite or singular
    matrix (round-off after an update) still yields a valid factor of a nearby positive
    definite matrix instead of NaN; for a positive definite matrix whose pivots are above the
    floor it is the exact Cholesky factor.
    """
    n = A.shape[0]
    scale = A[0, 0]
    for j in range(1, n):
        scale = ca.fmax(scale, A[j, j])
    floor = floor_rel * ca.fmax(scale, 0.0) + 1e-300
    L = [[ca.SX(0.0) for _ in range(n)] for _ in range(n)]
    for j in range(n):
        d = A[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0.0))
        L[j][j] = ca.sqrt(ca.fmax(d, floor))
        for i in range(j + 1, n):
            s = A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0.0))
            L[i][j] = s / L[j][j]
    return ca.vertcat(*[ca.horzcat(*row) for row in L])


def _symmetric(P):
    return 0.5 * (P + P.T)


@dataclass(frozen=True)
class UkfFunctions:
    """The compiled pieces for one sub-step count."""

    n_sub: int
    rk4: ca.Function
    predict: ca.Function
    update: ca.Function
    step: ca.Function


def build_functions(model: VehicleModel, settings: UkfSettings, n_sub: int) -> UkfFunctions:
    """Build predict, update and the fused step for ``n_sub`` RK4 sub-steps per step."""
    n_lam, wm_list, wc_list = settings.merwe_weights()
    Wm, Wc = ca.DM(wm_list), ca.DM(wc_list)
    lo, hi = settings.friction_bounds
    rk4 = rk4_function(model, settings, n_sub)
    rk4_sigma = rk4.map(N_SIGMA)

    def predict(x, P, dfz, w, dt, q):
        L = chol_lower(n_lam * P, settings.cholesky_floor)
        sig = ca.horzcat(x, ca.repmat(x, 1, NZ) + L, ca.repmat(x, 1, NZ) - L)
        y0 = ca.vertcat(sig[0:3, :], ca.repmat(dfz, 1, N_SIGMA))
        yf = rk4_sigma(y0, sig[3:5, :], w, dt)
        sig_f = ca.vertcat(yf[0:3, :], sig[3:5, :])  # friction: random walk, mean unchanged
        x_prior = ca.mtimes(sig_f, Wm)
        dev = sig_f - ca.repmat(x_prior, 1, N_SIGMA)
        P_prior = ca.mtimes(dev, ca.mtimes(ca.diag(Wc), dev.T)) + ca.diag(q) * dt
        dfz_prior = ca.mtimes(yf[3, :], Wm)
        return x_prior, _symmetric(P_prior), dfz_prior

    def update(x, P, r_var, z, mask):
        # h(x) = (r, V, β) is linear, so the unscented update through sigma points redrawn
        # from (x, P) is exactly this Kalman update (the UT reproduces mean and covariance of
        # a linear map); masked channels get zero gain.
        M = ca.diag(mask)
        nu = mask * (z - x[0:NY])
        S = ca.mtimes(M, ca.mtimes(P[0:NY, 0:NY] + ca.diag(r_var), M)) + ca.diag(1 - mask)
        Pxz = ca.mtimes(P[:, 0:NY], M)
        Ls = chol_lower(_symmetric(S), 1e-15)
        K = ca.solve(Ls.T, ca.solve(Ls, Pxz.T)).T  # K = Pxz S⁻¹
        x_post = x + ca.mtimes(K, nu)
        x_post = ca.vertcat(x_post[0:3], ca.fmin(ca.fmax(x_post[3:5], lo), hi))
        P_post = P - ca.mtimes(K, ca.mtimes(S, K.T))
        return x_post, _symmetric(P_post)

    def unpack_mem(v):
        return v[0:NZ], ca.reshape(v[NZ : NZ + NZ * NZ], NZ, NZ), v[N_MEM - 1]

    a = ca.SX.sym("a", N_STEP_IN)
    x, P, dfz = unpack_mem(a[0:N_MEM])
    k = N_MEM
    w, dt, q = a[k : k + NW], a[k + NW], a[k + NW + 1 : k + NW + 1 + NZ]
    k = N_PRED_IN
    r_var, z, mask = a[k : k + NY], a[k + NY : k + 2 * NY], a[k + 2 * NY : k + 3 * NY]

    xp, Pp, dfzp = predict(x, P, dfz, w, dt, q)
    pred_out = ca.vertcat(xp, ca.vec(Pp), dfzp)
    pred_fn = ca.Function("ukf_predict", [a[0:N_PRED_IN]], [pred_out])

    b = ca.SX.sym("b", N_UPD_IN)
    xb, Pb = b[0:NZ], ca.reshape(b[NZ : NZ + NZ * NZ], NZ, NZ)
    kb = NZ + NZ * NZ
    xu, Pu = update(xb, Pb, b[kb : kb + NY], b[kb + NY : kb + 2 * NY], b[kb + 2 * NY : kb + 3 * NY])
    upd_fn = ca.Function("ukf_update", [b], [ca.vertcat(xu, ca.vec(Pu))])

    xs, Ps = update(xp, Pp, r_var, z, mask)
    opts = {}
    if settings.jit:
        opts = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"]}}
    step_fn = ca.Function("ukf_step", [a], [ca.vertcat(xs, ca.vec(Ps), dfzp)], opts)
    return UkfFunctions(n_sub, rk4, pred_fn, upd_fn, step_fn)


assert NX == 11  # the layout of full_state follows lapkit.model.STATE_NAMES
