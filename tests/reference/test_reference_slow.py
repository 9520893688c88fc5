"""Slow reference checks (run by `commands/test --slow`): grid convergence and a narrow track.
Other tracks (Zandvoort flat, Mount Panorama 3-D) are measured by bench/reference.py."""

from __future__ import annotations

import pytest

from lapkit.reference import ReferenceSettings, solve_min_time
from lapkit.reference.point_mass import solve_point_mass_lap
from lapkit.track import load_track
from lapkit.vehicle import load_preset

pytestmark = pytest.mark.slow


def test_halving_ds_changes_lap_time_by_less_than_0_3_percent():
    track, vehicle = load_track("thunderhill_west"), load_preset("lc500")
    coarse = solve_min_time(track, vehicle, ReferenceSettings(ds_m=3.0))
    fine = solve_min_time(track, vehicle, ReferenceSettings(ds_m=1.5))
    assert abs(fine.lap_time_s / coarse.lap_time_s - 1.0) < 3e-3


def test_narrower_usable_width_still_converges_near_the_point_mass_limit():
    """At 0.3 m clearance and ds 6 m IPOPT once stopped with Infeasible_Problem_Detected
    (s = 2086 m) after its adaptive barrier had jumped to mu = 25; with mu capped at its start
    the solve converges. The bound comes from the independent point-mass lap at the same
    clearance, not from the solver."""
    track, vehicle = load_track("thunderhill_west"), load_preset("lc500")
    settings = ReferenceSettings(ds_m=6.0, edge_clearance_m=0.3)
    out = solve_min_time(track, vehicle, settings)
    assert out.success
    mu = 0.5 * (vehicle.tyres.mu_front + vehicle.tyres.mu_rear)
    pm = solve_point_mass_lap(track, vehicle, mu_limit=settings.mu_limit, mu=mu, ds_m=6.0,
                              edge_clearance_m=0.3)
    assert 0.99 < out.lap_time_s / pm.lap_time_s < 1.06
