"""Synthetic logs from the 11-state model with known (possibly s-varying) friction.

A closed-loop driver (speed profile + PI-like speed control, steering feedforward on curvature
plus feedback on e and Δφ) drives :class:`lapkit.model.VehicleModel` along a track (or a flat
straight road), integrated with small classic RK4 steps (default 0.5 ms: the rear wheel-speed
mode has a time constant ``I_w V / (C_r r_w²)`` of 0.8–3 ms on the LC 500). Track quantities,
friction and the driver's commands are held over each log interval; actuators follow their
commands with first-order lags. Seeded Gaussian noise is added to the measured channels.

The calibration and simulator issues can use :func:`simulate` as their data source.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from lapkit.model.dynamics import IP, IX, NP, NX, VehicleModel, default_parameters
from lapkit.model.numeric import NumericModel
from lapkit.road import RoadSampler
from lapkit.track.track import Track
from lapkit.ukf.settings import MEASUREMENT_NAMES, UKF_INPUT_NAMES, UkfError
from lapkit.vehicle.params import VehicleParams

Friction = float | Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class DriverSettings:
    """The test driver: a g-g limited speed profile and a path-following steering law."""

    #: Lateral acceleration of the speed profile's corners, m/s² (≥ 0.8 g loads the tyres).
    lateral_accel_mps2: float = 0.85 * 9.81
    #: Longitudinal limits of the profile (elliptic g-g with the lateral one), m/s².
    max_accel_mps2: float = 3.0
    max_decel_mps2: float = 8.0
    #: Top speed of the profile, m/s.
    max_speed_mps: float = 45.0
    #: Speed control: acceleration per speed error, 1/s, and look-ahead time of the target, s.
    speed_gain_1ps: float = 2.0
    speed_preview_s: float = 0.3
    #: Steering: feedback on lateral offset, rad/m, and on course error, rad/rad.
    steer_e_gain_radpm: float = 0.01
    steer_dphi_gain: float = 0.5
    #: Look-ahead time of the curvature feedforward, s; understeer gradient, rad/(m/s²).
    steer_preview_s: float = 0.15
    understeer_radpmps2: float = 0.0012
    #: First-order actuator lags, s.
    steer_lag_s: float = 0.05
    torque_lag_s: float = 0.08
    #: Share of the brake torque on the front axle, -.
    brake_front_share: float = 0.62
    #: Traction control / rear ABS: torque is cut linearly above this |rear slip ratio|, -.
    slip_limit: float = 0.04
    #: Sinusoidal steering added on a straight road (amplitude rad, frequency Hz), to excite it.
    weave_amplitude_rad: float = 0.0
    weave_frequency_hz: float = 0.5


@dataclass(frozen=True)
class NoiseSettings:
    """Standard deviations of the Gaussian measurement noise (seeded)."""

    yaw_rate_radps: float = 0.005
    speed_mps: float = 0.05
    sideslip_rad: float = 0.002
    rear_wheel_speed_radps: float = 0.0


@dataclass
class SyntheticRun:
    """A simulated log (what a car would record) and the truth behind it."""

    #: Log columns: ``t_s``, :data:`UKF_INPUT_NAMES`, noisy :data:`MEASUREMENT_NAMES`, ``s_m``.
    log: dict[str, np.ndarray]
    #: True values: the 11 model states (by STATE_NAMES), ``mu_front``, ``mu_rear``, ``s_m``,
    #: model outputs (utilisation_front, ay_mps2, ...).
    truth: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def cornering_mask(self, threshold: float = 0.8) -> np.ndarray:
        """Samples where either axle uses at least ``threshold`` of its friction."""
        return np.maximum(self.truth["utilisation_front"], self.truth["utilisation_rear"]) >= (
            threshold
        )

    def slice(self, start: int, stop: int) -> SyntheticRun:
        """Rows ``start:stop`` of log and truth (time not shifted)."""
        cut = {k: v[start:stop] for k, v in self.log.items()}
        tru = {k: v[start:stop] for k, v in self.truth.items()}
        return SyntheticRun(cut, tru, dict(self.meta))


@lru_cache(maxsize=16)
def _integrator(model: VehicleModel, n_sub: int) -> ca.Function:
    """``(x, s, cmd, lags, p, dt) → (x, s)``: RK4, actuator lags, ṡ from the model."""
    x, s = ca.SX.sym("x", NX), ca.SX.sym("s")
    cmd, lags, p, dt = (
        ca.SX.sym("cmd", 4),
        ca.SX.sym("lags", 4),
        ca.SX.sym("p", NP),
        ca.SX.sym("dt"),
    )
    act = [
        IX["steer_rad"],
        IX["drive_torque_nm"],
        IX["brake_torque_front_nm"],
        IX["brake_torque_rear_nm"],
    ]

    def f(xx):
        u = (cmd - xx[act]) / lags
        return ca.vertcat(model.time_derivative(xx, u, p), model.progress_rate(xx, p))

    h = dt / n_sub
    y = ca.vertcat(x, s)
    for _ in range(n_sub):
        k1 = f(y[:NX])
        k2 = f(y[:NX] + 0.5 * h * k1[:NX])
        k3 = f(y[:NX] + 0.5 * h * k2[:NX])
        k4 = f(y[:NX] + h * k3[:NX])
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("sim_step", [x, s, cmd, lags, p, dt], [y[:NX], y[NX]])


def speed_profile(
    track: Track, driver: DriverSettings, *, ds_m: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """``(s, v)``: quasi-steady speed profile with an elliptic g-g (lateral, accel, decel)."""
    n = max(round(track.length_m / ds_m), 4)
    s = np.linspace(0.0, track.length_m, n, endpoint=not track.closed)
    ds = s[1] - s[0]
    kappa = np.abs(track.at(s, "curvature_1pm"))
    a_lat = driver.lateral_accel_mps2
    v = np.minimum(driver.max_speed_mps, np.sqrt(a_lat / np.maximum(kappa, 1e-6)))
    laps = 2 if track.closed else 1
    for _ in range(laps):  # backward pass: braking
        for i in range(n - 1, -1, -1):
            j = (i + 1) % n if track.closed else min(i + 1, n - 1)
            ratio = min(1.0, (v[j] ** 2 * kappa[i] / a_lat) ** 2)
            ax = driver.max_decel_mps2 * math.sqrt(1.0 - ratio)
            v[i] = min(v[i], math.sqrt(v[j] ** 2 + 2 * ax * ds))
    for _ in range(laps):  # forward pass: traction
        for i in range(n):
            j = (i - 1) % n if track.closed else max(i - 1, 0)
            ratio = min(1.0, (v[j] ** 2 * kappa[i] / a_lat) ** 2)
            ax = driver.max_accel_mps2 * math.sqrt(1.0 - ratio)
            v[i] = min(v[i], math.sqrt(v[j] ** 2 + 2 * ax * ds))
    return s, v


def _friction(value: Friction, s: float) -> float:
    return float(value(np.asarray(s))) if callable(value) else float(value)


def simulate(
    vehicle: VehicleParams | VehicleModel,
    *,
    duration_s: float,
    track: Track | None = None,
    mu_front: Friction = 1.0,
    mu_rear: Friction = 1.0,
    speed_mps: float | None = None,
    s0_m: float = 0.0,
    rate_hz: float = 62.5,
    substep_s: float = 5e-4,
    driver: DriverSettings | None = None,
    noise: NoiseSettings | None = None,
    seed: int = 0,
) -> SyntheticRun:
    """Simulate ``duration_s`` seconds of closed-loop driving and log it at ``rate_hz``.

    ``track=None`` is an endless flat straight at constant ``speed_mps`` (friction is then
    unobservable unless ``driver.weave_amplitude_rad`` excites it). ``mu_front``/``mu_rear``
    are constants or functions of the arc length s (m). Noise draws use ``seed``.
    """
    model = vehicle if isinstance(vehicle, VehicleModel) else VehicleModel(vehicle)
    veh = model.vehicle
    driver = driver or DriverSettings()
    noise = noise or NoiseSettings()
    if duration_s <= 0 or rate_hz <= 0 or substep_s <= 0:
        raise UkfError("simulate: duration_s, rate_hz and substep_s must be > 0")
    dt = 1.0 / rate_hz
    n_sub = max(1, math.ceil(dt / substep_s - 1e-9))
    step = _integrator(model, n_sub)
    n = round(duration_s * rate_hz) + 1
    m, L, r_w = veh.chassis.mass_kg, veh.chassis.wheelbase_m, veh.tyres.radius_m
    g = veh.gravity_mps2
    res = veh.resistance

    if track is not None:
        prof_s, prof_v = speed_profile(track, driver)
        length = track.length_m
        road = RoadSampler(track)
        fields = ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm")

        def road_at(s):
            return list(road.track_at(s, *fields)[0])

        def v_target(s):
            sw = s % length if track.closed else min(max(s, 0.0), length)
            return float(np.interp(sw, prof_s, prof_v))
    else:
        if speed_mps is None:
            raise UkfError("simulate: a straight road (track=None) needs speed_mps")

        def road_at(s):
            return [0.0, 0.0, 0.0, 0.0]

        def v_target(s):
            return float(speed_mps)

    v0 = float(speed_mps if speed_mps is not None else v_target(s0_m))
    x = np.zeros(NX)
    x[IX["speed_mps"]] = v0
    x[IX["rear_wheel_speed_radps"]] = v0 / r_w
    kap0 = road_at(s0_m)[0]
    x[IX["yaw_rate_radps"]] = v0 * kap0
    x[IX["steer_rad"]] = L * kap0
    s = float(s0_m)
    lags = np.array(
        [driver.steer_lag_s, driver.torque_lag_s, driver.torque_lag_s, driver.torque_lag_s]
    )

    X = np.empty((n, NX))
    S = np.empty(n)
    P = np.empty((n, NP))
    for k in range(n):
        kap, grade, bank, dgrade = road_at(s)
        mu_f, mu_r = _friction(mu_front, s), _friction(mu_rear, s)
        V = x[IX["speed_mps"]]
        ay_ff = V * V * kap
        p = np.array(default_parameters(veh, mu_front=mu_f, mu_rear=mu_r, curvature_1pm=kap,
                                        grade_rad=grade, bank_rad=bank, dgrade_1pm=dgrade,
                                        ay_ff_mps2=ay_ff))
        X[k], S[k], P[k] = x, s, p
        if k == n - 1:
            break
        # -- driver -------------------------------------------------------------------------
        t = k * dt
        kap_ahead = road_at(s + V * driver.steer_preview_s)[0]
        steer = (
            L * kap_ahead
            + driver.understeer_radpmps2 * V * V * kap_ahead
            - driver.steer_e_gain_radpm * x[IX["e_m"]]
            - driver.steer_dphi_gain * x[IX["dphi_rad"]]
            + driver.weave_amplitude_rad * math.sin(2 * math.pi * driver.weave_frequency_hz * t)
        )
        steer = float(np.clip(steer, -veh.steering.max_angle_rad, veh.steering.max_angle_rad))
        s_ahead = s + V * driver.speed_preview_s
        v_ref = v_target(s_ahead)
        a_ff = (v_target(s_ahead + 1.0) ** 2 - v_ref**2) / 2.0 if track is not None else 0.0
        a_cmd = a_ff + driver.speed_gain_1ps * (v_ref - V)
        force = (
            m * (a_cmd - g * math.sin(grade))
            + 0.5 * res.air_density_kgpm3 * (res.drag_area_m2 * V * V)
            + res.rolling_resistance * m * g
        )
        omega = max(x[IX["rear_wheel_speed_radps"]], 1.0)
        tau_max = min(7000.0, 0.9 * veh.powertrain.max_power_w / omega)
        vx = max(V * math.cos(x[IX["sideslip_rad"]]), 1.0)
        slip = (omega * r_w - vx) / vx
        cut = min(1.0, max(0.0, 2.0 - abs(slip) / driver.slip_limit))  # 1 below, 0 at 2x
        if force >= 0:
            cmd = [steer, min(force * r_w, tau_max) * (cut if slip > 0 else 1.0), 0.0, 0.0]
        else:
            brake = max(
                force * r_w, -(veh.brakes.max_torque_front_nm + veh.brakes.max_torque_rear_nm)
            )
            rear = (1 - driver.brake_front_share) * brake * (cut if slip < 0 else 1.0)
            cmd = [steer, 0.0, driver.brake_front_share * brake, rear]
        x_next, s_next = step(x, s, cmd, lags, p, dt)
        x = np.asarray(x_next).reshape(-1)
        s = float(s_next)
        if not np.all(np.isfinite(x)):
            raise UkfError(f"simulate: the model state became non-finite at t = {t:.2f} s")

    t_s = np.arange(n) * dt
    outputs = NumericModel(model).output_dict(X, P)
    truth = {name: X[:, IX[name]] for name in IX}
    truth.update(outputs)
    truth.update(mu_front=P[:, IP["mu_front"]].copy(), mu_rear=P[:, IP["mu_rear"]].copy(),
                 s_m=S, t_s=t_s)

    rng = np.random.default_rng(seed)
    log: dict[str, np.ndarray] = {"t_s": t_s, "s_m": S}
    for name in UKF_INPUT_NAMES:
        if name in IX:
            log[name] = X[:, IX[name]].copy()
    for name in ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm", "ay_ff_mps2"):
        log[name] = P[:, IP[name]].copy()
    log["rear_wheel_speed_radps"] = log["rear_wheel_speed_radps"] + (
        noise.rear_wheel_speed_radps * rng.standard_normal(n)
    )
    for name in MEASUREMENT_NAMES:
        log[name] = X[:, IX[name]] + getattr(noise, name) * rng.standard_normal(n)
    meta = {
        "rate_hz": rate_hz,
        "substeps": n_sub,
        "seed": seed,
        "track": None if track is None else track.name,
    }
    return SyntheticRun(log, truth, meta)


def constant_friction(mu: float) -> Callable[[np.ndarray], np.ndarray]:
    """``μ(s) = mu`` as a function (for symmetry with :func:`friction_drop`)."""
    return lambda s: np.full(np.shape(s), float(mu))


def friction_drop(
    high: float, low: float, start_m: float, end_m: float, ramp_m: float = 0.0
) -> Callable[[np.ndarray], np.ndarray]:
    """``μ(s)``: ``high`` outside ``[start_m, end_m]``, ``low`` inside (linear ramps of
    ``ramp_m`` at both ends; 0 = a step). s is taken as given (not wrapped)."""

    def mu(s):
        s = np.asarray(s, dtype=float)
        if ramp_m > 0:
            w = np.clip((s - start_m) / ramp_m, 0, 1) * np.clip((end_m - s) / ramp_m, 0, 1)
        else:
            w = ((s >= start_m) & (s <= end_m)).astype(float)
        return high + (low - high) * w

    return mu


def convergence_time(
    run: SyntheticRun,
    mu_front_est: np.ndarray,
    mu_rear_est: np.ndarray,
    *,
    tol: float = 0.03,
    threshold: float = 0.8,
) -> tuple[float, float]:
    """``(cornering seconds, seconds)`` until both estimates enter and stay within ``tol`` of
    the truth for the rest of the run. Cornering seconds count only samples where an axle uses
    ≥ ``threshold`` of its friction. ``inf`` if they never settle."""
    t = run.log["t_s"]
    err = np.maximum(
        np.abs(mu_front_est - run.truth["mu_front"]), np.abs(mu_rear_est - run.truth["mu_rear"])
    )
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        return 0.0, 0.0
    k = outside[-1] + 1
    if k >= t.size:
        return math.inf, math.inf
    dt = np.diff(t, prepend=t[0])
    corner = float(np.sum(dt[: k + 1][run.cornering_mask(threshold)[: k + 1]]))
    return corner, float(t[k] - t[0])


def step_lag(run: SyntheticRun, estimate: np.ndarray, truth: np.ndarray, *, start: int) -> float:
    """Seconds from sample ``start`` (a step of ``truth``) until ``estimate`` first crosses the
    midpoint between the truth before and after the step (the 50 % rise time)."""
    before, after = truth[max(start - 1, 0)], truth[min(start + 1, truth.size - 1)]
    mid = 0.5 * (before + after)
    sign = np.sign(after - before)
    crossed = np.flatnonzero(sign * (estimate[start:] - mid) >= 0)
    if crossed.size == 0:
        return math.inf
    t = run.log["t_s"]
    return float(t[start + crossed[0]] - t[start])
