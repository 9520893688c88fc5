"""Ingesting a shipped simulator log reproduces the simulator's own truth channel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lapkit.ingest import ingest
from tests._mcap import lapkit_rows

LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "thw_adaptive_muinit085.mcap"


@pytest.mark.skipif(not LOG.is_file(), reason="sample log not present")
def test_session_matches_simulation_truth():
    truth = lapkit_rows(LOG, "/lapkit/truth")  # with the mcap reader, not lapkit's
    t_truth = np.array([row["t_s"] for row in truth])
    table = ingest([LOG], track="thunderhill_west").table
    t = table["t_s"].to_numpy()
    inside = (t > t_truth[0] + 0.5) & (t < t_truth[-1] - 0.5)  # away from the edges
    # medians measured: 0.017 m/s, 0.0014 rad/s, 0.0009 rad, 0.014 m, 0.014 m (sensor noise)
    for name, tolerance in (("speed_mps", 0.05), ("yaw_rate_radps", 0.005),
                            ("sideslip_rad", 0.003), ("e_m", 0.05), ("s_m", 0.05)):
        expected = np.interp(t[inside], t_truth, [row[name] for row in truth])
        error = table[name].to_numpy()[inside] - expected
        assert np.median(np.abs(error)) < tolerance, (name, np.median(np.abs(error)))
    # the true friction passes through as session columns, equal to the topic's rows
    for name in ("mu_front", "mu_rear"):
        expected = np.interp(t[inside], t_truth, [row[name] for row in truth])
        np.testing.assert_allclose(table[f"true_mu_{name[3:]}"].to_numpy()[inside], expected,
                                   rtol=1e-9)
