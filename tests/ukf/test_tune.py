"""Offline tuning (paper section IV-A): lowers the cost, generalises to a held-out run."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.ukf import FrictionUKF, TuneSettings, TuningRun, UkfSettings, tune, tuning_cost
from lapkit.ukf.synthetic import friction_drop, simulate

#: A deliberately poor start: friction nearly frozen (it cannot follow the drop), r/V/β noise
#: ten times the default.
UNTUNED = UkfSettings(process_noise_psd=(6e-3, 2.5e-2, 2.5e-4, 1e-7, 1e-7))


def _dataset(run, start_s, stop_s):
    """The paper's dataset shape: the same driving with a high, a low and the nominal guess."""
    sub = run.slice(int(start_s * 62.5), int(stop_s * 62.5))
    return [
        TuningRun(sub.log, sub.truth["mu_front"], sub.truth["mu_rear"], m0, m0)
        for m0 in (1.15, 0.7, 1.0)
    ]


@pytest.fixture(scope="module")
def held_out(lc500, thunderhill):
    """Another lap: different seed, the drop elsewhere (400–1200 m) and to 0.95."""
    mu = friction_drop(1.0, 0.95, 400.0, 1200.0)
    return simulate(lc500, duration_s=80.0, track=thunderhill, mu_front=mu, mu_rear=mu, seed=7)


def _rms_friction_error(lc500, settings, run, mu0=0.85, skip_s=10.0):
    est = FrictionUKF(lc500, settings).run(run.log, mu_front0=mu0, mu_rear0=mu0)
    k = int(skip_s * 62.5)  # after the initial convergence from the guess
    err = np.r_[
        est.mu_front[k:] - run.truth["mu_front"][k:], est.mu_rear[k:] - run.truth["mu_rear"][k:]
    ]
    return float(np.sqrt(np.mean(err**2)))


def test_cost_does_not_depend_on_the_worker_count(lc500, drop_lap):
    runs = _dataset(drop_lap, 35.0, 45.0)
    one = tuning_cost(lc500, runs, UNTUNED, TuneSettings(workers=1))
    two = tuning_cost(lc500, runs, UNTUNED, TuneSettings(workers=2))
    assert one == two  # bit for bit
    assert one > 0


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_tuning_lowers_the_cost_and_helps_on_held_out_data(lc500, drop_lap, held_out):
    runs = _dataset(drop_lap, 34.0, 56.0)  # the first 18 s of the low-friction stretch
    result = tune(lc500, runs, UNTUNED, TuneSettings(workers=2, maxiter=3))
    assert result.cost < 0.7 * result.cost_initial
    # Re-evaluated independently of the optimiser's bookkeeping:
    again = tuning_cost(lc500, runs, result.settings, TuneSettings(workers=1))
    assert again == pytest.approx(result.cost, rel=1e-12)
    before = _rms_friction_error(lc500, UNTUNED, held_out)
    after = _rms_friction_error(lc500, result.settings, held_out)
    print(f"held-out RMS friction error: untuned {before:.4f}, tuned {after:.4f}")
    assert after < 0.8 * before


@pytest.mark.slow
def test_full_tuning_as_in_the_paper(lc500, drop_lap, held_out):
    """Three 60 s runs (high / low / nominal guess) through the drop, 8 iterations."""
    runs = _dataset(drop_lap, 30.0, 90.0)
    result = tune(lc500, runs, UNTUNED, TuneSettings(workers=2, maxiter=8))
    print(
        f"tuning cost {result.cost_initial:.2f} -> {result.cost:.2f}; "
        f"{result.settings.process_noise_psd}, {result.settings.initial_friction_variance}"
    )
    assert result.cost < 0.3 * result.cost_initial
    before = _rms_friction_error(lc500, UNTUNED, held_out)
    after = _rms_friction_error(lc500, result.settings, held_out)
    assert after < 0.6 * before
