"""Point-mass minimum-time lap: an independent lower bound for the full reference OCP.

A point mass moving on the road surface (docs/model.md section 1 conventions), with lateral
freedom inside the track widths minus a margin (half the body width + a clearance). It shares
the track, widths, friction, powertrain and topology with the 11-state model but none of its
code (it does not import :mod:`lapkit.model`), so the full model's lap time may exceed this
one only by what yaw dynamics, load transfer and tyre slip cost (the project allows < 6 %).

Spatial-domain dynamics, ``' = d/ds``, states ``e`` (offset, left +), ``Δφ`` (course error
of the velocity vs the centreline) and ``V``; controls the tyre accelerations ``a_t`` (along
the velocity) and ``a_n`` (normal to it, left +)::

    ṡ = V cos Δφ / (1 − κ e),    t' = 1/ṡ
    e' = (1 − κ e) tan Δφ
    Δφ' = (a_n + g_n) / (V ṡ) − κ
    V' = (a_t + g_t − ½ρC_dA V²/m − f_rr g) / ṡ

with the in-plane gravity ``(g_x, g_y) = (g sin θ, −g cos θ sin ψ)`` in the road frame,
rotated into the velocity frame: ``g_t = g_x cos Δφ + g_y sin Δφ``,
``g_n = −g_x sin Δφ + g_y cos Δφ``. Limits at every node:

* friction circle ``a_t² + a_n² ≤ (μ_lim μ N)²``, ``N = g cos θ cos ψ + A_v ≥ 0`` with the
  vertical-curvature term ``A_v = (−θ' cos ψ − κ sin ψ cos θ) ṡ²`` (written in ``ṡ``, as in
  docs/model.md);
* traction ``m a_t ≤ τ_max(V / r_w) / r_w`` (powertrain envelope); braking only by friction.

Transcription: trapezoidal collocation on a uniform periodic grid (closed lap), controls
piecewise linear, variables scaled to O(1), IPOPT (MUMPS) through CasADi. Initial guess: a
forward-backward quasi-steady-state (QSS) speed profile on the centreline (written here).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from lapkit.errors import LapkitError
from lapkit.vehicle import PowertrainModel

__all__ = ["PointMassLap", "centreline_qss_speed_mps", "solve_point_mass_lap"]

_SMOOTH_WEIGHT = 1e-6  # on (Δa/g)² per node step, objective normalised to O(1)
_TRACK_FIELDS = (
    "curvature_1pm",
    "grade_rad",
    "bank_rad",
    "dgrade_1pm",
    "width_left_m",
    "width_right_m",
)


@dataclass(frozen=True)
class PointMassLap:
    """Solution of :func:`solve_point_mass_lap` on the periodic grid ``s_m`` (excludes L).

    ``ax_mps2`` / ``ay_mps2`` are the tyre (contact) accelerations along and normal (left +)
    to the velocity, i.e. what the friction circle limits; gravity and drag are not included.
    ``dphi_rad`` is the course error of the velocity vs the centreline.
    """

    lap_time_s: float
    s_m: np.ndarray
    speed_mps: np.ndarray
    e_m: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    status: str
    iterations: int
    wall_time_s: float
    dphi_rad: np.ndarray


@dataclass(frozen=True)
class _Road:
    """Track quantities sampled at the grid nodes."""

    s_m: np.ndarray
    kappa_1pm: np.ndarray
    theta_rad: np.ndarray
    psi_rad: np.ndarray
    dtheta_1pm: np.ndarray
    e_min_m: np.ndarray
    e_max_m: np.ndarray
    ds_m: float


def _sample_road(track, ds_m: float, margin_m: float) -> _Road:
    if not track.closed:
        raise LapkitError(f"point-mass lap needs a closed track, {track.name!r} is open")
    if not (ds_m > 0.0 and math.isfinite(ds_m)):
        raise LapkitError(f"grid step ds_m must be positive, got {ds_m}")
    n = max(round(track.length_m / ds_m), 16)
    h = track.length_m / n
    s = np.arange(n) * h
    kappa, theta, psi, dtheta, wl, wr = (
        np.asarray(a, dtype=float) for a in track.at(s, *_TRACK_FIELDS)
    )
    e_max, e_min = wl - margin_m, -(wr - margin_m)
    narrow = e_max < e_min
    if np.any(narrow):
        k = int(np.argmax(narrow))
        raise LapkitError(
            f"track {track.name!r} narrower than the car plus clearance at s = {s[k]:.1f} m "
            f"(width {wl[k] + wr[k]:.2f} m < {2 * margin_m:.2f} m)"
        )
    return _Road(s, kappa, theta, psi, dtheta, e_min, e_max, h)


def centreline_qss_speed_mps(track, vehicle, *, mu_limit: float = 0.95, mu=None, ds_m=3.0):
    """Forward-backward QSS speed of the point mass on the centreline, ``(s_m, V_mps)``.

    Cornering limit from ``|κV² − g_y| ≤ μ_eff (g cos θ cos ψ + c V²)``,
    ``c = −θ' cos ψ − κ sin ψ cos θ`` (linear in ``V²``); the forward pass accelerates with
    ``min(traction, friction left)``, the backward pass brakes with the friction left, both
    with grade, drag and rolling resistance; periodic by starting at the slowest corner.
    """
    road = _sample_road(track, ds_m, 0.0)
    return road.s_m, _qss(road, vehicle, _mu_eff(vehicle, mu_limit, mu))


def _mu_eff(vehicle, mu_limit: float, mu: float | None) -> float:
    base = 0.5 * (vehicle.tyres.mu_front + vehicle.tyres.mu_rear) if mu is None else float(mu)
    return float(mu_limit) * base


def _qss(road: _Road, vehicle, mu_eff: float) -> np.ndarray:
    g = vehicle.gravity_mps2
    m = vehicle.chassis.mass_kg
    r_w = vehicle.tyres.radius_m
    res = vehicle.resistance
    k_drag = 0.5 * res.air_density_kgpm3 * res.drag_area_m2 / m
    pt = PowertrainModel(vehicle.powertrain)
    v_cap = pt.top_wheel_speed_radps() * r_w
    kap, th, ps = road.kappa_1pm, road.theta_rad, road.psi_rad
    gx = g * np.sin(th)
    gy = -g * np.cos(th) * np.sin(ps)
    n0 = g * np.cos(th) * np.cos(ps)
    c = -road.dtheta_1pm * np.cos(ps) - kap * np.sin(ps) * np.cos(th)
    # |κu − g_y| ≤ μ(n0 + c u), u = V²: two half-lines in u.
    u_max = np.full(kap.shape, v_cap**2)
    for coef, rhs in ((kap - mu_eff * c, mu_eff * n0 + gy), (-kap - mu_eff * c, mu_eff * n0 - gy)):
        pos = coef > 1e-12
        u_max[pos] = np.minimum(u_max[pos], np.maximum(rhs[pos], 1.0) / coef[pos])
    u_max = np.maximum(u_max, 1.0)

    def friction_left(u: np.ndarray, k: int) -> float:
        normal = max(n0[k] + c[k] * u, 0.0)
        a_n = kap[k] * u - gy[k]
        return math.sqrt(max((mu_eff * normal) ** 2 - a_n**2, 0.0))

    n = len(kap)
    h = road.ds_m
    k0 = int(np.argmin(u_max))
    order = (np.arange(n + 1) + k0) % n
    u = u_max.copy()
    for i in range(n):  # forward: dV²/ds = 2 (a_t + g_x − drag − roll)
        k, k1 = order[i], order[i + 1]
        v = math.sqrt(u[k])
        drive = float(pt.max_drive_torque_nm(np.array([v / r_w]))[0]) / r_w / m
        a = min(drive, friction_left(u[k], k)) + gx[k] - k_drag * u[k] - res.rolling_resistance * g
        u[k1] = min(u[k1], max(u[k] + 2.0 * h * a, 1.0))
    for i in range(n, 0, -1):  # backward: braking with the friction left
        k1, k = order[i], order[i - 1]
        decel = friction_left(u[k1], k1) - gx[k1] + k_drag * u[k1] + res.rolling_resistance * g
        u[k] = min(u[k], max(u[k1] + 2.0 * h * decel, 1.0))
    return np.sqrt(u)


def solve_point_mass_lap(
    track,
    vehicle,
    *,
    mu_limit: float = 0.95,
    mu: float | None = None,
    ds_m: float = 3.0,
    edge_clearance_m: float = 0.2,
) -> PointMassLap:
    """Minimum-time periodic lap of a point mass on ``track`` (a closed ``lapkit.track.Track``).

    ``mu`` defaults to the mean of the front and rear friction; the friction circle radius is
    ``mu_limit·mu·N``. The lateral offset stays within the widths minus half the body width and
    ``edge_clearance_m``. Raises :class:`~lapkit.errors.LapkitError` with IPOPT's status if the
    solve fails.
    """
    t_start = time.perf_counter()
    g = float(vehicle.gravity_mps2)
    m = float(vehicle.chassis.mass_kg)
    r_w = float(vehicle.tyres.radius_m)
    res = vehicle.resistance
    k_drag = 0.5 * res.air_density_kgpm3 * res.drag_area_m2 / m
    a_roll = res.rolling_resistance * g
    mu_eff = _mu_eff(vehicle, mu_limit, mu)
    margin = 0.5 * vehicle.chassis.body_width_m + edge_clearance_m
    road = _sample_road(track, ds_m, margin)
    pt = PowertrainModel(vehicle.powertrain)
    tau_max = pt.max_drive_torque_function
    v_cap = pt.top_wheel_speed_radps() * r_w
    n, h = len(road.s_m), road.ds_m

    # ---- initial guess: centreline QSS
    v0 = _qss(road, vehicle, mu_eff)
    v0 = np.minimum(v0, 0.98 * v_cap)
    kap, th, ps, dth = road.kappa_1pm, road.theta_rad, road.psi_rad, road.dtheta_1pm
    gx0, gy0 = g * np.sin(th), -g * np.cos(th) * np.sin(ps)
    dv_ds = (np.roll(v0, -1) - np.roll(v0, 1)) / (2.0 * h)
    at0 = v0 * dv_ds - gx0 + k_drag * v0**2 + a_roll
    an0 = kap * v0**2 - gy0
    e0 = np.clip(0.0, road.e_min_m, road.e_max_m)

    # ---- scaling: physical = scale * decision variable
    e_scale = max(float(np.max(np.maximum(road.e_max_m, -road.e_min_m))), 0.5)
    scale = np.array([e_scale, 0.1, max(float(np.mean(v0)), 5.0), g, g])
    w = ca.SX.sym("w", 5, n)
    x = ca.diag(ca.DM(scale)) @ w  # rows: e, Δφ, V, a_t, a_n
    e, dphi, v, a_t, a_n = (x[i, :] for i in range(5))
    kap_d, th_d, ps_d, dth_d = (ca.DM(a).T for a in (kap, th, ps, dth))

    one_me = 1.0 - kap_d * e
    sdot = v * ca.cos(dphi) / one_me
    t_s = 1.0 / sdot  # dt/ds
    gx = g * ca.sin(th_d)
    gy = -g * ca.cos(th_d) * ca.sin(ps_d)
    g_t = gx * ca.cos(dphi) + gy * ca.sin(dphi)
    g_n = -gx * ca.sin(dphi) + gy * ca.cos(dphi)
    f = ca.vertcat(
        one_me * ca.tan(dphi),
        (a_n + g_n) / (v * sdot) - kap_d,
        (a_t + g_t - k_drag * v**2 - a_roll) * t_s,
    )
    a_v = (-dth_d * ca.cos(ps_d) - kap_d * ca.sin(ps_d) * ca.cos(th_d)) * sdot**2
    normal = g * ca.cos(th_d) * ca.cos(ps_d) + a_v

    nxt = ca.horzcat(x[:3, 1:], x[:3, 0])
    f_nxt = ca.horzcat(f[:, 1:], f[:, 0])
    defect = (nxt - x[:3, :] - 0.5 * h * (f + f_nxt)) / ca.DM(scale[:3])
    friction = (a_t**2 + a_n**2 - (mu_eff * normal) ** 2) / g**2
    drive_limit = tau_max.map(n)(v / r_w) / (r_w * m)
    drive = (a_t - drive_limit) / g
    g_all = ca.vec(ca.vertcat(defect, friction, drive, normal / g))
    lbg = np.tile([0.0, 0.0, 0.0, -np.inf, -np.inf, 0.0], n)
    ubg = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, np.inf], n)

    t_guess = float(h * np.sum(1.0 / v0))
    # Trapezoidal collocation leaves an alternating (+c, −c) control mode that changes no
    # interval integral; a tiny penalty on control steps removes it (lap-time bias < 1e-5).
    u_scaled = w[3:, :]
    du = ca.horzcat(u_scaled[:, 1:], u_scaled[:, 0]) - u_scaled
    objective = h * ca.sum2(t_s) / t_guess + _SMOOTH_WEIGHT * ca.sumsqr(du)
    a_box = 3.0 * mu_eff * g
    lb = np.vstack(
        [road.e_min_m, np.full(n, -1.0), np.full(n, 1.0), np.full(n, -a_box), np.full(n, -a_box)]
    )
    ub = np.vstack(
        [road.e_max_m, np.full(n, 1.0), np.full(n, v_cap), np.full(n, a_box), np.full(n, a_box)]
    )
    x0 = np.vstack([np.broadcast_to(e0, (n,)), np.zeros(n), v0, at0, an0])

    def to_w(a: np.ndarray) -> np.ndarray:  # physical 5 x n -> scaled, column-major vec
        return (a / scale[:, None]).T.ravel()

    nlp = {"x": ca.vec(w), "f": objective, "g": g_all}
    opts = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.linear_solver": "mumps",
        "ipopt.tol": 1e-8,
        "ipopt.constr_viol_tol": 1e-9,
        "ipopt.max_iter": 3000,
        "ipopt.mu_strategy": "adaptive",
    }
    solver = ca.nlpsol("point_mass_lap", "ipopt", nlp, opts)
    sol = solver(x0=to_w(x0), lbx=to_w(lb), ubx=to_w(ub), lbg=lbg, ubg=ubg)
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    if not stats.get("success", False):
        raise LapkitError(
            f"point-mass lap on {track.name!r} failed: IPOPT status {status} "
            f"after {stats.get('iter_count', '?')} iterations"
        )
    xs = np.asarray(sol["x"]).reshape(n, 5).T * scale[:, None]
    e_s, dphi_s, v_s, at_s, an_s = xs
    lap_time = float(h * np.sum((1.0 - kap * e_s) / (v_s * np.cos(dphi_s))))
    return PointMassLap(
        lap_time_s=lap_time,
        s_m=road.s_m.copy(),
        speed_mps=v_s,
        e_m=e_s,
        ax_mps2=at_s,
        ay_mps2=an_s,
        status=status,
        iterations=int(stats.get("iter_count", -1)),
        wall_time_s=time.perf_counter() - t_start,
        dphi_rad=dphi_s,
    )
