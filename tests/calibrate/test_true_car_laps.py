"""Calibration on laps driven by the closed loop on a car that is not the preset (slow: one
simulated lap, ≈ 1 min): ``lapkit simulate --plant`` → ``ingest`` → ``calibrate``, all from
the command line. The truth is the plant's TOML; friction is compared only where the log's
truth topic shows the axle near its limit, as the issue asks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests._cli import run_main
from tests._mcap import lapkit_rows

pytestmark = pytest.mark.slow

PLANT = """base = "lc500"
name = "lc500-stiff-front"
[load_transfer]
k_1ps = 4.5
[tyres]
cornering_stiffness_front_npr = 300000.0
cornering_stiffness_rear_npr = 240000.0
mu_front = 0.95
mu_rear = 0.95
"""


@pytest.fixture(scope="module")
def lap(tmp_path_factory):
    folder = tmp_path_factory.mktemp("laps-true-car")
    plant = folder / "plant.toml"
    plant.write_text(PLANT)
    log = folder / "lap.mcap"
    code, err = run_main("simulate", "--laps", "1", "--plant", plant, "-o", log)
    assert code == 0, err
    session = folder / "lap.parquet"
    code, err = run_main("ingest", log, "--track", "thunderhill_west", "-o", session)
    assert code == 0, err
    out = folder / "car.toml"
    code, err = run_main("calibrate", session, "-o", out)
    assert code == 0, err
    return log, json.loads(out.with_name("car.calibration.json").read_text())


def test_k_from_the_laps(lap):
    _, meta = lap
    assert meta["parameters"]["load_transfer.k_1ps"]["value"] == pytest.approx(4.5, rel=0.10)


def test_friction_where_the_laps_reach_the_limit_and_stiffness_or_why_not(lap):
    log, meta = lap
    truth = lapkit_rows(log, "/lapkit/truth")  # the plant's utilisation, by mcap's reader
    params, skipped = meta["parameters"], meta.get("not_fitted", {})
    for axle, stiffness in (("front", 300000.0), ("rear", 240000.0)):
        used = np.array([r[f"utilisation_{axle}"] for r in truth], float)
        mu = params.get(f"tyres.mu_{axle}")
        if np.max(used) >= 0.9:  # the log reaches 90 % of this axle's friction circle
            assert mu is not None and mu["identified"], skipped
            assert mu["value"] == pytest.approx(0.95, abs=0.03)
        c = params.get(f"tyres.cornering_stiffness_{axle}_npr")
        if c is not None and c["identified"]:
            assert c["value"] == pytest.approx(stiffness, rel=0.10)
        else:  # at the limit all lap long: it must say what it lacked
            text = json.dumps(c) + json.dumps(skipped)
            assert "samples" in text or "saturat" in text, text
