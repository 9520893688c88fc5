"""The UKF's noise tuned from a session (``calibrate --only ukf``) and used by replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lapkit.calibrate.run import Part, calibrate
from lapkit.ingest.session import Session

pytestmark = pytest.mark.slow  # L-BFGS-B over the UKF (≈ 20 evaluations)


def test_tuned_noise_lowers_the_cost_it_is_judged_by(sample_session_path, lc500, tmp_path):
    from lapkit.calibrate import ukf_noise, write_calibration
    from lapkit.calibrate.output import read_ukf_noise
    from lapkit.calibrate.run import drag_free_ax
    from lapkit.ukf.tune import TuneSettings, tuning_cost

    s = Session.load(sample_session_path)
    runs, segments = ukf_noise.tuning_runs([("s", s)], lc500, 3.01,
                                           drag_free_ax(s.table, lc500), 1.004, 1.03)
    assert len(runs) == 1 and 20.0 < runs[0].log["t_s"][-1] < 28.0  # the 800 m log's stretch
    assert runs[0].mu_front0 == pytest.approx(0.85 * lc500.tyres.mu_front)  # a wrong guess
    fits, res = ukf_noise.fit_ukf_noise(runs, segments, lc500, maxiter=2, workers=1)
    # the tuned settings' cost, evaluated afresh, is the reported one and below the start's
    again = tuning_cost(lc500, runs, res.settings, TuneSettings(workers=1))
    assert again == pytest.approx(res.cost, rel=1e-9)
    assert res.cost < res.cost_initial
    psd = [f.value for f in fits if "process_noise_psd" in f.key]
    np.testing.assert_allclose(psd, res.settings.process_noise_psd)
    # written in the sidecar, read back by replay's --ukf-noise
    result = calibrate([("s", s)], lc500, base="lc500", parts={Part.K})
    result.ukf, result.fits = res, result.fits + fits
    paths = write_calibration(result, tmp_path / "car.toml")
    block = json.loads(paths["json"].read_text())["ukf"]
    assert block["cost"] == pytest.approx(res.cost)
    assert read_ukf_noise(paths["json"]) == pytest.approx(tuple(res.settings.process_noise_psd))
