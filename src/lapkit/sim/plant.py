"""The simulator's plant: a four-wheel model deliberately richer than the controller's.

What it adds to the 11-state single-track model of :mod:`lapkit.model` (docs/simulator.md §1):

- four wheels, each with its own speed state, slip angle and slip ratio, and the coupled-slip
  Fiala tyre of :func:`lapkit.model.tyre.fiala_coupled` (per-wheel cornering stiffness
  proportional to the wheel's share of the axle load, ``C_i = C_axle F_z,i / F_z,axle``, so
  both wheels of an axle saturate at the same slip; per-wheel friction = the axle's true
  friction at the car's ``s``);
- per-wheel normal loads: longitudinal transfer through a **second-order pitch mode**
  (``d̈ + 2ζω_n ḋ + ω_n² d = ω_n² h/L F_xnet``; its mean delay ``2ζ/ω_n`` is set to the
  vehicle's ``1/k``, so the best first-order fit is ``k`` ≈ 3.01 s⁻¹) plus **steady lateral
  transfer** ``ΔF_z,axle = λ_axle h ΣF_y / t_axle`` with ``ΣF_y ≈ m r v_x − F_gy``
  (roll-stiffness share ``λ_f = b/L`` by default, which makes the chassis layer's lateral brake
  split exactly proportional to the wheel loads in steady cornering);
- per-wheel brake torques from :func:`lapkit.model.brakes.wheel_brake_torques`, an idealised
  continuous ABS/traction control on each wheel's slip ratio, brakes that cannot reverse a
  stopped wheel;
- an open differential (each rear wheel gets half the axle drive torque), gears and the engine
  envelope applied by the low-level layer (:mod:`lapkit.sim.lowlevel`);
- first-order actuator lags with rate limits; road grade, bank and vertical curvature of the
  track; yaw relative to the centreline (not course) and body velocities ``(v_x, v_y)``.

Written in CasADi and integrated by an L-stable two-stage SDIRK (the same tableau as
:mod:`lapkit.model.integrate`) with a fixed number of Newton iterations per stage; the wheel
modes have time constants of 0.5–3 ms, far below the 2 ms step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from lapkit.model import brakes, topology, tyre
from lapkit.model.integrate import sdirk2_step
from lapkit.vehicle.params import VehicleParams

PLANT_STATE_NAMES: tuple[str, ...] = (
    "vx_mps", "vy_mps", "yaw_rate_radps", "s_m", "e_m", "dpsi_rad",
    "omega_fl_radps", "omega_fr_radps", "omega_rl_radps", "omega_rr_radps",
    "dfz_n", "dfz_rate_nps",
    "steer_rad", "drive_torque_nm", "brake_torque_front_nm", "brake_torque_rear_nm",
)
PLANT_PARAM_NAMES: tuple[str, ...] = (
    "mu_front", "mu_rear", "curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm",
    "ay_ff_mps2", "steer_cmd_rad", "drive_torque_cmd_nm", "brake_torque_front_cmd_nm",
    "brake_torque_rear_cmd_nm",
)
PLANT_OUTPUT_NAMES: tuple[str, ...] = (
    "fz_fl_n", "fz_fr_n", "fz_rl_n", "fz_rr_n",
    "fx_fl_n", "fx_fr_n", "fx_rl_n", "fx_rr_n",  # wheel frame
    "fy_fl_n", "fy_fr_n", "fy_rl_n", "fy_rr_n",  # wheel frame
    "slip_ratio_fl", "slip_ratio_fr", "slip_ratio_rl", "slip_ratio_rr",
    "slip_angle_fl_rad", "slip_angle_fr_rad", "slip_angle_rl_rad", "slip_angle_rr_rad",
    "brake_torque_fl_nm", "brake_torque_fr_nm", "brake_torque_rl_nm", "brake_torque_rr_nm",
    "ax_mps2", "ay_mps2",  # kinematic body acceleration (what an INS reports), road plane
    "ax_tyre_mps2", "ay_tyre_mps2",  # tyre forces / m, body frame (the friction being used)
    "fx_net_n", "sdot_mps", "utilisation_front", "utilisation_rear",
    "drive_torque_rl_nm", "drive_torque_rr_nm",  # after traction control (open differential)
)
NPX, NPP = len(PLANT_STATE_NAMES), len(PLANT_PARAM_NAMES)
PX = {n: i for i, n in enumerate(PLANT_STATE_NAMES)}
PP = {n: i for i, n in enumerate(PLANT_PARAM_NAMES)}
PO = {n: i for i, n in enumerate(PLANT_OUTPUT_NAMES)}
WHEELS = ("fl", "fr", "rl", "rr")

MIN_SPEED_MPS = 1.0


@dataclass(frozen=True)
class PlantSettings:
    """Figures of the plant that the vehicle file does not hold (each an estimate)."""

    #: Pitch-mode natural frequency, Hz (body pitch of a GT car: 1.2–1.8 Hz).
    pitch_frequency_hz: float = 1.5
    #: Effective first-order rate of the pitch mode, 1/s; None = the vehicle's ``k``.
    load_transfer_k_1ps: float | None = None
    #: Static pitch gradient, rad per g of longitudinal acceleration (logged pitch angle).
    pitch_gradient_radpg: float = math.radians(1.5)
    #: Front share of the lateral load transfer; None = b/L (static front weight share).
    roll_front_share: float | None = None
    #: Per-wheel cornering stiffness proportional to the wheel's share of its axle's load,
    #: ``C_i = C_axle F_z,i / F_z,axle`` (the "cornering coefficient" tyre, first-order load
    #: sensitivity; the axle's total stays ``C_axle``). False: ``C_axle / 2`` per wheel.
    load_proportional_stiffness: bool = True
    #: One front wheel's spin inertia, kg m² (rear: half the vehicle's rear-axle inertia).
    front_wheel_inertia_kgm2: float = 1.2
    #: Actuator lags (first order), s.
    steer_lag_s: float = 0.03
    drive_lag_s: float = 0.05
    brake_lag_s: float = 0.03
    #: ABS / traction control: torque faded out between these |slip ratios|.
    slip_control_start: float = 0.10
    slip_control_full: float = 0.20
    #: Integration step and Newton iterations per SDIRK stage.
    dt_s: float = 0.002
    newton_iterations: int = 4

    def zeta(self, k_1ps: float) -> float:
        """Damping ratio that puts the mode's mean delay ``2ζ/ω_n`` at ``1/k``."""
        wn = 2.0 * math.pi * self.pitch_frequency_hz
        return wn / (2.0 * k_1ps)


class Plant:
    """The four-wheel plant of one vehicle: CasADi ``f(x, p)``, outputs, SDIRK2 step."""

    def __init__(self, vehicle: VehicleParams, settings: PlantSettings | None = None) -> None:
        self.vehicle = vehicle
        self.settings = settings or PlantSettings()
        c = vehicle.chassis
        self.k_1ps = float(self.settings.load_transfer_k_1ps or vehicle.load_transfer.k_1ps)
        self.wn = 2.0 * math.pi * self.settings.pitch_frequency_hz
        self.zeta = self.settings.zeta(self.k_1ps)
        self.roll_front = (self.settings.roll_front_share
                           if self.settings.roll_front_share is not None
                           else c.cg_to_rear_axle_m / c.wheelbase_m)
        a, b = c.cg_to_front_axle_m, c.cg_to_rear_axle_m
        tf, tr = c.track_width_front_m, c.track_width_rear_m
        #: wheel positions (x forward, y left) from the CG, FL FR RL RR
        self.wheel_xy = ((a, tf / 2), (a, -tf / 2), (-b, tr / 2), (-b, -tr / 2))
        iw_r = vehicle.tyres.rear_axle_inertia_kgm2 / 2.0
        iw_f = self.settings.front_wheel_inertia_kgm2
        self.wheel_inertia = (iw_f, iw_f, iw_r, iw_r)

    # -- physics ---------------------------------------------------------------------------
    def _forces(self, x, p):
        v, st = self.vehicle, self.settings
        c, t = v.chassis, v.tyres
        g, m = v.gravity_mps2, c.mass_kg
        a, b, _L, h = c.cg_to_front_axle_m, c.cg_to_rear_axle_m, c.wheelbase_m, c.cg_height_m
        vx, vy, r = x[PX["vx_mps"]], x[PX["vy_mps"]], x[PX["yaw_rate_radps"]]
        e, dpsi = x[PX["e_m"]], x[PX["dpsi_rad"]]
        omega = [x[PX[f"omega_{w}_radps"]] for w in WHEELS]
        dfz, steer = x[PX["dfz_n"]], x[PX["steer_rad"]]
        tau, tau_bf, tau_br = (x[PX["drive_torque_nm"]], x[PX["brake_torque_front_nm"]],
                               x[PX["brake_torque_rear_nm"]])
        mu_f, mu_r, kappa, grade, bank, dgrade, ay_ff = (p[i] for i in range(7))

        sdot = (vx * ca.cos(dpsi) - vy * ca.sin(dpsi)) / (1.0 - kappa * e)
        a_v = topology.vertical_acceleration(kappa, grade, bank, dgrade, sdot)
        fzf_axle, fzr_axle = topology.static_axle_loads(m, a, b, g, grade, bank, a_v)
        fgx_r, fgy_r = topology.gravity_forces(m, g, grade, bank)
        fgx = fgx_r * ca.cos(dpsi) + fgy_r * ca.sin(dpsi)
        fgy = -fgx_r * ca.sin(dpsi) + fgy_r * ca.cos(dpsi)
        # steady lateral transfer from the steady lateral balance Σ F_y,tyre = m r v_x − F_gy
        fy_sum = m * r * vx - fgy
        d_f = self.roll_front * h * fy_sum / c.track_width_front_m
        d_r = (1.0 - self.roll_front) * h * fy_sum / c.track_width_rear_m
        fz_raw = (0.5 * (fzf_axle - dfz) - d_f, 0.5 * (fzf_axle - dfz) + d_f,
                  0.5 * (fzr_axle + dfz) - d_r, 0.5 * (fzr_axle + dfz) + d_r)
        floor = 100.0
        fz = [0.5 * (z + ca.sqrt(z * z + floor * floor)) for z in fz_raw]  # smooth max(z, 0)

        wheel_brakes = brakes.wheel_brake_torques(tau_bf, tau_br, ay_ff, h,
                                                  c.track_width_front_m,
                                                  c.track_width_rear_m, g)
        drive = (0.0, 0.0, 0.5 * tau, 0.5 * tau)  # open differential
        mus = (mu_f, mu_f, mu_r, mu_r)
        c_f, c_r = t.cornering_stiffness_front_npr, t.cornering_stiffness_rear_npr
        if st.load_proportional_stiffness:  # C_i = C_axle F_z,i / F_z,axle (docs §1)
            fzf_sum, fzr_sum = fz[0] + fz[1], fz[2] + fz[3]
            stiff = (c_f * fz[0] / fzf_sum, c_f * fz[1] / fzf_sum,
                     c_r * fz[2] / fzr_sum, c_r * fz[3] / fzr_sum)
        else:
            stiff = (c_f / 2, c_f / 2, c_r / 2, c_r / 2)
        k0, k1 = st.slip_control_start, st.slip_control_full
        out = {"fz": fz, "fx": [], "fy": [], "fbx": [], "fby": [], "kappa": [], "alpha": [],
               "brake": [], "drive": [], "wheel_torque": []}
        for i, (xw, yw) in enumerate(self.wheel_xy):
            d = steer if i < 2 else 0.0
            vbx, vby = vx - r * yw, vy + r * xw
            v_long = vbx * ca.cos(d) + vby * ca.sin(d)
            v_lat = -vbx * ca.sin(d) + vby * ca.cos(d)
            v_ref = ca.fmax(v_long, MIN_SPEED_MPS)
            tan_a = v_lat / v_ref
            slip = (omega[i] * t.radius_m - v_long) / v_ref
            fy, fx = tyre.fiala_coupled(tan_a, slip, stiff[i], mus[i] * fz[i])
            # ABS (braking, slip < 0) and traction control (driving, slip > 0), per wheel
            fade_b = ca.fmin(ca.fmax((k1 + slip) / (k1 - k0), 0.0), 1.0)
            fade_d = ca.fmin(ca.fmax((k1 - slip) / (k1 - k0), 0.0), 1.0)
            tb = wheel_brakes[i] * fade_b * ca.tanh(omega[i] * t.radius_m / 0.5)
            td = drive[i] * fade_d
            out["fx"].append(fx)
            out["fy"].append(fy)
            out["fbx"].append(fx * ca.cos(d) - fy * ca.sin(d))
            out["fby"].append(fx * ca.sin(d) + fy * ca.cos(d))
            out["kappa"].append(slip)
            out["alpha"].append(ca.atan(tan_a))
            out["brake"].append(tb)
            out["drive"].append(td)
            out["wheel_torque"].append(td + tb)
        res = v.resistance
        speed = ca.sqrt(vx * vx + vy * vy + 1e-6)
        f_res = (0.5 * res.air_density_kgpm3 * res.drag_area_m2 * speed**2
                 + res.rolling_resistance * (fz[0] + fz[1] + fz[2] + fz[3]))
        fx_tyres = out["fbx"][0] + out["fbx"][1] + out["fbx"][2] + out["fbx"][3]
        fy_tyres = out["fby"][0] + out["fby"][1] + out["fby"][2] + out["fby"][3]
        out.update(sdot=sdot, fgx=fgx, fgy=fgy, f_res_x=f_res * vx / speed,
                   f_res_y=f_res * vy / speed, fx_tyres=fx_tyres, fy_tyres=fy_tyres,
                   mu=mus)
        return out

    def derivative(self, x, p):
        v, st = self.vehicle, self.settings
        c = v.chassis
        m, h, L = c.mass_kg, c.cg_height_m, c.wheelbase_m
        f = self._forces(x, p)
        vx, vy, r = x[PX["vx_mps"]], x[PX["vy_mps"]], x[PX["yaw_rate_radps"]]
        _e, dpsi = x[PX["e_m"]], x[PX["dpsi_rad"]]
        kappa = p[PP["curvature_1pm"]]
        vx_dot = r * vy + (f["fx_tyres"] + f["fgx"] - f["f_res_x"]) / m
        vy_dot = -r * vx + (f["fy_tyres"] + f["fgy"] - f["f_res_y"]) / m
        yaw_moment = sum(xw * f["fby"][i] - yw * f["fbx"][i]
                         for i, (xw, yw) in enumerate(self.wheel_xy))
        r_dot = yaw_moment / c.yaw_inertia_kgm2
        e_dot = vx * ca.sin(dpsi) + vy * ca.cos(dpsi)
        dpsi_dot = r - kappa * f["sdot"]
        omega_dot = [(f["wheel_torque"][i] - f["fx"][i] * v.tyres.radius_m)
                     / self.wheel_inertia[i] for i in range(4)]
        dfz, dfz_rate = x[PX["dfz_n"]], x[PX["dfz_rate_nps"]]
        target = h / L * f["fx_tyres"]
        dfz_acc = self.wn**2 * (target - dfz) - 2.0 * self.zeta * self.wn * dfz_rate

        def actuator(name, cmd, lag, rate):
            val = (cmd - x[PX[name]]) / lag
            return ca.fmin(ca.fmax(val, -rate), rate)

        s_ = v.steering
        act = [actuator("steer_rad", p[PP["steer_cmd_rad"]], st.steer_lag_s, s_.max_rate_radps),
               actuator("drive_torque_nm", p[PP["drive_torque_cmd_nm"]], st.drive_lag_s,
                        v.powertrain.drive_torque_rate_max_nmps),
               actuator("brake_torque_front_nm", p[PP["brake_torque_front_cmd_nm"]],
                        st.brake_lag_s, v.brakes.max_rate_nmps),
               actuator("brake_torque_rear_nm", p[PP["brake_torque_rear_cmd_nm"]],
                        st.brake_lag_s, v.brakes.max_rate_nmps)]
        return ca.vertcat(vx_dot, vy_dot, r_dot, f["sdot"], e_dot, dpsi_dot, *omega_dot,
                          dfz_rate, dfz_acc, *act)

    def outputs(self, x, p):
        m = self.vehicle.chassis.mass_kg
        f = self._forces(x, p)
        ax_t = (f["fx_tyres"]) / m
        ay_t = (f["fy_tyres"]) / m
        ax = (f["fx_tyres"] + f["fgx"] - f["f_res_x"]) / m
        ay = (f["fy_tyres"] + f["fgy"] - f["f_res_y"]) / m
        fz, fx, fy, mus = f["fz"], f["fx"], f["fy"], f["mu"]
        util_f = ca.sqrt((fx[0] + fx[1]) ** 2 + (fy[0] + fy[1]) ** 2) / (mus[0] * (fz[0] + fz[1]))
        util_r = ca.sqrt((fx[2] + fx[3]) ** 2 + (fy[2] + fy[3]) ** 2) / (mus[2] * (fz[2] + fz[3]))
        return ca.vertcat(*fz, *fx, *fy, *f["kappa"], *f["alpha"], *f["brake"], ax, ay, ax_t,
                          ay_t, f["fx_tyres"], f["sdot"], util_f, util_r, f["drive"][2],
                          f["drive"][3])

    def actual_axle_torques(self, x, p):
        """What the car's torque and brake-pressure sensors report, N m: the rear axle's drive
        torque after traction control and the front / rear axle brake torques after ABS
        (sums over the wheels), ``(τ, τ_brake,f, τ_brake,r)``."""
        f = self._forces(x, p)
        b, d = f["brake"], f["drive"]
        return ca.vertcat(d[2] + d[3], b[0] + b[1], b[2] + b[3])

    # -- CasADi functions ------------------------------------------------------------------
    @cached_property
    def f(self) -> ca.Function:
        x, p = ca.SX.sym("x", NPX), ca.SX.sym("p", NPP)
        return ca.Function("plant_f", [x, p], [self.derivative(x, p)], ["x", "p"], ["xdot"])

    @cached_property
    def f_outputs(self) -> ca.Function:
        x, p = ca.SX.sym("x", NPX), ca.SX.sym("p", NPP)
        return ca.Function("plant_outputs", [x, p], [self.outputs(x, p)], ["x", "p"], ["y"])

    @cached_property
    def f_axle_torques(self) -> ca.Function:
        x, p = ca.SX.sym("x", NPX), ca.SX.sym("p", NPP)
        return ca.Function("plant_axle_torques", [x, p], [self.actual_axle_torques(x, p)],
                           ["x", "p"], ["torques"])

    @cached_property
    def step_function(self) -> ca.Function:
        """``(x, p, dt) -> x_next``: one SDIRK2 step (Alexander, γ = 1 − 1/√2), each stage
        solved by ``newton_iterations`` Newton steps unrolled symbolically."""
        x, p, dt = ca.SX.sym("x", NPX), ca.SX.sym("p", NPP), ca.SX.sym("dt")
        x1 = sdirk2_step(lambda z: self.derivative(z, p), x, dt, [p],
                         self.settings.newton_iterations)
        return ca.Function("plant_sdirk2", [x, p, dt], [x1], ["x", "p", "dt"], ["x1"])

    def step(self, x: np.ndarray, p: np.ndarray, dt: float | None = None) -> np.ndarray:
        return np.asarray(self.step_function(x, p, dt or self.settings.dt_s)).ravel()

    def output_dict(self, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Outputs of rows of ``x`` (N, NPX) and ``p`` (N, NPP) by name."""
        x = np.atleast_2d(x)
        p = np.atleast_2d(p)
        fn = self.f_outputs.map(x.shape[0])
        y = np.asarray(fn(x.T, np.broadcast_to(p, (x.shape[0], NPP)).T)).T
        return {n: y[:, i] for i, n in enumerate(PLANT_OUTPUT_NAMES)}

    # -- helpers ---------------------------------------------------------------------------
    def initial_state(self, speed_mps: float, *, s_m: float = 0.0, e_m: float = 0.0,
                      curvature_1pm: float = 0.0) -> np.ndarray:
        """Rolling straight ahead (or on a circle of the given curvature) at ``speed_mps``."""
        x = np.zeros(NPX)
        x[PX["vx_mps"]] = speed_mps
        x[PX["s_m"]] = s_m
        x[PX["e_m"]] = e_m
        x[PX["yaw_rate_radps"]] = speed_mps * curvature_1pm
        x[PX["steer_rad"]] = self.vehicle.chassis.wheelbase_m * curvature_1pm
        for w in WHEELS:
            x[PX[f"omega_{w}_radps"]] = speed_mps / self.vehicle.tyres.radius_m
        return x

    def parameters(self, *, mu_front: float, mu_rear: float, curvature_1pm: float = 0.0,
                   grade_rad: float = 0.0, bank_rad: float = 0.0, dgrade_1pm: float = 0.0,
                   ay_ff_mps2: float = 0.0, steer_cmd_rad: float = 0.0,
                   drive_torque_cmd_nm: float = 0.0, brake_torque_front_cmd_nm: float = 0.0,
                   brake_torque_rear_cmd_nm: float = 0.0) -> np.ndarray:
        """The plant's parameter vector, filled by name (``PP``)."""
        values = dict(mu_front=mu_front, mu_rear=mu_rear, curvature_1pm=curvature_1pm,
                      grade_rad=grade_rad, bank_rad=bank_rad, dgrade_1pm=dgrade_1pm,
                      ay_ff_mps2=ay_ff_mps2, steer_cmd_rad=steer_cmd_rad,
                      drive_torque_cmd_nm=drive_torque_cmd_nm,
                      brake_torque_front_cmd_nm=brake_torque_front_cmd_nm,
                      brake_torque_rear_cmd_nm=brake_torque_rear_cmd_nm)
        p = np.empty(NPP)
        for name, i in PP.items():
            p[i] = values[name]
        return p

    def pitch_angle_rad(self, dfz_n: np.ndarray) -> np.ndarray:
        """Body pitch (positive nose down) from the load moved to the rear axle: the static
        pitch gradient times the longitudinal acceleration that would move that load."""
        c = self.vehicle.chassis
        ax_g = np.asarray(dfz_n) * c.wheelbase_m / (c.cg_height_m * c.mass_kg
                                                     * self.vehicle.gravity_mps2)
        return -self.settings.pitch_gradient_radpg * ax_g


def vehicle_identity(vehicle: VehicleParams) -> dict[str, str]:
    """A vehicle's name and the sha256 of its parameters (``lapkit.reference.build.
    vehicle_hash``, the reference cache's vehicle key)."""
    from lapkit.reference.build import vehicle_hash

    return {"name": vehicle.name, "sha256": vehicle_hash(vehicle)}


def vehicle_differences(model: VehicleParams, plant: VehicleParams) -> dict[str, dict]:
    """The parameters in which the plant (the true car) differs from the model the controller
    believes: ``{"section.key": {"model": value, "plant": value}}`` (empty when equal)."""
    a, b = model.to_dict(), plant.to_dict()
    out: dict[str, dict] = {}
    for key in a:
        if isinstance(a[key], dict):
            for name in a[key]:
                if a[key][name] != b[key][name]:
                    out[f"{key}.{name}"] = {"model": a[key][name], "plant": b[key][name]}
        elif key not in ("name", "description") and a[key] != b[key]:
            out[key] = {"model": a[key], "plant": b[key]}
    return out


def describe_vehicles(model: VehicleParams, plant: VehicleParams) -> dict:
    """What a run's log was made with: the model vehicle (NMPC, low level, UKF) and the plant
    vehicle (the true car), each by name and parameter hash, and what differs."""
    model_id, plant_id = vehicle_identity(model), vehicle_identity(plant)
    return {"model": model_id, "plant": plant_id,
            "plant_is_model": model_id["sha256"] == plant_id["sha256"],
            "plant_differs": vehicle_differences(model, plant)}


class CompiledStep:
    """Fast ``x_next = step(x, p, dt)``: the SDIRK2 step as C (compiled once, cached on disk
    under ``$LAPKIT_CACHE_DIR/codegen`` by a hash of the function), called through CasADi's
    buffer interface (≈ 35 µs a step instead of ≈ 270 µs). Falls back to the interpreted
    function when no C compiler is available."""

    def __init__(self, plant: Plant, compiled: bool = True) -> None:
        fn = plant.step_function
        if compiled:
            try:
                fn = _compiled(fn)
            except Exception:
                fn = plant.step_function
        self.function = fn
        self._x = np.zeros(NPX)
        self._p = np.zeros(NPP)
        self._dt = np.zeros(1)
        self._res = np.zeros(NPX)
        self._buf, self._eval = fn.buffer()
        for i, arr in enumerate((self._x, self._p, self._dt)):
            self._buf.set_arg(i, memoryview(arr))
        self._buf.set_res(0, memoryview(self._res))

    def __call__(self, x: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
        self._x[:] = x
        self._p[:] = p
        self._dt[0] = dt
        self._eval()
        return self._res.copy()


def _compiled(fn: ca.Function) -> ca.Function:
    from lapkit.codegen import compiled_function

    return compiled_function(fn, "lapkit_plant", extra="lapkit-sim-plant")
