"""Friction estimation on simulated data with known friction (issue 5, "must show")."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.ukf import FrictionUKF
from lapkit.ukf.synthetic import convergence_time, simulate, step_lag

from .conftest import MU_F, MU_R


def test_the_data_loads_the_tyres(lap):
    # Friction is only observable near the limit: the lap must reach >= 0.8 g and spend a
    # good share of its time above 80 % utilisation.
    assert np.max(np.abs(lap.truth["ay_mps2"])) >= 0.8 * 9.81
    assert lap.cornering_mask(0.8).mean() > 0.3
    assert np.max(np.abs(lap.truth["e_m"])) < 5.0  # the driver stays on the road


@pytest.mark.parametrize("mu0", [0.7, 0.85, None], ids=["low", "medium", "nominal"])
def test_converges_from_each_initial_guess(lc500, lap, mu0):
    est = FrictionUKF(lc500).run(lap.log, mu_front0=mu0, mu_rear0=mu0)
    start = est.state[0, 3:]
    assert np.all(np.abs(start - [MU_F, MU_R]) > 0.03)  # every start is genuinely off
    corner_s, wall_s = convergence_time(lap, est.mu_front, est.mu_rear, tol=0.03)
    # Measured (docs/ukf.md): 1.0 / 2.3 / 2.4 s of cornering (7.2 / 9.0 / 9.1 s of driving).
    assert corner_s < 5.0
    assert wall_s < 15.0
    late = slice(int(30 * 62.5), None)
    assert np.max(np.abs(est.mu_front[late] - MU_F)) < 0.015
    assert np.max(np.abs(est.mu_rear[late] - MU_R)) < 0.015
    assert est.n_fallbacks == 0


def test_bounded_on_a_long_straight(lc500):
    # 60 s at 35 m/s on a flat straight: the tyres use < 10 % of the friction, so friction is
    # (almost) unobservable; the estimate must neither run away nor leave the physical range,
    # and its variance must grow like the random walk it is.
    run = simulate(
        lc500, duration_s=60.0, track=None, speed_mps=35.0, mu_front=MU_F, mu_rear=MU_R, seed=3
    )
    assert max(run.truth["utilisation_front"].max(), run.truth["utilisation_rear"].max()) < 0.15
    ukf = FrictionUKF(lc500)
    est = ukf.run(run.log, mu_front0=0.85, mu_rear0=0.9)
    assert np.all(np.isfinite(est.state))
    assert np.max(np.abs(est.mu_front - 0.85)) < 0.05
    assert np.max(np.abs(est.mu_rear - 0.9)) < 0.08
    # Random walk: the front variance grows by about q·T (little information on a straight).
    q = ukf.settings.process_noise_psd[3]
    growth = est.std[-1, 3] ** 2 - est.std[0, 3] ** 2
    assert growth == pytest.approx(q * 60.0, rel=0.2)


def test_tracks_a_friction_drop(lc500, drop_lap):
    est = FrictionUKF(lc500).run(drop_lap.log)
    mu_true = drop_lap.truth["mu_front"]
    inside = np.flatnonzero(mu_true < 0.99)
    k1, k2 = inside[0], inside[-1] + 1
    lag_down_f = step_lag(drop_lap, est.mu_front, mu_true, start=k1)
    lag_down_r = step_lag(drop_lap, est.mu_rear, drop_lap.truth["mu_rear"], start=k1)
    lag_up_f = step_lag(drop_lap, est.mu_front, mu_true, start=k2)
    # Measured with the default settings (docs/ukf.md): 11.0 s / 5.6 s down, 7.7 s up.
    assert lag_down_f < 15.0 and lag_down_r < 10.0 and lag_up_f < 12.0
    # Before the end of the low stretch the estimate has settled on the new value.
    settled = slice(k2 - int(5 * 62.5), k2)
    assert np.max(np.abs(est.mu_front[settled] - 0.93)) < 0.01
    assert np.max(np.abs(est.mu_rear[settled] - 0.93)) < 0.01
