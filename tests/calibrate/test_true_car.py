"""Calibration against plants that are not the LC 500 preset (``simulate --plant``): short
manoeuvre logs on a flat pad, written as a car's MCAP, ingested on no track, calibrated with
the preset as the prior. The truth each test expects is the plant's own parameter, checked
where it matters against a hand-rolled reading of the log's truth topic."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lapkit.sim.manoeuvre import ManoeuvreSettings, simulate_manoeuvre
from tests._cli import run_main

pytestmark = pytest.mark.slow  # six simulated manoeuvres (≈ 60 s)


def _session(tmp_path_factory, name, lc500, plant, settings, friction=None):
    """The manoeuvre on ``plant`` as an ingested flat-pad session: ``(path, result)``."""
    from lapkit.ingest import ingest
    from lapkit.logs import write_log
    from lapkit.sim.record import to_rundata
    from lapkit.track import load_track

    result = simulate_manoeuvre(lc500, settings, plant_vehicle=plant, friction=friction)
    folder = tmp_path_factory.mktemp(name)
    run = to_rundata(result, load_track("thunderhill_west"), lc500, flat=True, seed=4)
    log = write_log(folder / f"{name}.mcap", run)
    path = folder / f"{name}.parquet"
    ingest([log], track="flat").write(path)
    return path, result


def _calibrate(path, tmp_path, only):
    out = tmp_path / f"{path.stem}.toml"
    code, err = run_main("calibrate", path, "--only", only, "-o", out)
    assert code == 0, err
    return json.loads(out.with_name(f"{path.stem}.calibration.json").read_text())["parameters"]


@pytest.mark.parametrize("k", [2.2, 4.5])
def test_k_of_a_plant_that_is_not_the_preset(k, lc500, tmp_path_factory, tmp_path):
    """Two brake steps and three full-throttle runs (the steps manoeuvre's first 25 s)."""
    plant = lc500.replace(load_transfer__k_1ps=k)
    path, result = _session(tmp_path_factory, f"k{k}", lc500, plant,
                            ManoeuvreSettings(kind="steps", duration_s=25.0, compiled=False))
    fitted = _calibrate(path, tmp_path, "k")["load_transfer.k_1ps"]["value"]
    # hand-rolled: the plant's true load transfer regressed on the first-order law
    smp = result.samples
    c = lc500.chassis
    steady = c.cg_height_m / c.wheelbase_m * smp["fx_net_n"]
    x = steady - smp["dfz_n"]
    y = np.gradient(smp["dfz_n"], smp["t_s"])
    k_truth = float(x @ y / (x @ x))
    assert k_truth == pytest.approx(k, rel=0.15)  # the plant's mode is second order
    assert fitted == pytest.approx(k, rel=0.10)
    assert fitted == pytest.approx(k_truth, rel=0.10)
    assert abs(fitted - k) < abs(lc500.load_transfer.k_1ps - k)  # moved off the prior


@pytest.mark.parametrize("front, rear", [(1.2, 0.8), (0.8, 1.2)])
def test_stiffness_and_friction_of_a_plant_that_is_not_the_preset(front, rear, lc500,
                                                                 tmp_path_factory, tmp_path):
    """A steer ramp to past the limit (30 s) on a plant with its axles' cornering stiffness
    scaled by ``front`` / ``rear`` and friction 0.9 on both."""
    from lapkit.sim.friction import constant

    t = lc500.tyres
    plant = lc500.replace(
        tyres__cornering_stiffness_front_npr=front * t.cornering_stiffness_front_npr,
        tyres__cornering_stiffness_rear_npr=rear * t.cornering_stiffness_rear_npr,
        tyres__mu_front=0.9, tyres__mu_rear=0.9)
    path, result = _session(tmp_path_factory, f"ramp{front}", lc500, plant,
                            ManoeuvreSettings(kind="ramp-steer", duration_s=30.0,
                                              compiled=False), friction=constant(0.9, 0.9))
    assert np.all(result.samples["mu_front"] == 0.9)  # the plant drove on 0.9
    p = _calibrate(path, tmp_path, "tyres")
    for axle, factor in (("front", front), ("rear", rear)):
        stiffness = p[f"tyres.cornering_stiffness_{axle}_npr"]["value"]
        assert stiffness == pytest.approx(factor * getattr(t, f"cornering_stiffness_{axle}_npr"),
                                          rel=0.10)
        utilisation = result.samples[f"utilisation_{axle}"]
        mu = p[f"tyres.mu_{axle}"]
        if np.count_nonzero(utilisation >= 0.9) >= 30:  # the log reaches 90 % of the circle
            assert mu["identified"], (axle, mu, np.count_nonzero(utilisation >= 0.9))
            assert mu["value"] == pytest.approx(0.9, abs=0.03)
        else:
            assert not mu["identified"] and mu["bound"] <= 0.9 + 0.03
