"""Quasi-steady-state speed profile on the centreline (the OCP's initial guess).

A point mass on the road surface with a friction circle of radius ``μ_lim μ N/m``, where the
normal acceleration ``N/m = g cos θ cos ψ + A_v`` includes the vertical-curvature term, the
drive limit of the powertrain envelope and the grade and resistance forces. The profile is the
pointwise minimum of the cornering limit, a forward pass (accelerate as hard as possible) and
a backward pass (brake as late as possible), made periodic by starting both passes at the
slowest corner of the lap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lapkit.vehicle import PowertrainModel, VehicleParams


@dataclass(frozen=True)
class SpeedProfile:
    """A speed profile on a grid ``s_m`` with the accelerations that produce it."""

    s_m: np.ndarray
    speed_mps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray


def _road_terms(track_arrays: dict[str, np.ndarray], speed: np.ndarray, g: float):
    kappa, grade, bank, dgrade = (track_arrays[k] for k in
                                  ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm"))
    a_v = (-dgrade * np.cos(bank) - kappa * np.sin(bank) * np.cos(grade)) * speed**2
    normal = np.maximum(g * np.cos(grade) * np.cos(bank) + a_v, 0.1 * g)
    lateral = speed**2 * kappa + g * np.cos(grade) * np.sin(bank)  # tyre force per mass
    return normal, lateral


def qss_speed_profile(vehicle: VehicleParams, track_arrays: dict[str, np.ndarray], ds_m: float,
                      *, mu_limit: float, mu: float | None = None,
                      max_speed_mps: float = 90.0) -> SpeedProfile:
    """Forward-backward QSS profile on a periodic grid of step ``ds_m``.

    ``track_arrays`` holds ``curvature_1pm, grade_rad, bank_rad, dgrade_1pm`` on the grid.
    ``mu`` defaults to the mean of the vehicle's axle frictions.
    """
    g = vehicle.gravity_mps2
    m = vehicle.chassis.mass_kg
    mu = 0.5 * (vehicle.tyres.mu_front + vehicle.tyres.mu_rear) if mu is None else mu
    grip = mu_limit * mu
    res = vehicle.resistance
    power = PowertrainModel(vehicle.powertrain)
    n = len(track_arrays["curvature_1pm"])
    grade = track_arrays["grade_rad"]

    # cornering limit by bisection on V (the friction need grows with V on every real road)
    lo, hi = np.zeros(n), np.full(n, max_speed_mps)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        normal, lateral = _road_terms(track_arrays, mid, g)
        ok = np.abs(lateral) <= grip * normal
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    v_corner = lo

    def longitudinal_room(k: int, v: float) -> float:
        normal, lateral = _road_terms({key: arr[k:k + 1] for key, arr in track_arrays.items()},
                                      np.array([v]), g)
        return float(np.sqrt(max((grip * normal[0]) ** 2 - lateral[0] ** 2, 0.0)))

    def resistance(v: float) -> float:
        return (0.5 * res.air_density_kgpm3 * res.drag_area_m2 * v * v
                + res.rolling_resistance * m * g) / m

    start = int(np.argmin(v_corner))
    order = (start + np.arange(n)) % n
    v = v_corner.copy()
    # forward: accelerate from the slowest corner
    for step in range(n):
        k, k1 = order[step], order[(step + 1) % n]
        room = longitudinal_room(k, v[k])
        drive = float(power.max_drive_torque_nm(np.array([v[k] / vehicle.tyres.radius_m]))[0])
        ax = min(room, drive / vehicle.tyres.radius_m / m) + g * np.sin(grade[k]) - resistance(
            v[k])
        v[k1] = min(v_corner[k1], np.sqrt(max(v[k] ** 2 + 2.0 * ds_m * ax, 1.0)))
    # backward: brake into the slowest corner
    for step in range(n, 0, -1):
        k, k1 = order[(step - 1) % n], order[step % n]
        room = longitudinal_room(k1, v[k1])
        decel = room - g * np.sin(grade[k1]) + resistance(v[k1])
        v[k] = min(v[k], np.sqrt(max(v[k1] ** 2 + 2.0 * ds_m * decel, 1.0)))
    ax = (np.roll(v, -1) ** 2 - v**2) / (2.0 * ds_m)
    ay = v**2 * track_arrays["curvature_1pm"]
    return SpeedProfile(np.arange(n) * ds_m, v, ax, ay)
