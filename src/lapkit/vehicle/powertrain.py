"""Engine, gearbox and the low-level gear logic (paper section II-F).

The model's drive torque state ``τ`` is the torque the powertrain applies to the rear axle
(engine torque × gear ratio × final drive × efficiency), so the optimisers see one smooth
limit instead of ten gears: at a rear-wheel speed ω the largest available drive torque is the
best of the gears whose engine speed is within the redline, further capped by the rated
power (:func:`max_drive_torque_nm`). The gear itself is chosen outside the optimiser from
the wheel speed, as the paper's low-level controller does (:func:`select_gear`).
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from lapkit.vehicle.params import Powertrain

RPM_PER_RADPS = 60.0 / (2.0 * np.pi)


class PowertrainModel:
    """Numeric helpers over :class:`~lapkit.vehicle.params.Powertrain` data."""

    def __init__(self, params: Powertrain) -> None:
        self.p = params
        self.overall_ratios = np.asarray(params.gear_ratios) * params.final_drive_ratio

    def engine_torque_nm(self, engine_speed_rpm: np.ndarray) -> np.ndarray:
        """Full-load engine torque, capped by rated power; 0 above the redline."""
        rpm = np.asarray(engine_speed_rpm, dtype=float)
        p = self.p
        torque = np.interp(rpm, p.engine_speed_rpm, p.engine_torque_nm)
        omega = np.maximum(rpm, 1.0) / RPM_PER_RADPS
        torque = np.minimum(torque, p.max_power_w / omega)
        return np.where(rpm > p.redline_rpm, 0.0, torque)

    def engine_speed_rpm(self, wheel_speed_radps: np.ndarray, gear: np.ndarray) -> np.ndarray:
        """Engine speed for a rear wheel speed in a gear (1-based), rpm (no clutch slip)."""
        ratio = self.overall_ratios[np.asarray(gear, dtype=int) - 1]
        return np.asarray(wheel_speed_radps, dtype=float) * ratio * RPM_PER_RADPS

    def drive_torque_by_gear_nm(self, wheel_speed_radps: np.ndarray) -> np.ndarray:
        """Available rear-axle drive torque in every gear, shape (n, n_gears), N m.

        Below idle the engine is held at idle speed (clutch/converter slip), so 1st gear
        gives its idle torque from standstill.
        """
        w = np.atleast_1d(np.asarray(wheel_speed_radps, dtype=float))[:, None]
        rpm = w * self.overall_ratios[None, :] * RPM_PER_RADPS
        rpm_engine = np.maximum(rpm, self.p.idle_speed_rpm)
        torque = self.engine_torque_nm(rpm_engine)
        torque = np.where(rpm > self.p.redline_rpm, 0.0, torque)
        return torque * self.overall_ratios[None, :] * self.p.driveline_efficiency

    def select_gear(self, wheel_speed_radps: np.ndarray) -> np.ndarray:
        """Gear (1-based) that gives the most drive torque at this wheel speed."""
        by_gear = self.drive_torque_by_gear_nm(wheel_speed_radps)
        return np.argmax(by_gear, axis=1) + 1

    def max_drive_torque_nm(self, wheel_speed_radps: np.ndarray) -> np.ndarray:
        """Envelope of the available rear-axle drive torque over all gears, N m."""
        return self.drive_torque_by_gear_nm(wheel_speed_radps).max(axis=1)

    def min_drive_torque_nm(self, wheel_speed_radps: np.ndarray) -> np.ndarray:
        """Closed-throttle (engine braking) rear-axle torque in the selected gear, N m (<= 0)."""
        gear = self.select_gear(wheel_speed_radps)
        return -self.p.engine_drag_torque_nm * self.overall_ratios[gear - 1]

    def top_wheel_speed_radps(self) -> float:
        """Rear wheel speed at the redline in top gear, rad/s."""
        return self.p.redline_rpm / RPM_PER_RADPS / self.overall_ratios[-1]

    @cached_property
    def max_drive_torque_function(self) -> ca.Function:
        """Smooth CasADi B-spline ``ω_r [rad/s] -> τ_max [N m]`` of the envelope.

        The envelope steps down where a gear hits the redline; a moving average over about
        2.4 rad/s (0.85 m/s for the LC 500) rounds those steps so that IPOPT sees a C2 limit.
        The nodes are clipped to the true envelope; within one node spacing (1.2 rad/s) of a
        shift the spline still rounds the step, elsewhere it is within 1 % of the envelope.
        """
        grid = np.linspace(0.0, self.top_wheel_speed_radps() * 1.05, 400)
        fine = np.linspace(grid[0] - 3.0, grid[-1] + 3.0, 4000)
        env = self.max_drive_torque_nm(np.maximum(fine, 0.0))
        kernel = np.ones(21) / 21.0  # ~2.4 rad/s moving average
        smooth = np.convolve(env, kernel, mode="same")
        values = np.interp(grid, fine, np.minimum(smooth, env))
        return ca.interpolant("max_drive_torque", "bspline", [grid], values)
