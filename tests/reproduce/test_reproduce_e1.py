"""``lapkit reproduce E1 --quick`` end to end (slow: four short closed-loop runs): the page,
the table's numbers against the stored runs read back with pyarrow and recomputed here, the
imposed static ratios held, the sign lapkit finds, resume, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests._cli import run_main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def e1(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "e1"
    code, err = run_main("reproduce", "E1", "--quick", "--workers", "1", "-o", out)
    assert code == 0, err
    return out, json.loads((out / "findings.json").read_text())


def _row(found, text):
    return next(r for r in found["findings"] if r["quantity"] == text)


def _zone(out, key, found):
    """The stored run's samples between 50 m before the turn-3 zone and its apex."""
    table = pq.read_table(out / "runs" / f"{key}.samples.parquet").to_pydict()
    z = found["placement"]["turn3"]
    s = np.asarray(table["s_m"])
    keep = (s >= z["entry_m"] - 50.0) & (s <= z["apex_m"])
    return {k: np.asarray(v)[keep] for k, v in table.items()}


def test_peak_deceleration_recomputed_from_the_stored_samples(e1):
    out, found = e1
    for key, label in (("E1-dynamic", "dynamic balance"), ("E1-static-3", "static ratio 3")):
        w = _zone(out, key, found)
        ax = w["ax_mps2"]
        held = np.convolve(ax, np.ones(10) / 10, mode="valid")  # 0.1 s at 100 Hz
        assert _row(found, f"peak deceleration, {label}")["lapkit"] == pytest.approx(
            -held.min() / 9.81, abs=0.01)


def test_the_imposed_static_ratios_hold(e1):
    out, found = e1
    for r in (1.0, 3.0, 5.0):
        w = _zone(out, f"E1-static-{r:g}", found)
        both = (w["brake_torque_front_nm"] < -300) & (w["brake_torque_rear_nm"] < -300)
        ratio = w["brake_torque_front_nm"][both] / w["brake_torque_rear_nm"][both]
        assert both.sum() > 50
        assert np.percentile(np.abs(ratio / r - 1.0), 95) < 0.01


def test_the_page_and_the_sign_lapkit_finds(e1):
    out, found = e1
    md = (out / "reproduction.md").read_text()
    assert "| E1 | peak deceleration, dynamic balance | 0.82 |" in md
    assert (out / "reproduction.html").stat().st_size > 50_000
    assert sorted(p.name for p in (out / "reproduction_figures").glob("*.png")) == [
        "e1-gg.png", "e1-traces.png"]
    # lapkit's finding (docs/reproduce.md): the dynamic balance starts braking above the
    # static optimum, as the paper's does
    row = _row(found, "brake ratio as braking begins − static optimum")
    assert row["same_sign"] is True and row["lapkit"] > 0
    # and why lapkit's static ratio 1 out-brakes the dynamic balance (the paper's opposite):
    # its model, without load transfer, overrates the rear, which it then drives past the
    # imposed μ_lim = 0.9 (read from the plant's utilisation), while the dynamic one keeps it
    dynamic = _zone(out, "E1-dynamic", found)["utilisation_rear"].max()
    static = _zone(out, "E1-static-1", found)["utilisation_rear"].max()
    assert dynamic < 0.93 < 0.96 < static


def test_a_rerun_reuses_the_runs_and_refuses_to_overwrite(e1, tmp_path):
    out, _ = e1
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    code, err = run_main("reproduce", "E1", "--quick", "--workers", "1", "-o", out)
    assert code == 2 and "exists; pass --force" in err and err.count("\n") == 1
    code, err = run_main("reproduce", "E1", "--quick", "--workers", "1", "-o", out, "--force")
    assert code == 0, err
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()} == stamp
    code, err = run_main("reproduce", "E9", "-o", tmp_path / "x")
    assert code == 2 and "unknown experiment 'E9'" in err
