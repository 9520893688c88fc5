"""From a :class:`~lapkit.sim.loop.SimResult` to what a real car writes, and the run's numbers.

:func:`to_rundata` fills :class:`lapkit.logs.RunData` (OxTS topics, NCOM, CAN from the DBC) with
the plant's truth plus seeded sensor noise, the controller internals (one row per NMPC solve,
``/lapkit/controller``) and the simulation truth (``/lapkit/truth``, 20 Hz).
:func:`summarise` gives lap times, track-bound violations, peak accelerations and solver
statistics.

The physics of the log (pitch, engine torque, the chassis layer's brake split, body width) is
the plant's: ``result.plant_vehicle``, the true car, when the run had one, else ``vehicle``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from lapkit.model import brakes
from lapkit.sim.plant import Plant
from lapkit.vehicle.powertrain import PowertrainModel

TRUTH_EVERY = 5  #: truth rows every 5th 100 Hz sample (20 Hz)


def plant_vehicle_of(result, vehicle):
    """The true car of a run: ``result.plant_vehicle`` if it had one, else ``vehicle``."""
    plant = getattr(result, "plant_vehicle", None)
    return vehicle if plant is None else plant


def _pose(result, track, flat: bool):
    s, e, dpsi = (result.samples[k] for k in ("s_m", "e_m", "dpsi_rad"))
    if flat:  # manoeuvres: a flat pad at the track origin, x east = s, y north = e
        return s.copy(), e.copy(), np.zeros_like(s), dpsi.copy(), np.zeros_like(s), \
            np.zeros_like(s)
    x, y = track.to_xy(s, e)
    heading, z, bank, grade = track.at(s, "heading_rad", "z_m", "bank_rad", "grade_rad")
    z = z + e * np.sin(bank)
    return x, y, z, heading + dpsi, bank, grade


def to_rundata(result, track, vehicle, *, seed: int = 0, flat: bool = False,
               start_unix_s: float = 1_700_000_000.0):
    """The :class:`~lapkit.logs.RunData` of a simulated run (100 Hz; NavSatFix, velocity and
    odometry at the OxTS ROS 2 driver's default rates, :data:`lapkit.logs.OXTS_DRIVER_RATES_HZ`)."""
    from lapkit.logs import OXTS_DRIVER_RATES_HZ, RunData
    from lapkit.sim.loop import NoiseSettings

    vehicle = plant_vehicle_of(result, vehicle)
    smp = result.samples
    nz = NoiseSettings(**result.meta["settings"]["noise"]) if "settings" in result.meta \
        else NoiseSettings()
    rng = np.random.default_rng(seed + 1_000_003)
    n = smp["t_s"].size

    def noise(sigma, shape=None):
        return sigma * rng.standard_normal(n if shape is None else shape)

    x, y, z, yaw, bank, grade = _pose(result, track, flat)
    vx, vy, r = smp["vx_mps"], smp["vy_mps"], smp["yaw_rate_radps"]
    sdot = smp["sdot_mps"]
    vu = -np.tan(grade) * sdot
    ve = vx * np.cos(yaw) - vy * np.sin(yaw)
    vn = vx * np.sin(yaw) + vy * np.cos(yaw)
    v_enu = np.column_stack([ve, vn, vu]) + noise(nz.velocity_mps, (n, 3))
    cy, sy = np.cos(yaw), np.sin(yaw)
    v_body = np.column_stack([cy * v_enu[:, 0] + sy * v_enu[:, 1],
                              -sy * v_enu[:, 0] + cy * v_enu[:, 1], v_enu[:, 2]])
    accel = np.column_stack([smp["ax_mps2"], smp["ay_mps2"], np.zeros(n)])
    rates = np.column_stack([np.zeros(n), np.zeros(n), r])
    plant = Plant(vehicle)
    pitch = grade + plant.pitch_angle_rad(smp["dfz_n"])
    wheels = np.column_stack([smp[f"omega_{w}_radps"] for w in ("fl", "fr", "rl", "rr")])
    brake = np.column_stack([smp[f"brake_torque_{w}_nm"] for w in ("fl", "fr", "rl", "rr")])
    pt = PowertrainModel(vehicle.powertrain)
    gear = smp["gear"].astype(int)
    ratio = pt.overall_ratios[gear - 1]
    eff = vehicle.powertrain.driveline_efficiency
    drive = smp["drive_torque_nm"]
    c = vehicle.chassis
    cmd_split = brakes.wheel_brake_torques(
        smp["brake_torque_front_cmd_nm"], smp["brake_torque_rear_cmd_nm"], smp["ay_ff_mps2"],
        c.cg_height_m, c.track_width_front_m, c.track_width_rear_m, vehicle.gravity_mps2)
    cmd_brake = np.column_stack([np.asarray(np.minimum(np.asarray(v_, float), 0.0)).ravel()
                                 for v_ in cmd_split])
    commands = {"roadwheel_angle_cmd_rad": smp["steer_cmd_rad"],
                "engine_torque_cmd_nm": smp["engine_torque_cmd_nm"],
                "drive_torque_cmd_nm": smp["drive_torque_cmd_nm"],
                "brake_torque_cmd_nm": cmd_brake}
    internals = {}
    if result.solves and len(result.solves.get("t_s", [])):
        sv = result.solves
        ukf_t = result.ukf["t_s"]
        idx = np.clip(np.searchsorted(ukf_t, sv["t_s"], side="right") - 1, 0, None)
        internals = {"t_s": sv["t_s"], "s_m": sv["s_m"], "status": sv["status"],
                     "status_code": sv["status_code"], "success": sv["success"],
                     "iterations": sv["iterations"], "solve_time_s": sv["solve_time_s"],
                     "objective": np.nan_to_num(sv["objective"], nan=-1.0),
                     "plan_s0_m": sv["s0_m"],
                     "mu_front_used": sv["mu_front_used"], "mu_rear_used": sv["mu_rear_used"],
                     "mu_front_est": result.ukf["mu_front_est"][idx],
                     "mu_rear_est": result.ukf["mu_rear_est"][idx],
                     "plan_s_m": sv["plan_s_m"], "plan_speed_mps": sv["plan_speed_mps"],
                     "plan_e_m": sv["plan_e_m"]}
    k = slice(None, None, TRUTH_EVERY)
    truth_names = ("s_m", "e_m", "dpsi_rad", "vx_mps", "vy_mps", "yaw_rate_radps", "dfz_n",
                   "steer_rad", "drive_torque_nm", "brake_torque_front_nm",
                   "brake_torque_rear_nm", "mu_front", "mu_rear", "fz_fl_n", "fz_fr_n",
                   "fz_rl_n", "fz_rr_n", "slip_ratio_rl", "slip_ratio_rr", "ax_tyre_mps2",
                   "ay_tyre_mps2", "utilisation_front", "utilisation_rear")
    truth = {"t_s": smp["t_s"][k]}
    for name in truth_names:
        if name in smp:
            truth[name] = smp[name][k]
    truth["speed_mps"] = np.hypot(vx, vy)[k]
    truth["sideslip_rad"] = np.arctan2(vy, vx)[k]
    for name in ("mu_front_est", "mu_rear_est"):
        if name in smp:
            truth[name] = smp[name][k]
    return RunData.from_enu(
        track, x + noise(nz.position_m), y + noise(nz.position_m), z + noise(0.03),
        t_s=smp["t_s"], start_unix_s=start_unix_s, vel_enu_mps=v_enu, vel_body_mps=v_body,
        accel_body_mps2=accel + noise(nz.accel_mps2, (n, 3)),
        rate_body_radps=rates + noise(0.002, (n, 3)),
        roll_rad=bank + noise(nz.angle_rad), pitch_rad=pitch + noise(nz.angle_rad),
        yaw_rad=yaw + noise(nz.angle_rad),
        wheel_speed_radps=np.maximum(wheels + noise(nz.wheel_speed_radps, (n, 4)), 0.0),
        roadwheel_angle_rad=smp["steer_rad"] + noise(nz.steer_rad),
        engine_torque_nm=drive / (ratio * eff), drive_torque_nm=drive,
        brake_torque_nm=np.minimum(brake, 0.0), gear=gear,
        engine_speed_radps=smp["engine_speed_radps"], commands=commands,
        internals=internals, truth=truth, topic_rates_hz=OXTS_DRIVER_RATES_HZ)


def lap_times(result) -> list[float]:
    """Times of each completed lap from the first line crossing after ``s0`` (s)."""
    t, s = result.samples["t_s"], result.samples["s_m"]
    L = result.meta["length_m"]
    s0 = result.meta.get("s0_m", 0.0)
    # the loop stops at the first 2 ms step past the end; the last 100 Hz sample may be a
    # few centimetres short of it, so allow 1 m
    n_laps = int((s[-1] - s0 + 1.0) // L)
    crossings = [float(np.interp(s0 + k * L, s, t)) for k in range(n_laps + 1)]
    return [b - a for a, b in itertools.pairwise(crossings)]


def summarise(result, track, vehicle) -> dict:
    """The run's numbers (all plain floats; JSON-ready)."""
    from lapkit.nmpc import NmpcSettings

    vehicle = plant_vehicle_of(result, vehicle)
    smp = result.samples
    g = vehicle.gravity_mps2
    half = 0.5 * vehicle.chassis.body_width_m
    wl, wr = track.at(smp["s_m"], "width_left_m", "width_right_m")
    e = smp["e_m"]
    off_asphalt = (e > wl - half) | (e < -(wr - half))
    clearance = NmpcSettings().margin_m(vehicle)  # the NMPC's bound
    off_bound = (e > wl - clearance) | (e < -(wr - clearance))
    a_tyre = np.hypot(smp["ax_tyre_mps2"], smp["ay_tyre_mps2"]) / g
    a_kin = np.hypot(smp["ax_mps2"], smp["ay_mps2"]) / g
    out = {"duration_s": float(smp["t_s"][-1]), "distance_m": float(smp["s_m"][-1]
                                                                      - smp["s_m"][0]),
           "completed": bool(result.meta.get("completed", True)),
           "lap_times_s": lap_times(result),
           "outside_track_pct": 100.0 * float(np.mean(off_asphalt)),
           "outside_nmpc_bound_pct": 100.0 * float(np.mean(off_bound)),
           "max_abs_e_m": float(np.max(np.abs(e))),
           "peak_combined_tyre_g": float(np.max(a_tyre)),
           "p99_combined_tyre_g": float(np.percentile(a_tyre, 99)),
           "peak_combined_accel_g": float(np.max(a_kin)),
           "max_speed_mps": float(np.max(np.hypot(smp["vx_mps"], smp["vy_mps"]))),
           "max_utilisation_front": float(np.max(smp["utilisation_front"])),
           "max_utilisation_rear": float(np.max(smp["utilisation_rear"])),
           "mu_true_mean": float(0.5 * (np.mean(smp["mu_front"]) + np.mean(smp["mu_rear"])))}
    sv = result.solves
    if sv and len(sv.get("t_s", [])):
        st = np.asarray(sv["solve_time_s"], float)
        out.update(solves=int(st.size), solve_failures=int(np.sum(~sv["success"])),
                   solve_mean_ms=1e3 * float(st.mean()),
                   solve_median_ms=1e3 * float(np.median(st)),
                   solve_p95_ms=1e3 * float(np.percentile(st, 95)),
                   solve_max_ms=1e3 * float(st.max()),
                   solve_over_budget_pct=100.0 * float(np.mean(st > result.meta["budget_s"])),
                   iterations_mean=float(np.mean(sv["iterations"])),
                   iterations_max=int(np.max(sv["iterations"])))
    if result.ukf and len(result.ukf.get("t_s", [])):
        u = result.ukf
        out.update(mu_front_est_final=float(u["mu_front_est"][-1]),
                   mu_rear_est_final=float(u["mu_rear_est"][-1]),
                   mu_front_true_final=float(u["mu_front_true"][-1]),
                   mu_rear_true_final=float(u["mu_rear_true"][-1]))
    return {k: (round(v, 6) if isinstance(v, float) and math.isfinite(v) else v)
            for k, v in out.items()}


def ukf_tuning_log(result, vehicle, plant_settings=None, *, seed: int = 0) -> dict:
    """A closed-loop run's 100 Hz samples as a UKF log (``lapkit.ukf.tune.TuningRun.log``):
    the inputs the loop gives the filter (load-weighted rear wheel speed with the true ``dF_z``,
    actual axle torques after ABS / TC, road, ``a_y,ff``) and ``(r, V, β)``, with the loop's
    seeded sensor noise. The true friction is ``result.samples["mu_front"]``, ``["mu_rear"]``.
    ``vehicle`` is the model (the wheel-speed processing); the axle torques are the plant's."""
    from lapkit.model.wheel_speed import rear_wheel_speed
    from lapkit.sim.loop import NoiseSettings
    from lapkit.sim.plant import PP, PX

    smp = result.samples
    nz = NoiseSettings(**result.meta["settings"]["noise"]) if "settings" in result.meta \
        else NoiseSettings()
    plant = Plant(plant_vehicle_of(result, vehicle), plant_settings)
    c = vehicle.chassis
    roll_front = (plant.settings.roll_front_share if plant.settings.roll_front_share is not None
                  else c.cg_to_rear_axle_m / c.wheelbase_m)
    xp = np.column_stack([smp[n] for n in PX])
    pp = np.column_stack([smp[n] for n in PP])
    n = xp.shape[0]
    tq = np.asarray(plant.f_axle_torques.map(n)(xp.T, pp.T)).T
    speed = np.hypot(xp[:, PX["vx_mps"]], xp[:, PX["vy_mps"]])
    beta = np.arctan2(xp[:, PX["vy_mps"]], xp[:, PX["vx_mps"]])
    r = xp[:, PX["yaw_rate_radps"]]
    omega = rear_wheel_speed(
        xp[:, PX["omega_rl_radps"]], xp[:, PX["omega_rr_radps"]], vehicle,
        yaw_rate_radps=r, speed_mps=speed, dfz_n=xp[:, PX["dfz_n"]],
        curvature_1pm=pp[:, PP["curvature_1pm"]], grade_rad=pp[:, PP["grade_rad"]],
        bank_rad=pp[:, PP["bank_rad"]], dgrade_1pm=pp[:, PP["dgrade_1pm"]],
        roll_front_share=roll_front)
    rng = np.random.default_rng(seed)

    def noisy(values, sigma):
        return values + sigma * rng.standard_normal(n)

    return {"t_s": smp["t_s"].copy(),
            "rear_wheel_speed_radps": noisy(omega, nz.wheel_speed_radps),
            "e_m": noisy(xp[:, PX["e_m"]], nz.position_m),
            "dphi_rad": noisy(xp[:, PX["dpsi_rad"]] + beta, nz.angle_rad),
            "steer_rad": noisy(xp[:, PX["steer_rad"]], nz.steer_rad),
            "drive_torque_nm": tq[:, 0], "brake_torque_front_nm": tq[:, 1],
            "brake_torque_rear_nm": tq[:, 2],
            **{k: pp[:, PP[k]].copy() for k in ("curvature_1pm", "grade_rad", "bank_rad",
                                                 "dgrade_1pm", "ay_ff_mps2")},
            "yaw_rate_radps": noisy(r, nz.yaw_rate_radps),
            "speed_mps": noisy(speed, nz.speed_mps),
            "sideslip_rad": noisy(beta, nz.sideslip_rad)}
