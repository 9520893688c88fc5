"""``lapkit calibrate`` on the shipped two-lap simulator log: k and the tyres of the car the
simulator drove (the LC 500 preset), against an independent fit of the log's true load
transfer and against the preset; its refusals."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lapkit.ingest.session import Session
from tests._cli import run_main
from tests._mcap import lapkit_rows

LOG = Path(__file__).resolve().parents[2] / "sample_logs" / "thw_adaptive_2laps.mcap"


@pytest.fixture(scope="module")
def two_laps(tmp_path_factory):
    from lapkit.ingest import ingest

    path = tmp_path_factory.mktemp("cal") / "two_laps.parquet"
    ingest([LOG], track="thunderhill_west").write(path)
    return path


@pytest.fixture(scope="module")
def calibrated(two_laps, tmp_path_factory):
    out = tmp_path_factory.mktemp("cal-out") / "car.toml"
    code, err = run_main("calibrate", two_laps, "-o", out)
    assert code == 0, err
    return out, json.loads(out.with_name("car.calibration.json").read_text())


def _truth():
    rows = lapkit_rows(LOG, "/lapkit/truth")  # the simulator's truth, read with mcap's reader
    return {k: np.array([r[k] for r in rows], float) for k in rows[0]}


def test_k_agrees_with_the_true_load_transfer_and_the_plant(calibrated, lc500):
    _, meta = calibrated
    k = meta["parameters"]["load_transfer.k_1ps"]["value"]
    # independent: regress the plant's true dF_z on the first-order law
    # d(dF_z)/dt = k (h/L m a_x − dF_z), from the truth topic alone (no pitch, no calibrator)
    truth = _truth()
    c = lc500.chassis
    steady = c.cg_height_m / c.wheelbase_m * c.mass_kg * truth["ax_tyre_mps2"]
    x = steady - truth["dfz_n"]
    y = np.gradient(truth["dfz_n"], truth["t_s"])
    k_truth = float(x @ y / (x @ x))  # measured: 2.946 1/s
    assert k == pytest.approx(k_truth, rel=0.05)
    assert k == pytest.approx(lc500.load_transfer.k_1ps, rel=0.10)  # the plant's k


def test_tyres_per_axle_are_the_plants(calibrated, lc500):
    _, meta = calibrated
    p, t = meta["parameters"], lc500.tyres
    truth = _truth()
    # the log reaches the friction circle on both axles, so friction must be identified
    assert np.percentile(truth["utilisation_front"], 99) > 0.9
    assert np.percentile(truth["utilisation_rear"], 99) > 0.9
    for axle in ("front", "rear"):
        stiffness = p[f"tyres.cornering_stiffness_{axle}_npr"]["value"]
        assert stiffness == pytest.approx(getattr(t, f"cornering_stiffness_{axle}_npr"),
                                          rel=0.10)
        mu = p[f"tyres.mu_{axle}"]
        assert mu["identified"]
        assert mu["value"] == pytest.approx(getattr(t, f"mu_{axle}"), abs=0.03)
        assert mu["value"] == pytest.approx(np.median(truth[f"mu_{axle}"]), abs=0.03)


def test_the_vehicle_file_overrides_only_what_was_fitted(calibrated, lc500):
    out, meta = calibrated
    data = tomllib.loads(out.read_text())
    assert data["base"] == "lc500"
    assert set(data) == {"base", "name", "load_transfer", "tyres"}
    assert data["load_transfer"]["k_1ps"] == pytest.approx(
        meta["parameters"]["load_transfer.k_1ps"]["value"], rel=1e-5)
    assert "# " in out.read_text().split("k_1ps =")[0].rsplit("\n", 2)[-2]  # commented
    for fig in meta["figures"]:
        assert out.with_name(fig["file"]).stat().st_size > 10_000
    code, err = run_main("vehicle", "show", out)  # it works as --vehicle
    assert code == 0, err
    from lapkit.vehicle import resolve_vehicle

    car = resolve_vehicle(str(out))
    assert car.chassis == lc500.chassis  # untouched sections come from the base
    assert car.tyres.mu_front == pytest.approx(data["tyres"]["mu_front"])


def test_a_vehicle_file_is_refined_and_inherited(two_laps, tmp_path, lc500):
    """``--vehicle FILE.toml``: the priors are the file's, the output's base is the file (by
    a path relative to the output), and what the fit does not touch keeps the file's value."""
    (tmp_path / "cars").mkdir()
    heavy = tmp_path / "cars" / "heavy.toml"
    heavy.write_text('base = "lc500"\nname = "heavy"\n[chassis]\nmass_kg = 2110.0\n'
                     '[load_transfer]\nk_1ps = 4.0\n')
    out = tmp_path / "fits" / "car.toml"
    out.parent.mkdir()
    code, err = run_main("calibrate", two_laps, "--only", "k", "--vehicle", heavy, "-o", out)
    assert code == 0, err
    data = tomllib.loads(out.read_text())
    assert data["base"] == "../cars/heavy.toml"
    meta = json.loads(out.with_name("car.calibration.json").read_text())
    assert meta["parameters"]["load_transfer.k_1ps"]["prior"] == 4.0
    from lapkit.vehicle import resolve_vehicle

    car = resolve_vehicle(str(out))
    assert car.chassis.mass_kg == 2110.0  # from the file, through the base chain
    assert car.tyres == lc500.tyres  # not fitted (--only k): the file's, i.e. the preset's
    assert car.load_transfer.k_1ps == pytest.approx(data["load_transfer"]["k_1ps"])
    code, err = run_main("calibrate", two_laps, "--vehicle", "nope", "-o", tmp_path / "x.toml")
    assert code == 2 and "not a preset" in err and err.count("\n") == 1


def test_missing_signals_are_said_and_the_rest_fitted(two_laps, tmp_path):
    s = Session.load(two_laps)
    no_pitch = tmp_path / "no_pitch.parquet"
    Session(s.table.drop(columns=["pitch_rad"]), s.laps, s.meta, s.track).write(no_pitch)
    out = tmp_path / "a.toml"
    code, err = run_main("calibrate", no_pitch, "-o", out)
    assert code == 0, err
    meta = json.loads(out.with_name("a.calibration.json").read_text())
    assert "load_transfer.k_1ps" not in meta["parameters"]
    assert meta["not_fitted"]["k"].startswith("no pitch channel (pitch_rad) in no_pitch")
    # a straight only (the main straight, |a_y| small): no cornering to fit tyres on
    tab = s.table
    straight = tab[(tab["s_m"] > 30) & (tab["s_m"] < 200)].reset_index(drop=True)
    path = tmp_path / "straight.parquet"
    Session(straight, s.laps, s.meta, s.track).write(path)
    code, err = run_main("calibrate", path, "--only", "tyres", "-o", tmp_path / "b.toml")
    assert code == 2 and err.count("\n") == 1
    assert "nothing was fitted: tyres not fitted: the sessions corner at |a_y| > 0.3 g for" \
        in err
    assert not list(tmp_path.glob("b*"))  # no half-written vehicle file


def test_bad_input_is_one_line(two_laps, tmp_path):
    not_session = tmp_path / "x.parquet"
    not_session.write_text("not parquet")
    not_session.with_suffix(".json").write_text("{}")
    code, err = run_main("calibrate", not_session, "-o", tmp_path / "c.toml")
    assert code == 2 and err.count("\n") == 1 and "not a Parquet table" in err
    code, err = run_main("calibrate", two_laps, "--only", "k,brakes", "-o", tmp_path / "c.toml")
    assert code == 2 and "unknown part" in err
    code, err = run_main("calibrate", two_laps, "-o", tmp_path / "c.json")
    assert code == 2 and "must end in .toml" in err
    code, err = run_main("calibrate", two_laps, "--laps", "9", "-o", tmp_path / "c.toml")
    assert code == 2 and "no lap [9]" in err


def test_each_kind_of_fit_has_its_line():
    """An unidentified fit with no bound (a stiffness never seen below saturation) printed
    a TypeError before; each kind now has its line."""
    from lapkit.calibrate.fits import ParameterFit
    from lapkit.cli.calibrate_cmd import fit_summary

    key = "tyres.cornering_stiffness_front_npr"
    assert fit_summary(ParameterFit(key, 2.6e5, "N/rad", 2.5e5, (2.5e5, 2.7e5))) == \
        "2.6e+05 N/rad (95 % 2.5e+05–2.7e+05; prior 2.5e+05)"
    assert fit_summary(ParameterFit("tyres.mu_rear", None, "-", 1.03, identified=False,
                                    bound=0.93, bound_kind="lower")) == \
        "not identified: ≥ 0.930 (prior 1.03)"
    assert fit_summary(ParameterFit(key, None, "N/rad", 2.5e5, identified=False,
                                    note="not identified: 3 samples below 85 %")) == \
        "not identified: 3 samples below 85 % (prior 2.5e+05)"


def test_one_sidecar_reader_for_the_report_and_replay(tmp_path):
    """``read_sidecar`` serves both ``report --calibration`` and ``replay --ukf-noise``."""
    from lapkit.calibrate.output import read_sidecar, read_ukf_noise
    from lapkit.errors import InputError

    path = tmp_path / "car.calibration.json"
    with pytest.raises(InputError, match="no such calibration file"):
        read_sidecar(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="not JSON"):
        read_ukf_noise(path)
    path.write_text(json.dumps({"parameters": {"k": {"value": 3.0}}}))
    assert read_sidecar(path)["parameters"]["k"]["value"] == 3.0
    with pytest.raises(InputError, match="has no tuned UKF noise"):
        read_ukf_noise(path)
    psd = [8.4e-4, 2.0e-2, 5.6e-7, 1.5e-6, 2.4e-6]
    path.write_text(json.dumps({"parameters": {}, "ukf": {"process_noise_psd": psd}}))
    assert read_ukf_noise(path) == tuple(psd)


def test_runs_of_a_mask():
    from lapkit.calibrate.load_transfer import runs_of

    assert runs_of(np.array([False, True, True, False, True])) == [(1, 3), (4, 5)]
    assert runs_of(np.array([True] * 3)) == [(0, 3)]
    assert runs_of(np.zeros(4, bool)) == []
