"""Shared synthetic data for the UKF tests (simulated once per session)."""

from __future__ import annotations

import pytest

from lapkit.track import load_track
from lapkit.ukf.synthetic import friction_drop, simulate

#: True friction of the convergence runs: away from the preset's nominal (1.004, 1.03), so
#: every initial guess (0.7, 0.85, nominal) starts more than 0.03 off.
MU_F, MU_R = 0.94, 0.98
RATE = 62.5


@pytest.fixture(scope="session")
def thunderhill():
    return load_track("thunderhill_west")


@pytest.fixture(scope="session")
def lap(lc500, thunderhill):
    """One lap of Thunderhill West (110 s) at 0.85 g with constant friction."""
    return simulate(lc500, duration_s=110.0, track=thunderhill, mu_front=MU_F, mu_rear=MU_R, seed=1)


@pytest.fixture(scope="session")
def drop_lap(lc500, thunderhill):
    """A lap where the friction drops 1.0 → 0.93 on 900 m ≤ s ≤ 1700 m (paper Fig. 9)."""
    mu = friction_drop(1.0, 0.93, 900.0, 1700.0)
    return simulate(lc500, duration_s=110.0, track=thunderhill, mu_front=mu, mu_rear=mu, seed=2)
