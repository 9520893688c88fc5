"""Cornering stiffness and friction per axle from the logged motion (paper II-B).

The axle lateral forces come from the lateral acceleration and the yaw acceleration with the
geometry (the model's yaw balance ``I_z ṙ = a F_yf' − b F_yr + τ_bb``, with
``F_yf' = F_yf cos δ + F_xf sin δ`` the front force across the body):

    F_yf' = (b m a_y + I_z ṙ − τ_bb) / L,     F_yr = (a m a_y − I_z ṙ + τ_bb) / L.

Slip angles, slip ratio, normal loads (with the load transfer of the fitted ``k``) and τ_bb
are the model's own outputs at the logged state (``lapkit.model``, nothing restated here);
the tyre curve is the model's Fiala (``lapkit.model.tyre``) with ``C`` and ``μ`` free. Each
axle's ``(C, μ)`` is fitted by scipy's least squares with a soft-L1 loss. Friction is
identified only where the axle nears saturation; otherwise the data give a lower bound,
the largest force coefficient ``|F|/F_z`` seen (docs/calibration.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt

from lapkit.calibrate.fits import ParameterFit, Segment, interval_from_jacobian
from lapkit.calibrate.load_transfer import G_MPS2, lagged
from lapkit.calibrate.signals import stretches, valid_rows
from lapkit.model import tyre
from lapkit.model.dynamics import IX, NX, STATE_NAMES
from lapkit.model.numeric import NumericModel

#: cornering: |a_y| above this, m/s² (0.3 g); the fit needs CORNERING_MIN_S of it
CORNERING_MPS2 = 0.3 * G_MPS2
CORNERING_MIN_S = 3.0
#: utilisation at which an axle counts as near saturation (issue 15: 90 % of the circle)
SATURATION_SHARE = 0.9
#: samples near saturation needed before friction counts as identified
SATURATED_MIN_SAMPLES = 30
#: the cornering stiffness is identified only with samples below this share of the friction
#: circle (off the plateau, where the curve's shape depends on C), at least LINEAR_MIN_SAMPLES
#: of them: a short lap whose near-pure-slip samples are all saturated says so instead of
#: returning a stiffness the plateau cannot see (measured: +35 % on a 900 m lap)
LINEAR_SHARE = 0.85
LINEAR_MIN_SAMPLES = 20
#: the lateral curve is fitted where the longitudinal force is small on both axles: rear
#: |κ| below this, front brake force below this share of the axle load. Measured: with every
#: cornering sample the wheel-speed slip ratio (median |κ| 0.035 on the two-lap sample log)
#: biases the rear C by +16 % and μ_f by −0.04; at |κ| < 0.01 a steer ramp's saturated
#: samples (where the drive holding speed gives κ up to 0.04) are lost and μ is not
#: identified; at 0.02 both the laps and the ramps are within 7 % and 0.02 (docs/calibration.md)
MAX_REAR_SLIP_RATIO = 0.02
MAX_FRONT_FX_SHARE = 0.02


@dataclass
class AxleData:
    """Per sample: what the model says of the axle (slip, load, longitudinal force) and the
    measured lateral force across the body."""

    tan_alpha: np.ndarray
    slip_ratio: np.ndarray  #: rear only (front: 0, its F_x is the brake demand)
    fx_demand_n: np.ndarray  #: front only
    fz_n: np.ndarray
    steer_rad: np.ndarray  #: front only (projection of F_y, F_x across the body)
    fy_body_n: np.ndarray
    segments: list[Segment]


@lru_cache(maxsize=4)
def _axle_function(front: bool, n: int) -> ca.Function:
    """``F_y' (tanα, κ or F_x demand, δ, F_z, C, μ)``, mapped over ``n`` samples: the
    model's tyre (front: force-driven, rear: coupled slip) across the body."""
    ta, second, steer, fz, c, mu = (ca.SX.sym(n_) for n_ in ("ta", "k", "d", "fz", "c", "mu"))
    if front:
        fy, fx = tyre.fiala_force_driven(ta, second, c, mu * fz)
        out = fy * ca.cos(steer) + fx * ca.sin(steer)
    else:
        out, _ = tyre.fiala_coupled(ta, second, c, mu * fz)
    fn = ca.Function("axle_fy", [ta, second, steer, fz, c, mu], [out])
    return fn.map(n, "serial")


def axle_force(front: bool, data: AxleData, c_npr: float, mu: float) -> np.ndarray:
    n = data.fz_n.size
    second = data.fx_demand_n if front else data.slip_ratio
    out = _axle_function(front, n)(data.tan_alpha, second, data.steer_rad, data.fz_n,
                                   c_npr, mu)
    return np.asarray(out).ravel()


def axle_data(label: str, session, vehicle, k_1ps: float, drag_corrected_ax) -> tuple[
        AxleData, AxleData, float]:
    """Both axles' samples from one session (cornering stretches only) and the seconds of
    cornering found."""
    from lapkit.replay.adapter import signals_from_session
    from lapkit.road import RoadSampler

    tab = session.table
    t = tab["t_s"].to_numpy(float)
    dt = float(np.median(np.diff(t)))
    sig = signals_from_session(session, source=label)
    cutoff = float(session.meta.get("cutoff_hz", 9.0))
    ay = tab["ay_filt_mps2"].to_numpy(float)
    r = sig.yaw_rate_radps
    mask = valid_rows(tab) & np.isfinite(ay) & np.isfinite(r) & np.all(np.isfinite(
        np.column_stack([sig.feedback["steer_rad"], sig.speed_mps, sig.sideslip_rad])), 1)
    cornering = mask & (np.abs(ay) > CORNERING_MPS2)
    seconds = float(cornering.sum() * dt)
    c = vehicle.chassis
    m, a, b, L, h = c.mass_kg, c.cg_to_front_axle_m, c.cg_to_rear_axle_m, c.wheelbase_m, \
        c.cg_height_m
    sos = butter(4, cutoff, fs=1.0 / dt, output="sos")
    rows_all, x_all, meas_f, meas_r, segs = [], [], [], [], []
    for rows in stretches(mask, t):
        keep = cornering[rows]
        if keep.sum() < 10:
            continue
        r_f = sosfiltfilt(sos, r[rows]) if rows.size > 30 else r[rows]
        r_dot = np.gradient(r_f, t[rows])
        ax = drag_corrected_ax(rows)
        dfz = h / L * m * lagged(ax, k_1ps, dt)
        x = np.zeros((rows.size, NX))
        fb = sig.feedback
        values = {"yaw_rate_radps": r[rows], "speed_mps": sig.speed_mps[rows],
                  "sideslip_rad": sig.sideslip_rad[rows],
                  "rear_wheel_speed_radps": 0.5 * (sig.omega_rl_radps[rows]
                                                   + sig.omega_rr_radps[rows]),
                  "e_m": sig.e_m[rows], "dphi_rad": sig.dphi_rad[rows], "dfz_n": dfz,
                  "steer_rad": fb["steer_rad"][rows],
                  "drive_torque_nm": np.nan_to_num(fb["drive_torque_nm"][rows]),
                  "brake_torque_front_nm": np.nan_to_num(fb["brake_torque_front_nm"][rows]),
                  "brake_torque_rear_nm": np.nan_to_num(fb["brake_torque_rear_nm"][rows])}
        for name in STATE_NAMES:
            x[:, IX[name]] = values[name]
        sel = np.flatnonzero(keep)
        rows_all.append(rows[sel])
        x_all.append(x[sel])
        meas_f.append(b * m * ay[rows][sel] + c.yaw_inertia_kgm2 * r_dot[sel])
        meas_r.append(a * m * ay[rows][sel] - c.yaw_inertia_kgm2 * r_dot[sel])
        segs.append(Segment(label, float(t[rows[0]]), float(t[rows[-1]])))
    if not rows_all:
        empty = AxleData(*(np.zeros(0) for _ in range(6)), segments=[])
        return empty, empty, seconds
    rows = np.concatenate(rows_all)
    x = np.vstack(x_all)
    road = (session.track.road_sampler() if getattr(session.track, "flat", False)
            else RoadSampler(session.track))  # a flat plane: zero curvature, grade and bank
    s = np.mod(np.nan_to_num(sig.s_m[rows]), session.track.length_m)
    p = road.model_parameters(s, mu_front=1.0, mu_rear=1.0)
    out = NumericModel(vehicle).output_dict(x, p)
    tau_bb = out["tau_bb_nm"]
    fy_f = (np.concatenate(meas_f) - tau_bb) / L
    fy_r = (np.concatenate(meas_r) + tau_bb) / L
    steer = x[:, IX["steer_rad"]]
    fx_front = x[:, IX["brake_torque_front_nm"]] / vehicle.tyres.radius_m
    # both axles near pure lateral slip: the yaw balance splits the force between them, so a
    # sample with either axle in combined slip misleads both
    f_ok = r_ok = (np.abs(fx_front) < MAX_FRONT_FX_SHARE * out["fz_front_n"]) & (
        np.abs(out["slip_ratio_rear"]) < MAX_REAR_SLIP_RATIO)
    front = AxleData(np.tan(out["slip_angle_front_rad"])[f_ok], np.zeros(f_ok.sum()),
                     fx_front[f_ok], out["fz_front_n"][f_ok], steer[f_ok], fy_f[f_ok], segs)
    rear = AxleData(np.tan(out["slip_angle_rear_rad"])[r_ok], out["slip_ratio_rear"][r_ok],
                    np.zeros(r_ok.sum()), out["fz_rear_n"][r_ok], np.zeros(r_ok.sum()),
                    fy_r[r_ok], segs)
    return front, rear, seconds


def merge(parts: list[AxleData]) -> AxleData:
    fields = ("tan_alpha", "slip_ratio", "fx_demand_n", "fz_n", "steer_rad", "fy_body_n")
    return AxleData(*(np.concatenate([getattr(p, f) for p in parts]) for f in fields),
                    segments=[s for p in parts for s in p.segments])


def fit_axle(front: bool, data: AxleData, prior_c: float, prior_mu: float
             ) -> tuple[ParameterFit, ParameterFit, dict]:
    """``(C, μ)`` of one axle; μ unidentified (a lower bound) below saturation."""
    axle = "front" if front else "rear"
    scale_c = prior_c

    def residuals(theta):
        return (axle_force(front, data, theta[0] * scale_c, theta[1]) - data.fy_body_n) \
            / (data.fz_n.mean())

    sol = least_squares(residuals, [1.0, prior_mu], bounds=([0.2, 0.2], [5.0, 3.0]),
                        loss="soft_l1", f_scale=0.05)
    res = residuals(sol.x)
    dof = res.size - 2
    c_val, mu_val = float(sol.x[0] * scale_c), float(sol.x[1])
    half_c = interval_from_jacobian(sol.jac, res, 0, dof) * scale_c
    half_mu = interval_from_jacobian(sol.jac, res, 1, dof)
    rms_n = float(np.sqrt(np.mean(res**2)) * data.fz_n.mean())
    # how near saturation the data went: the fitted utilisation |F|/(μ F_z), lateral only
    coeff = np.abs(data.fy_body_n) / data.fz_n
    utilisation = coeff / mu_val
    near = int(np.count_nonzero(utilisation >= SATURATION_SHARE))
    linear = int(np.count_nonzero(utilisation <= LINEAR_SHARE))
    if linear >= LINEAR_MIN_SAMPLES and half_c > 0.0:
        c_fit = ParameterFit(f"tyres.cornering_stiffness_{axle}_npr", c_val, "N/rad", prior_c,
                             (c_val - half_c, c_val + half_c), rms_n, data.fz_n.size,
                             data.segments, note=f"{axle} axle Fiala fit, {linear} samples "
                             f"below {LINEAR_SHARE:.0%} of the circle; residual RMS in N")
    else:
        c_fit = ParameterFit(f"tyres.cornering_stiffness_{axle}_npr", None, "N/rad", prior_c,
                             None, rms_n, data.fz_n.size, data.segments, identified=False,
                             note=f"not identified: {linear} samples of the {axle} axle below "
                                  f"{LINEAR_SHARE:.0%} of its friction circle in near-pure "
                                  f"slip (needs {LINEAR_MIN_SAMPLES}): the curve below "
                                  "saturation is unseen")
    lower = float(np.percentile(coeff, 99.5))
    if near >= SATURATED_MIN_SAMPLES:
        mu_fit = ParameterFit(f"tyres.mu_{axle}", mu_val, "-", prior_mu,
                              (mu_val - half_mu, mu_val + half_mu), rms_n, data.fz_n.size,
                              data.segments, note=f"{near} samples at ≥ "
                              f"{SATURATION_SHARE:.0%} of the friction circle")
    else:
        mu_fit = ParameterFit(f"tyres.mu_{axle}", None, "-", prior_mu, None, rms_n,
                              data.fz_n.size, data.segments, identified=False, bound=lower,
                              bound_kind="lower",
                              note=f"not identified: the {axle} axle used at most "
                                   f"{np.max(utilisation, initial=0):.0%} of the fitted "
                                   f"circle ({near} samples ≥ {SATURATION_SHARE:.0%}); the "
                                   f"data say μ ≥ {lower:.3f} (99.5th percentile of |F_y|/F_z)")
    curve = {"tan_alpha": data.tan_alpha, "fy_over_fz": data.fy_body_n / data.fz_n,
             "c": c_val, "mu": mu_val, "fz_mean_n": float(data.fz_n.mean())}
    return c_fit, mu_fit, curve
