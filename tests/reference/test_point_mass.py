"""Point-mass minimum-time lap against closed forms computed here, independently."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from lapkit.errors import LapkitError
from lapkit.reference.point_mass import PointMassLap, solve_point_mass_lap
from lapkit.track import Track, load_track
from lapkit.vehicle import PowertrainModel

MU_LIMIT = 0.95
FREE_E_M = 0.1  # lateral freedom each side of the centreline on the narrow test circles


def _margin_m(vehicle, clearance_m: float = 0.2) -> float:
    return 0.5 * vehicle.chassis.body_width_m + clearance_m


def _mu_eff(vehicle) -> float:
    return MU_LIMIT * 0.5 * (vehicle.tyres.mu_front + vehicle.tyres.mu_rear)


def _circle(radius_m: float, half_width_m: float, bank_rad: float = 0.0) -> Track:
    """Counter-clockwise circle (left turn) of constant width and bank."""
    phi = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    x, y = radius_m * np.cos(phi), radius_m * np.sin(phi)
    bank = np.full_like(phi, bank_rad)
    return Track.from_centreline(
        f"circle_{radius_m:g}", x, y, half_width_m, half_width_m, bank=bank, ds=1.0, smooth_m=0
    )


@pytest.fixture(scope="module")
def steady_car(lc500):
    """No drag or rolling resistance, ten times the engine torque and power."""
    pt = lc500.powertrain
    return lc500.replace(
        resistance__drag_area_m2=0.0,
        resistance__rolling_resistance=0.0,
        powertrain__engine_torque_nm=tuple(10.0 * t for t in pt.engine_torque_nm),
        powertrain__max_power_w=10.0 * pt.max_power_w,
    )


def test_flat_circle_is_steady_cornering_on_the_inside_line(steady_car):
    R = 100.0
    track = _circle(R, _margin_m(steady_car) + FREE_E_M)
    assert track.length_m == pytest.approx(2 * np.pi * R, rel=1e-4)
    assert np.allclose(track.curvature_1pm, 1.0 / R, rtol=2e-3)
    lap = solve_point_mass_lap(track, steady_car, mu_limit=MU_LIMIT)
    assert isinstance(lap, PointMassLap) and lap.status == "Solve_Succeeded"

    # Closed form: steady circle of radius R − w on the inside edge, V² = μ g (R − w).
    r_in = R - FREE_E_M
    g = steady_car.gravity_mps2
    t_closed = 2 * np.pi * r_in / math.sqrt(_mu_eff(steady_car) * g * r_in)
    assert lap.lap_time_s == pytest.approx(t_closed, rel=5e-3)
    assert np.allclose(lap.e_m, FREE_E_M, atol=1e-3)
    assert np.allclose(lap.speed_mps, math.sqrt(_mu_eff(steady_car) * g * r_in), rtol=5e-3)
    # And against the textbook number without the lateral freedom (2πR/√(μgR)), 0.05 % away.
    assert lap.lap_time_s == pytest.approx(
        2 * np.pi * R / math.sqrt(_mu_eff(steady_car) * g * R), rel=5e-3
    )


def test_banked_circle_matches_the_in_plane_banked_curve_formula(steady_car):
    """Bank into the turn, |ψ| = 0.15 rad.

    The model's in-plane approximation: the path's centripetal acceleration κ_path V² lies in
    the road plane (the horizontal curvature applied in the tilted plane) and the bank adds
    ``A_v = −κ sin ψ ṡ²`` to the normal load. Steady friction-limited cornering on the inside
    line (offset w, ``ṡ = V R/(R − w)``):

        V²/(R − w) − g sin|ψ| = μ (g cos|ψ| + sin|ψ| V² R/(R − w)²)

    For w → 0 this is ``V² = g R (sin|ψ| + μ cos|ψ|)/(1 − μ sin|ψ|)``, where the classic
    (horizontal-curvature) formula has ``cos|ψ| − μ sin|ψ|`` in the denominator.
    """
    R, psi = 80.0, -0.15
    track = _circle(R, _margin_m(steady_car) + FREE_E_M, bank_rad=psi)
    assert np.allclose(track.bank_rad, psi, atol=1e-9)
    lap = solve_point_mass_lap(track, steady_car, mu_limit=MU_LIMIT)

    g, mu, b = steady_car.gravity_mps2, _mu_eff(steady_car), abs(psi)
    r_in = R - FREE_E_M
    v2 = g * (math.sin(b) + mu * math.cos(b)) / (1.0 / r_in - mu * math.sin(b) * R / r_in**2)
    v_closed = math.sqrt(v2)
    assert np.allclose(lap.speed_mps, v_closed, rtol=1e-2)
    assert lap.lap_time_s == pytest.approx(2 * np.pi * r_in / v_closed, rel=1e-2)
    # The bank is worth something: faster than the flat circle of the same radius.
    assert v_closed > 1.05 * math.sqrt(mu * g * r_in)


def _oval(straight_m: float, radius_m: float, half_width_m: float) -> Track:
    """Stadium: two straights joined by two semicircles, counter-clockwise."""
    n_arc, n_str = 200, int(straight_m / 2.0)
    xs = np.linspace(0.0, straight_m, n_str, endpoint=False)
    a = np.linspace(-np.pi / 2, np.pi / 2, n_arc, endpoint=False)
    x = np.concatenate(
        [xs, straight_m + radius_m * np.cos(a), straight_m - xs, -radius_m * np.cos(a)]
    )
    y = np.concatenate(
        [
            np.full(n_str, -radius_m),
            radius_m * np.sin(a),
            np.full(n_str, radius_m),
            -radius_m * np.sin(a),
        ]
    )
    return Track.from_centreline("oval", x, y, half_width_m, half_width_m, ds=1.0)


def test_oval_top_speed_is_below_the_drag_limited_top_speed(lc500):
    pt = PowertrainModel(lc500.powertrain)
    m, g, r_w = lc500.chassis.mass_kg, lc500.gravity_mps2, lc500.tyres.radius_m
    res = lc500.resistance

    def excess_power_w(v: float) -> float:
        omega = v / r_w
        p_wheel = float(pt.max_drive_torque_nm(np.array([omega]))[0]) * omega
        drag = 0.5 * res.air_density_kgpm3 * res.drag_area_m2 * v**2
        return p_wheel - (drag + res.rolling_resistance * m * g) * v

    v_top_gear = pt.top_wheel_speed_radps() * r_w
    v_drag = brentq(excess_power_w, 20.0, 0.999 * v_top_gear, xtol=1e-6)
    assert 60.0 < v_drag < v_top_gear

    track = _oval(1500.0, 60.0, 6.0)
    lap = solve_point_mass_lap(track, lc500)
    v_max = lap.speed_mps.max()
    assert v_max < v_drag
    assert v_max > 0.75 * v_drag  # a long straight gets most of the way
    # Power-limited: accelerating towards the top speed, the drive limit binds.
    k = int(np.argmax(lap.speed_mps))
    drive = pt.max_drive_torque_function
    for j in range(k - 20, k - 5):
        limit = float(drive(lap.speed_mps[j] / r_w)) / (r_w * m)
        assert lap.ax_mps2[j] == pytest.approx(limit, rel=1e-4)


@pytest.fixture(scope="module")
def thunderhill(lc500):
    track = load_track("thunderhill_west")
    return track, solve_point_mass_lap(track, lc500, ds_m=3.0)


def test_thunderhill_west_is_plausible_and_feasible(thunderhill, lc500):
    track, lap = thunderhill
    assert lap.status == "Solve_Succeeded" and lap.iterations > 0
    assert 78.0 < lap.lap_time_s < 95.0  # 85.1 s at ds 3 m (85.13 s at 1.5 m)
    assert lap.s_m[0] == 0.0 and len(lap.s_m) == round(track.length_m / 3.0)
    g, mu, margin = lc500.gravity_mps2, _mu_eff(lc500), _margin_m(lc500)

    kappa, theta, psi, dtheta, wl, wr = track.at(
        lap.s_m,
        "curvature_1pm",
        "grade_rad",
        "bank_rad",
        "dgrade_1pm",
        "width_left_m",
        "width_right_m",
    )
    assert np.all(lap.e_m <= wl - margin + 1e-6)
    assert np.all(lap.e_m >= -(wr - margin) - 1e-6)
    assert np.max(np.abs(lap.e_m)) > 3.0  # uses the width

    sdot = lap.speed_mps * np.cos(lap.dphi_rad) / (1.0 - kappa * lap.e_m)
    a_v = (-dtheta * np.cos(psi) - kappa * np.sin(psi) * np.cos(theta)) * sdot**2
    radius = mu * (g * np.cos(theta) * np.cos(psi) + a_v)
    used = np.hypot(lap.ax_mps2, lap.ay_mps2)
    assert np.max(used - radius) <= 1e-6
    assert np.mean(used > radius - 1e-3) > 0.5  # on the limit most of the lap

    # Lap time is the time integral of the returned profile.
    h = track.length_m / len(lap.s_m)
    assert lap.lap_time_s == pytest.approx(h * np.sum(1.0 / sdot), rel=1e-12)


def test_too_narrow_track_raises(lc500):
    track = _circle(50.0, 0.5)
    with pytest.raises(LapkitError, match="narrower"):
        solve_point_mass_lap(track, lc500)


def test_failed_solve_raises_with_ipopt_status(lc500):
    # 80 degrees of bank against the turn on a tight circle: no periodic lap exists.
    track = _circle(30.0, 3.0, bank_rad=1.4)
    with pytest.raises(LapkitError, match="IPOPT status"):
        solve_point_mass_lap(track, lc500, ds_m=3.0)


def test_independent_of_the_vehicle_model():
    """The peer must not share code with the 11-state model (lapkit.model, the reference OCP).

    Checked on the source: importing it through the ``lapkit.reference`` package may load
    the package's other modules, which the point-mass code never calls.
    """
    import ast
    from pathlib import Path

    import lapkit.reference.point_mass as pm

    tree = ast.parse(Path(pm.__file__).read_text(encoding="utf-8"))
    modules = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    modules |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    lapkit_modules = {m for m in modules if m.startswith("lapkit")}
    assert lapkit_modules == {"lapkit.errors", "lapkit.vehicle"}
