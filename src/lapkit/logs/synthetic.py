"""A synthetic run with known truth, for tests, benchmarks and examples (not the simulator).

The car follows a track at a lateral offset ``e(s) = e_amp sin(2π n_e s / L)`` with a horizontal
speed ``V(s) = v_mean + v_amp cos(2π n_v s / L)`` and a prescribed sideslip
``β(s) = beta_amp sin(2π n_b s / L)``. Everything is a function of ``s``: the course is the
direction of ``dP/ds`` (P = ``track.to_xy(s, e(s))``), yaw ψ = χ − β, yaw rate
``r = (dχ/ds − dβ/ds) ṡ`` with ``ṡ = V / |dP/ds|``; derivatives are central differences in
``s`` (h = 1 cm), and ``s(t)`` comes from integrating ``dt = |dP/ds| / V ds`` on a 5 cm grid.
The measured signals are the truth plus seeded Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lapkit.logs.writer import RunData


@dataclass(frozen=True)
class SyntheticRun:
    """The written measurements (``run``) and the truth at the same sample times."""

    run: RunData
    truth: dict[str, NDArray[np.float64]]


def make_run(track, *, duration_s: float = 20.0, rate_hz: float = 100.0, s0_m: float = 0.0,
             v_mean_mps: float = 40.0, v_amp_mps: float = 6.0, n_v: int = 3,
             e_amp_m: float = 1.5, n_e: int = 5, beta_amp_rad: float = 0.03, n_b: int = 7,
             seed: int = 0, noise: bool = True, start_unix_s: float = 1_700_000_000.0,
             vehicle=None) -> SyntheticRun:
    """Build a run of ``duration_s`` starting at ``s0_m`` on ``track`` (closed); wheel
    speeds, steering and torques from ``vehicle``'s geometry (default: the LC 500 preset)."""
    if vehicle is None:
        from lapkit.vehicle import load_preset

        vehicle = load_preset("lc500")
    radius, mass = vehicle.tyres.radius_m, vehicle.chassis.mass_kg
    L = track.length_m
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    h = 0.01

    def geom(s):
        def P(ss):
            e = e_amp_m * np.sin(2 * np.pi * n_e * ss / L)
            return np.stack(track.to_xy(ss, e))
        d1 = (P(s + h) - P(s - h)) / (2 * h)
        d2 = (P(s + h) - 2 * P(s) + P(s - h)) / (h * h)
        return P(s), d1, d2

    # s(t): integrate dt/ds on a fine grid
    s_end = s0_m + (v_mean_mps + v_amp_mps) * duration_s * 1.1 + 50.0
    sg = np.arange(s0_m, s_end, 0.05)
    _, d1g, _ = geom(sg)
    speed_g = v_mean_mps + v_amp_mps * np.cos(2 * np.pi * n_v * sg / L)
    dtds = np.hypot(d1g[0], d1g[1]) / speed_g
    tg = np.concatenate([[0.0], np.cumsum(0.5 * (dtds[1:] + dtds[:-1]) * np.diff(sg))])
    s = np.interp(t, tg, sg)

    p, d1, d2 = geom(s)
    Vh = v_mean_mps + v_amp_mps * np.cos(2 * np.pi * n_v * s / L)
    dV_ds = -v_amp_mps * 2 * np.pi * n_v / L * np.sin(2 * np.pi * n_v * s / L)
    norm = np.hypot(d1[0], d1[1])
    sdot = Vh / norm
    chi = np.arctan2(d1[1], d1[0])
    dchi_ds = (d1[0] * d2[1] - d1[1] * d2[0]) / norm**2
    beta = beta_amp_rad * np.sin(2 * np.pi * n_b * s / L)
    dbeta_ds = beta_amp_rad * 2 * np.pi * n_b / L * np.cos(2 * np.pi * n_b * s / L)
    yaw = chi - beta
    r = (dchi_ds - dbeta_ds) * sdot
    z = track.interp("z_m", s)
    dz_ds = (track.interp("z_m", s + h) - track.interp("z_m", s - h)) / (2 * h)
    vz = dz_ds * sdot
    v_enu = np.column_stack([Vh * np.cos(chi), Vh * np.sin(chi), vz])
    # horizontal acceleration: d/dt (V t_hat) = dV/dt t_hat + V dchi/dt n_hat
    dVdt = dV_ds * sdot
    chidot = dchi_ds * sdot
    a_e = dVdt * np.cos(chi) - Vh * chidot * np.sin(chi)
    a_n = dVdt * np.sin(chi) + Vh * chidot * np.cos(chi)
    cy, sy = np.cos(yaw), np.sin(yaw)
    a_body = np.column_stack([cy * a_e + sy * a_n, -sy * a_e + cy * a_n, np.zeros_like(s)])
    u, v = Vh * np.cos(beta), Vh * np.sin(beta)
    w_body = np.column_stack([np.zeros_like(s), np.zeros_like(s), r])
    speed3 = np.sqrt(Vh**2 + vz**2)
    s_wrapped, e_true = np.mod(s, L), e_amp_m * np.sin(2 * np.pi * n_e * s / L)

    rng = np.random.default_rng(seed)
    k = 1.0 if noise else 0.0

    def nz(sigma, shape=None):
        return k * rng.normal(0.0, sigma, s.shape if shape is None else shape)

    hf = 0.5 * vehicle.chassis.track_width_front_m
    hr = 0.5 * vehicle.chassis.track_width_rear_m
    wheel = np.column_stack([(u - r * hf), (u + r * hf), (u - r * hr), (u + r * hr)])
    wheel = wheel / radius
    delta = np.arctan(vehicle.chassis.wheelbase_m * r / np.maximum(u, 1.0))
    ax = a_body[:, 0]
    drive = np.where(ax > 0, mass * ax * radius, 0.0)
    brake_total = np.where(ax < 0, mass * ax * radius, 0.0)
    brake = np.column_stack([0.3 * brake_total, 0.3 * brake_total, 0.2 * brake_total,
                             0.2 * brake_total])
    gear = np.clip(1 + (u // 8).astype(int), 1, 10)
    engine = drive / (3.0 * np.maximum(1.0, 10.0 / gear))
    truth = {"t_s": t, "x_m": p[0], "y_m": p[1], "z_m": z, "s_m": s_wrapped, "e_m": e_true,
             "speed_mps": speed3, "yaw_rate_radps": r, "sideslip_rad": beta,
             "yaw_rad": yaw, "vx_mps": u, "vy_mps": v, "ax_mps2": a_body[:, 0],
             "ay_mps2": a_body[:, 1], "roadwheel_angle_rad": delta,
             "mu_front": np.full_like(s, 0.95), "mu_rear": np.full_like(s, 0.95)}
    x_m, y_m = p[0] + nz(0.02), p[1] + nz(0.02)
    vel_noise = nz(0.02, (s.size, 3))
    v_enu_m = v_enu + vel_noise
    # body velocity consistent with the noisy ENU velocity
    vb = np.column_stack([cy * v_enu_m[:, 0] + sy * v_enu_m[:, 1],
                          -sy * v_enu_m[:, 0] + cy * v_enu_m[:, 1], v_enu_m[:, 2]])
    run = RunData.from_enu(
        track, x_m, y_m, z + nz(0.03),
        t_s=t, start_unix_s=start_unix_s,
        vel_enu_mps=v_enu_m, vel_body_mps=vb,
        accel_body_mps2=a_body + nz(0.05, a_body.shape),
        rate_body_radps=w_body + nz(0.002, w_body.shape),
        roll_rad=nz(0.001), pitch_rad=nz(0.001), yaw_rad=yaw + nz(0.001),
        wheel_speed_radps=np.maximum(wheel + nz(0.05, wheel.shape), 0.0),
        roadwheel_angle_rad=delta + nz(0.0005), engine_torque_nm=engine,
        drive_torque_nm=drive, brake_torque_nm=brake, gear=gear,
        internals={"t_s": t[::5], "solve_time_s": 0.01 + 0.002 * np.abs(nz(1.0))[::5],
                   "iterations": np.full(t[::5].size, 3), "status": np.zeros(t[::5].size, int),
                   "mu_front_est": np.full(t[::5].size, 0.9),
                   "plan_speed_mps": np.column_stack([Vh[::5]] * 10)},
        truth={k_: v_ for k_, v_ in truth.items()},
    )
    return SyntheticRun(run=run, truth=truth)
