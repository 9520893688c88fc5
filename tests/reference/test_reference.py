"""The Thunderhill West reference: physical consistency, closeness to the limit, I/O, CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from lapkit.model import IX
from lapkit.reference import (
    Reference,
    ReferenceSettings,
    ReferenceSolveError,
    compute_reference,
    solve_min_time,
)
from lapkit.reference.point_mass import solve_point_mass_lap
from lapkit.vehicle import PowertrainModel


def test_converges_and_respects_friction_and_track(thw_reference):
    _, vehicle, settings, ref = thw_reference
    t = ref.table
    assert ref.metadata["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    # friction circle of each axle at mu_lim (load transfer + topology in F_z), independently
    # recomputed from the tabulated forces
    for axle, mu in (("front", ref.metadata["mu_front"]), ("rear", ref.metadata["mu_rear"])):
        used = np.hypot(t[f"fx_{axle}_n"], t[f"fy_{axle}_n"]) / (mu * t[f"fz_{axle}_n"])
        assert used.max() <= settings.mu_limit + 1e-3
        assert used.max() >= settings.mu_limit - 1e-3  # and it does go to the limit
    margin = 0.5 * vehicle.chassis.body_width_m + settings.edge_clearance_m
    assert np.all(t.e_m <= t.track_width_left_m - margin + 1e-4)
    assert np.all(t.e_m >= -(t.track_width_right_m - margin) - 1e-4)
    assert np.all(t.brake_torque_front_nm <= 1e-6)
    assert np.all(t.brake_torque_rear_nm >= t.brake_torque_front_nm - 1e-3)  # IPOPT tol
    # the lap time is the integral of dt = ds / sdot (trapezoid on the nodes, independent of
    # the SDIRK quadrature used inside)
    sdot = t.speed_mps * np.cos(t.dphi_rad) / (1 - t.track_curvature_1pm * t.e_m)
    ds = ref.metadata["ds_m"]
    assert ref.lap_time_s == pytest.approx(np.sum(ds / sdot), rel=2e-3)
    assert np.all(np.diff(t.t_s) > 0)


def test_close_to_point_mass_limit(thw_reference):
    """The independent point-mass lap (same track, widths, friction, power, topology) is a
    lower bound in spirit; the full model may be slower but by less than 6 %."""
    track, vehicle, settings, ref = thw_reference
    mu = 0.5 * (vehicle.tyres.mu_front + vehicle.tyres.mu_rear)
    pm = solve_point_mass_lap(track, vehicle, mu_limit=settings.mu_limit, mu=mu, ds_m=3.0)
    ratio = ref.lap_time_s / pm.lap_time_s
    assert 0.99 < ratio < 1.06, (ref.lap_time_s, pm.lap_time_s)


def _braking_zones(t, threshold=-200.0):
    braking = (t.brake_torque_front_nm < threshold).to_numpy()
    edges = np.flatnonzero(np.diff(braking.astype(int)))
    starts = [e + 1 for e in edges if braking[e + 1]]
    zones = []
    for start in starts:
        stop = start
        while braking[stop % len(t)]:
            stop += 1
        zones.append(np.arange(start, stop) % len(t))
    return zones


def test_brake_ratio_starts_near_static_and_rises_with_load_transfer(thw_reference):
    """Paper VI-B: at the start of a flat braking zone the optimum is near the static
    1.13; as load moves forward it rises (the paper reaches ~2.0)."""
    _, vehicle, _, ref = thw_reference
    t = ref.table
    c, ty = vehicle.chassis, vehicle.tyres
    static = (c.cg_to_rear_axle_m * ty.mu_front) / (c.cg_to_front_axle_m * ty.mu_rear)
    hard = [z for z in _braking_zones(t)
            if len(z) >= 8 and t.ax_mps2.to_numpy()[z].min() < -8.0
            and np.abs(t.track_grade_rad.to_numpy()[z]).max() < 0.03]
    assert len(hard) >= 2
    for zone in hard:
        ratio = t.brake_ratio_front_rear.to_numpy()[zone]
        # first nodes of full braking (both axles at the limit)
        full = zone[t.utilisation_rear.to_numpy()[zone] > 0.94]
        first = t.brake_ratio_front_rear.to_numpy()[full[0]]
        assert abs(first - static) < 0.3, (t.s_m[full[0]], first)
        assert np.nanmax(ratio) > 1.6
        assert np.nanmax(ratio) > first + 0.4


def test_full_power_on_exits_unless_tyre_limited(thw_reference):
    _, vehicle, settings, ref = thw_reference
    t = ref.table
    tau_max = PowertrainModel(vehicle.powertrain).max_drive_torque_nm(
        t.rear_wheel_speed_radps.to_numpy())
    accelerating = (t.ax_mps2 > 0.5) & (t.brake_torque_front_nm > -1.0)
    free = accelerating & (t.utilisation_rear < settings.mu_limit - 0.01) & (
        t.utilisation_front < settings.mu_limit - 0.01)
    at_power = t.drive_torque_nm.to_numpy() >= 0.98 * tau_max
    assert free.sum() > 50
    assert at_power[free.to_numpy()].mean() > 0.9


def test_save_load_and_periodic_interpolation(thw_reference, tmp_path):
    _, _, _, ref = thw_reference
    path = tmp_path / "ref.parquet"
    ref.save(path)
    side = json.loads((tmp_path / "ref.json").read_text())
    for key in ("lap_time_s", "status", "iterations", "wall_time_s", "mu_limit", "track",
                "ds_m"):
        assert key in side
    back = Reference.load(path)
    assert back.lap_time_s == ref.lap_time_s
    L = ref.length_m
    s = np.array([0.0, 10.0, L - 1.0])
    np.testing.assert_allclose(back.states_at(s + L), back.states_at(s), atol=1e-9)
    np.testing.assert_allclose(back.at(s + L, "t_s")[:, 0], back.at(s, "t_s")[:, 0]
                               + ref.lap_time_s, atol=1e-9)
    # across the line: halfway between the last node and s = L is the mean with node 0
    last = ref.table.iloc[-1]
    mid = 0.5 * (last.s_m + L)
    v_mid = back.at([mid], "speed_mps")[0, 0]
    assert v_mid == pytest.approx(0.5 * (last.speed_mps + ref.table.speed_mps.iloc[0]))


def test_second_call_is_a_cache_hit(thw_reference):
    track, vehicle, settings, ref = thw_reference
    again, cached = compute_reference(track, vehicle, settings)
    assert cached
    assert again.lap_time_s == ref.lap_time_s


def test_non_convergence_is_reported_with_its_location(thw_reference):
    track, vehicle, _, _ = thw_reference
    with pytest.raises(ReferenceSolveError) as info:
        solve_min_time(track, vehicle, ReferenceSettings(ds_m=6.0, max_iter=3))
    assert info.value.worst_s_m is not None
    assert 0.0 <= info.value.worst_s_m < track.length_m
    assert "did not converge" in str(info.value) and "s =" in str(info.value)


def _cli(*args, cache):
    env = {**os.environ, "LAPKIT_CACHE_DIR": str(cache), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "lapkit", *args], capture_output=True,
                          text=True, env=env, timeout=600)


def test_cli_writes_reference_and_sidecar_from_cache(thw_reference, ref_cache, tmp_path):
    out = tmp_path / "reference.parquet"
    result = _cli("reference", "--track", "thunderhill_west", "-o", str(out), cache=ref_cache)
    assert result.returncode == 0, result.stderr
    assert "lap time" in result.stdout and "(cached)" in result.stdout
    meta = json.loads((tmp_path / "reference.json").read_text())
    assert meta["lap_time_s"] == pytest.approx(thw_reference[3].lap_time_s)
    again = _cli("reference", "--track", "thunderhill_west", "-o", str(out), cache=ref_cache)
    assert again.returncode == 2 and "--force" in again.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("--track", "no_such_track"), "unknown track 'no_such_track'"),
        (("--track", "thunderhill_west", "--vehicle", "missing.toml"), "missing.toml"),
    ],
)
def test_cli_bad_input_is_one_line(ref_cache, tmp_path, args, needle):
    out = tmp_path / "r.parquet"
    result = _cli("reference", *args, "-o", str(out), cache=ref_cache)
    assert result.returncode == 2
    assert needle in result.stderr and "Traceback" not in result.stderr
    assert not out.exists()


def test_states_and_inputs_tables_are_complete(thw_reference):
    _, _, _, ref = thw_reference
    assert ref.states_at([5.0]).shape == (1, len(IX))
    for col in ("fx_front_n", "fy_rear_n", "fz_front_n", "utilisation_rear", "gear",
                "brake_ratio_front_rear", "ax_mps2", "ay_mps2", "t_s"):
        assert col in ref.table
