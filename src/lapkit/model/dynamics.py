"""The 11-state single-track model in curvilinear coordinates (paper section II-A), written once.

``x = [r, V, β, ω_r, e, Δφ, dF_z, δ, τ, τ_brake,f, τ_brake,r]`` (paper Eq. 1),
``u = [δ̇, τ̇, τ̇_brake,f, τ̇_brake,r]`` (paper Eq. 2),
``p = [μ_f, μ_r, κ, θ, ψ, dθ/ds, a_y,ff, τ_bb on, load transfer on]``: friction (updated by the
UKF), the track at the current ``s`` and the experiment switches, so one built problem serves
every call.

Differences from the printed equations, each derived in docs/model.md:
- ``ω_r`` is in rad/s: ``ω̇_r = (τ + τ_brake,r − F_xr r_w) / I_w`` (the paper's extra ``r_w``
  factor would make it a surface speed, m/s).
- ``β̇`` uses ``−(F_xr + F_gx) sin β`` (the printed ``−(F_xr − F_gx)`` contradicts the ``V̇``
  row: ``F_gx`` is a body-x force like ``F_xr``).
- ``τ`` is the drive torque at the rear axle (engine torque through the selected gear);
  gears stay outside the model as in the paper.
- Aerodynamic drag and rolling resistance act against the velocity (zero them in the vehicle
  file for the paper's model).
- The front axle has no wheel-speed state: ``F_xf`` follows ``τ_brake,f / r_w`` and derates
  ``F_yf`` through the friction circle (:func:`lapkit.model.tyre.fiala_force_driven`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca

from lapkit.model import brakes, load_transfer, topology, tyre
from lapkit.vehicle.params import VehicleParams

STATE_NAMES: tuple[str, ...] = (
    "yaw_rate_radps",
    "speed_mps",
    "sideslip_rad",
    "rear_wheel_speed_radps",
    "e_m",
    "dphi_rad",
    "dfz_n",
    "steer_rad",
    "drive_torque_nm",
    "brake_torque_front_nm",
    "brake_torque_rear_nm",
)
INPUT_NAMES: tuple[str, ...] = (
    "steer_rate_radps",
    "drive_torque_rate_nmps",
    "brake_torque_rate_front_nmps",
    "brake_torque_rate_rear_nmps",
)
PARAM_NAMES: tuple[str, ...] = (
    "mu_front",
    "mu_rear",
    "curvature_1pm",
    "grade_rad",
    "bank_rad",
    "dgrade_1pm",
    "ay_ff_mps2",
    "tau_bb_on",
    "load_transfer_on",
)
#: Names of :meth:`VehicleModel.outputs`, in order.
OUTPUT_NAMES: tuple[str, ...] = (
    "fx_front_n",
    "fy_front_n",
    "fz_front_n",
    "fx_rear_n",
    "fy_rear_n",
    "fz_rear_n",
    "slip_angle_front_rad",
    "slip_angle_rear_rad",
    "slip_ratio_rear",
    "utilisation_front",
    "utilisation_rear",
    "ax_mps2",
    "ay_mps2",
    "fx_net_n",
    "tau_bb_nm",
    "fgx_n",
    "fgy_n",
    "vertical_accel_mps2",
    "sdot_mps",
)

NX, NU, NP = len(STATE_NAMES), len(INPUT_NAMES), len(PARAM_NAMES)
IX = {name: i for i, name in enumerate(STATE_NAMES)}
IU = {name: i for i, name in enumerate(INPUT_NAMES)}
IP = {name: i for i, name in enumerate(PARAM_NAMES)}

#: Smallest longitudinal speed used in slip ratios and the β equation, m/s.
MIN_SPEED_MPS = 1.0


def default_parameters(vehicle: VehicleParams, **overrides: float) -> list[float]:
    """Parameter vector with the vehicle's nominal friction, a flat straight, switches on."""
    values = {name: 0.0 for name in PARAM_NAMES}
    values.update(mu_front=vehicle.tyres.mu_front, mu_rear=vehicle.tyres.mu_rear,
                  tau_bb_on=1.0, load_transfer_on=1.0)
    for key, value in overrides.items():
        if key not in values:
            raise KeyError(f"unknown model parameter '{key}' (known: {', '.join(PARAM_NAMES)})")
        values[key] = float(value)
    return [values[name] for name in PARAM_NAMES]


@dataclass(frozen=True)
class ForceState:
    """Every intermediate quantity of the model at one (x, p); CasADi expressions."""

    fx_front: Any
    fy_front: Any
    fz_front: Any
    fx_rear: Any
    fy_rear: Any
    fz_rear: Any
    slip_angle_front: Any
    slip_angle_rear: Any
    slip_ratio_rear: Any
    fgx: Any
    fgy: Any
    tau_bb: Any
    fx_net: Any
    resistance: Any
    vertical_accel: Any
    sdot: Any


class VehicleModel:
    """Symbolic model of one vehicle; every consumer (OCP, NMPC, UKF, calibration,
    simulator controller side) builds its functions from here.

    The vehicle's numbers may themselves be CasADi symbols (e.g. for calibration): build a
    :class:`VehicleParams` with symbolic fields via ``vehicle.replace(...)``.
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle

    # -- the physics -----------------------------------------------------------------------
    def progress_rate(self, x, p):
        """``ṡ = V cos Δφ / (1 − κ e)``, m/s (paper Eq. sdot)."""
        return x[IX["speed_mps"]] * ca.cos(x[IX["dphi_rad"]]) / (
            1.0 - p[IP["curvature_1pm"]] * x[IX["e_m"]])

    def forces(self, x, p) -> ForceState:
        """Tyre, gravity, load and yaw-moment terms at state ``x`` and parameters ``p``."""
        v = self.vehicle
        c, t = v.chassis, v.tyres
        g = v.gravity_mps2
        a, b, m = c.cg_to_front_axle_m, c.cg_to_rear_axle_m, c.mass_kg
        r, speed, beta, omega = (x[IX[k]] for k in STATE_NAMES[:4])
        dfz, steer = x[IX["dfz_n"]], x[IX["steer_rad"]]
        tau_bf, tau_br = x[IX["brake_torque_front_nm"]], x[IX["brake_torque_rear_nm"]]
        mu_f, mu_r, kappa, grade, bank, dgrade, ay_ff, bb_on, _ = (p[i] for i in range(NP))

        sdot = self.progress_rate(x, p)
        a_v = topology.vertical_acceleration(kappa, grade, bank, dgrade, sdot)
        fzf_topo, fzr_topo = topology.static_axle_loads(m, a, b, g, grade, bank, a_v)
        fz_front, fz_rear = fzf_topo - dfz, fzr_topo + dfz
        fgx, fgy = topology.gravity_forces(m, g, grade, bank)

        vx = ca.fmax(speed * ca.cos(beta), MIN_SPEED_MPS)
        vy = speed * ca.sin(beta)
        slip_angle_front = ca.atan2(vy + a * r, vx) - steer
        slip_angle_rear = ca.atan2(vy - b * r, vx)
        slip_ratio_rear = (omega * t.radius_m - vx) / vx

        fy_front, fx_front = tyre.fiala_force_driven(
            ca.tan(slip_angle_front), tau_bf / t.radius_m, t.cornering_stiffness_front_npr,
            mu_f * fz_front)
        fy_rear, fx_rear = tyre.fiala_coupled(
            ca.tan(slip_angle_rear), slip_ratio_rear, t.cornering_stiffness_rear_npr,
            mu_r * fz_rear)

        tau_bb = bb_on * brakes.brake_yaw_moment(
            tau_bf, tau_br, steer, ay_ff, c.cg_height_m, c.track_width_front_m,
            c.track_width_rear_m, t.radius_m, g)
        fx_net = load_transfer.net_longitudinal_tyre_force(fx_front, fy_front, fx_rear, steer)
        res = v.resistance
        resistance = (0.5 * res.air_density_kgpm3 * res.drag_area_m2 * speed**2
                      + res.rolling_resistance * (fz_front + fz_rear))
        return ForceState(fx_front, fy_front, fz_front, fx_rear, fy_rear, fz_rear,
                          slip_angle_front, slip_angle_rear, slip_ratio_rear, fgx, fgy, tau_bb,
                          fx_net, resistance, a_v, sdot)

    def time_derivative(self, x, u, p):
        """``ẋ = f(x, u, p)`` (paper Eq. bicycle, with the corrections listed above)."""
        v = self.vehicle
        c, t = v.chassis, v.tyres
        a, b, m = c.cg_to_front_axle_m, c.cg_to_rear_axle_m, c.mass_kg
        f = self.forces(x, p)
        r, speed, beta = x[IX["yaw_rate_radps"]], x[IX["speed_mps"]], x[IX["sideslip_rad"]]
        steer, dphi = x[IX["steer_rad"]], x[IX["dphi_rad"]]
        tau, tau_br = x[IX["drive_torque_nm"]], x[IX["brake_torque_rear_nm"]]
        kappa, e = p[IP["curvature_1pm"]], x[IX["e_m"]]

        r_dot = (a * f.fy_front * ca.cos(steer) + a * f.fx_front * ca.sin(steer)
                 - b * f.fy_rear + f.tau_bb) / c.yaw_inertia_kgm2
        speed_dot = (-f.fy_front * ca.sin(steer - beta) + f.fx_front * ca.cos(steer - beta)
                     + (f.fy_rear + f.fgy) * ca.sin(beta) + (f.fx_rear + f.fgx) * ca.cos(beta)
                     - f.resistance) / m
        beta_dot = (f.fy_front * ca.cos(steer - beta) + f.fx_front * ca.sin(steer - beta)
                    + (f.fy_rear + f.fgy) * ca.cos(beta) - (f.fx_rear + f.fgx) * ca.sin(beta)
                    ) / (m * ca.fmax(speed, MIN_SPEED_MPS)) - r
        omega_dot = (tau + tau_br - f.fx_rear * t.radius_m) / t.rear_axle_inertia_kgm2
        e_dot = speed * ca.sin(dphi)
        dphi_dot = beta_dot + r - kappa * speed * ca.cos(dphi) / (1.0 - kappa * e)
        dfz_dot = load_transfer.load_transfer_rate(
            x[IX["dfz_n"]], f.fx_net, v.load_transfer.k_1ps, c.cg_height_m, c.wheelbase_m,
            p[IP["load_transfer_on"]])
        return ca.vertcat(r_dot, speed_dot, beta_dot, omega_dot, e_dot, dphi_dot, dfz_dot,
                          u[0], u[1], u[2], u[3])

    def spatial_derivative(self, x, u, p):
        """``dx/ds = ẋ / ṡ`` (paper Eq. dx/ds)."""
        return self.time_derivative(x, u, p) / self.progress_rate(x, p)

    def outputs(self, x, p):
        """Quantities for plots and constraints, in the order of :data:`OUTPUT_NAMES`."""
        f = self.forces(x, p)
        m = self.vehicle.chassis.mass_kg
        steer, beta = x[IX["steer_rad"]], x[IX["sideslip_rad"]]
        fx_body = f.fx_front * ca.cos(steer) - f.fy_front * ca.sin(steer) + f.fx_rear
        fy_body = f.fx_front * ca.sin(steer) + f.fy_front * ca.cos(steer) + f.fy_rear
        ax = (fx_body - f.resistance * ca.cos(beta)) / m
        ay = (fy_body - f.resistance * ca.sin(beta)) / m
        util_f = ca.sqrt(f.fx_front**2 + f.fy_front**2) / (p[IP["mu_front"]] * f.fz_front)
        util_r = ca.sqrt(f.fx_rear**2 + f.fy_rear**2) / (p[IP["mu_rear"]] * f.fz_rear)
        return ca.vertcat(f.fx_front, f.fy_front, f.fz_front, f.fx_rear, f.fy_rear, f.fz_rear,
                          f.slip_angle_front, f.slip_angle_rear, f.slip_ratio_rear, util_f,
                          util_r, ax, ay, f.fx_net, f.tau_bb, f.fgx, f.fgy, f.vertical_accel,
                          f.sdot)

    # -- CasADi functions (built once per model) -------------------------------------------
    def symbols(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Fresh ``(x, u, p)`` SX column symbols."""
        return ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", NP)

    @cached_property
    def f_time(self) -> ca.Function:
        """``(x, u, p) -> xdot`` (time domain)."""
        x, u, p = self.symbols()
        return ca.Function("f_time", [x, u, p], [self.time_derivative(x, u, p)],
                           ["x", "u", "p"], ["xdot"])

    @cached_property
    def f_space(self) -> ca.Function:
        """``(x, u, p) -> dx/ds`` (spatial domain)."""
        x, u, p = self.symbols()
        return ca.Function("f_space", [x, u, p], [self.spatial_derivative(x, u, p)],
                           ["x", "u", "p"], ["dxds"])

    @cached_property
    def f_outputs(self) -> ca.Function:
        """``(x, p) -> outputs`` in the order of :data:`OUTPUT_NAMES`."""
        x, _, p = self.symbols()
        return ca.Function("f_outputs", [x, p], [self.outputs(x, p)], ["x", "p"], ["y"])
