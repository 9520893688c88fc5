"""The first-order load-transfer constant k from pitch (paper III-A, Eq. wt_model).

The load moved to the rear axle follows ``d(ΔF_z)/dt = −k (ΔF_z − h/L · m a_x)``, and the
body pitch follows that load (a static pitch gradient G per g of equivalent acceleration).
With ``z`` the lagged acceleration (``z' = k (a_x − z)``, m/s²), the model of the INS pitch
after the road's grade is removed is ``θ − θ_road(s) = G z / g + c``; ``k``, ``G`` and ``c``
are fitted by scipy's least squares with a robust (soft-L1) loss over the braking and
acceleration transients, where ``k`` shows (docs/calibration.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from lapkit.calibrate.fits import ParameterFit, Segment, interval_from_jacobian

G_MPS2 = 9.80665
#: a transient: the filtered a_x changes faster than this, m/s³ (0.5 g/s)
JERK_THRESHOLD_MPS3 = 0.5 * G_MPS2
#: context kept around each transient, s (the lag settles in ≈ 3/k ≈ 1 s)
TRANSIENT_PAD_S = 1.5
K_BOUNDS_1PS = (0.2, 50.0)


@dataclass
class PitchData:
    """One contiguous stretch of valid samples of one session."""

    session: str
    t_s: np.ndarray
    ax_mps2: np.ndarray  #: filtered longitudinal specific force, m/s²
    pitch_rad: np.ndarray  #: INS pitch minus the road's grade, rad (+ nose down)
    weight: np.ndarray  #: 1 inside a transient window, 0 outside


def lagged(ax_mps2: np.ndarray, k_1ps: float, dt_s: float) -> np.ndarray:
    """``z' = k (a_x − z)`` discretised exactly for a piecewise-constant input, from rest at
    the first sample's steady state (z₀ = a_x₀)."""
    e = math.exp(-k_1ps * dt_s)
    z, _ = lfilter([1.0 - e], [1.0, -e], ax_mps2, zi=[e * ax_mps2[0]])
    return z


def settle_s(k_1ps: float) -> float:
    """Time for the lag to forget its initial state (three time constants), s."""
    return 3.0 / k_1ps


def transient_weights(t_s: np.ndarray, ax_mps2: np.ndarray) -> np.ndarray:
    """1 within ``TRANSIENT_PAD_S`` of a sample where |da_x/dt| exceeds the threshold, and
    not in a stretch's first seconds (where the lag's assumed initial state still shows)."""
    jerk = np.abs(np.gradient(ax_mps2, t_s))
    jerk[t_s < t_s[0] + settle_s(K_BOUNDS_1PS[0] * 5.0)] = 0.0
    hot = jerk > JERK_THRESHOLD_MPS3
    if not hot.any():
        return np.zeros_like(t_s)
    dt = float(np.median(np.diff(t_s)))
    pad = round(TRANSIENT_PAD_S / dt)
    kernel = np.ones(2 * pad + 1)
    weight = (np.convolve(hot.astype(float), kernel, mode="same") > 0).astype(float)
    weight[t_s < t_s[0] + settle_s(K_BOUNDS_1PS[0] * 5.0)] = 0.0
    return weight


def runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """The contiguous runs of True in ``mask`` as ``(first, end)`` row indices (end
    exclusive)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask).astype(int), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _windows(data: PitchData) -> list[Segment]:
    """The stretches of ``data`` the fit used (weight > 0), as segments."""
    return [Segment(data.session, float(data.t_s[a]), float(data.t_s[b - 1]))
            for a, b in runs_of(data.weight > 0)]


def fit_load_transfer(stretches: list[PitchData], prior_k_1ps: float
                      ) -> tuple[ParameterFit, ParameterFit]:
    """Fit ``k`` (1/s) and the pitch gradient ``G`` (rad per g) with an offset per stretch.

    Raises ``ValueError`` naming what is missing when the data hold no transient.
    """
    used = [d for d in stretches if d.weight.sum() > 0]
    n = int(sum(d.weight.sum() for d in used))
    if not used or n < 50:
        raise ValueError("no braking or acceleration transient (|da_x/dt| > "
                         f"{JERK_THRESHOLD_MPS3 / G_MPS2:.1f} g/s) with a pitch signal")
    dts = [float(np.median(np.diff(d.t_s))) for d in used]

    def residuals(theta: np.ndarray) -> np.ndarray:
        k, gain = theta[0], theta[1]
        out = []
        for j, (d, dt) in enumerate(zip(used, dts, strict=True)):
            model = gain * lagged(d.ax_mps2, k, dt) / G_MPS2 + theta[2 + j]
            out.append((d.pitch_rad - model)[d.weight > 0])
        return np.concatenate(out)

    # a first guess of the gain and offsets from the steady relation θ ≈ G a_x/g + c
    ax_all = np.concatenate([d.ax_mps2 / G_MPS2 for d in used])
    th_all = np.concatenate([d.pitch_rad for d in used])
    g0 = float(np.polyfit(ax_all, th_all, 1)[0])
    theta0 = np.concatenate([[prior_k_1ps, g0], [float(np.median(d.pitch_rad - g0 *
                                                                d.ax_mps2 / G_MPS2))
                                                 for d in used]])
    scale = max(float(np.std(th_all)), 1e-5)
    lower = np.concatenate([[K_BOUNDS_1PS[0], -np.inf], np.full(len(used), -np.inf)])
    upper = np.concatenate([[K_BOUNDS_1PS[1], np.inf], np.full(len(used), np.inf)])
    sol = least_squares(residuals, theta0, bounds=(lower, upper), loss="soft_l1",
                        f_scale=scale, x_scale="jac")
    res = residuals(sol.x)
    dof = res.size - sol.x.size
    segments = [s for d in used for s in _windows(d)]
    half_k = interval_from_jacobian(sol.jac, res, 0, dof)
    half_g = interval_from_jacobian(sol.jac, res, 1, dof)
    rms = float(np.sqrt(np.mean(res**2)))
    k = float(sol.x[0])
    k_fit = ParameterFit("load_transfer.k_1ps", k, "1/s", prior_k_1ps,
                         (k - half_k, k + half_k), rms, n, segments,
                         note=f"first-order lag of pitch behind a_x over {len(segments)} "
                              "transients; residual RMS in rad of pitch")
    gain = float(sol.x[1])
    g_fit = ParameterFit("pitch_gradient_radpg", gain, "rad/g", math.nan,
                         (gain - half_g, gain + half_g), rms, n, segments,
                         note="static pitch per g of longitudinal acceleration "
                              "(not a vehicle-file parameter)")
    return k_fit, g_fit
