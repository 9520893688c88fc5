"""The issue's "must show": two adaptive laps of Thunderhill West, driven by the real-time
iteration (slow: 75 s on 2 cores once its libraries are compiled; with ipopt-warm 8 min).
Measured: laps 92.48 / 93.10 s, 0.88 % of samples off the asphalt, 1.06 g, 5 failed calls of
3,712."""

from __future__ import annotations

import pytest

from lapkit.sim.loop import SimSettings, simulate_closed_loop
from lapkit.sim.record import summarise


@pytest.mark.slow
def test_two_adaptive_laps_within_bounds(thw_reference):
    track, vehicle, _, reference = thw_reference
    result = simulate_closed_loop(vehicle, track, reference,
                                  SimSettings(laps=2, controller="adaptive", mu_limit=0.95,
                                              solver="rti-hpipm"))
    s = summarise(result, track, vehicle)
    print(s)
    assert s["completed"] and len(s["lap_times_s"]) == 2
    assert s["outside_track_pct"] < 2.0
    # the tyres are used near the friction the controller believes in (μ̂ · μ_lim)
    assert s["peak_combined_tyre_g"] > 0.8 * 0.95
