"""``lapkit report`` on the command line: what it writes and what it refuses."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from lapkit.ingest.session import Session
from lapkit.replay.output import output_paths
from tests._cli import run_main


def _copy_replay(src, dst_dir, name="other"):
    """The four files of a replay under a new name."""
    target = dst_dir / f"{name}.parquet"
    for key, path in output_paths(src).items():
        shutil.copy(path, output_paths(target)[key])
    return target


def test_writes_html_and_pdf_and_refuses_to_overwrite(report_inputs, tmp_path):
    sample, _, replay, _ = report_inputs
    out = tmp_path / "r.html"
    code, err = run_main("report", sample, "--replay", replay, "-o", out, "--pdf", "--title",
                         "T1 braking")
    assert code == 0, err
    assert out.is_file() and out.with_suffix(".pdf").read_bytes()[:5] == b"%PDF-"
    assert "<title>T1 braking</title>" in out.read_text(encoding="utf-8")
    before = out.stat().st_mtime_ns
    code, err = run_main("report", sample, "-o", out)
    assert code == 2 and err.count("\n") == 1 and "exists; pass --force" in err
    assert out.stat().st_mtime_ns == before
    code, err = run_main("report", sample, "-o", out, "--force")
    assert code == 0 and out.stat().st_mtime_ns != before
    assert "No replay given" in out.read_text(encoding="utf-8")


def test_a_replay_of_another_session_or_track_is_one_line(report_inputs, tmp_path):
    sample, synthetic, replay, ref = report_inputs
    code, err = run_main("report", synthetic, "--replay", replay, "-o", tmp_path / "a.html")
    assert code == 2 and err.count("\n") == 1
    assert f"{replay}: replay made from another session" in err
    other = _copy_replay(replay, tmp_path)
    meta = json.loads(other.with_suffix(".json").read_text())
    meta["track"] = "zandvoort"
    other.with_suffix(".json").write_text(json.dumps(meta))
    code, err = run_main("report", sample, "--replay", other, "-o", tmp_path / "b.html")
    assert code == 2 and "replay of a session on 'zandvoort'" in err
    ref_meta = json.loads(ref.with_suffix(".json").read_text())
    ref_meta["track"] = "monza"
    shutil.copy(ref, tmp_path / "ref.parquet")
    (tmp_path / "ref.json").write_text(json.dumps(ref_meta))
    code, err = run_main("report", sample, "--reference", tmp_path / "ref.parquet", "-o",
                         tmp_path / "c.html")
    assert code == 2 and "reference of 'monza', the sessions are on 'thunderhill_west'" in err
    code, err = run_main("report", tmp_path / "nope.parquet", "-o", tmp_path / "d.html")
    assert code == 2 and "no such session file" in err
    code, err = run_main("report", sample, "-o", tmp_path / "e.pdf")
    assert code == 2 and "must end in .html" in err
    assert not list(tmp_path.glob("*.html"))  # nothing written by any refusal


def test_a_session_without_can_still_reports(report_inputs, tmp_path):
    _, synthetic, _, _ = report_inputs
    s = Session.load(synthetic)
    nav_only = s.table.drop(columns=[c for c in s.table if c.startswith(
        ("roadwheel", "drive_torque", "engine_", "brake_torque", "wheel_speed", "gear"))])
    path = tmp_path / "nav_only.parquet"
    Session(nav_only, s.laps, s.meta, s.track).write(path)
    out = tmp_path / "nav.html"
    code, err = run_main("report", path, "-o", out)
    assert code == 0, err
    page = out.read_text(encoding="utf-8")
    assert "nav_only has no CAN actuator channels" in page or "No CAN channels" in page
    assert page.count("<img ") == 6  # map, GG, inputs (saying what is missing), μ, x, Δt


def test_a_failure_while_writing_leaves_nothing(report_inputs, tmp_path, monkeypatch):
    from lapkit.report import render

    sample, _, _, _ = report_inputs

    def broken(*_args, **_kw):
        raise RuntimeError("disk full")

    monkeypatch.setattr(render, "write_pdf", broken)
    monkeypatch.setattr("lapkit.report.output.write_pdf", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        run_main("report", sample, "-o", tmp_path / "r.html", "--pdf")
    assert list(tmp_path.iterdir()) == []  # neither the page nor a temporary file


def test_a_calibration_sidecar_adds_its_table_and_figures(report_inputs, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    sample, _, _, _ = report_inputs
    fig = Figure(figsize=(4, 3))
    fig.subplots().plot([0, 1], [0, 1])
    fig.savefig(tmp_path / "car.pitch_fit.png")
    sidecar = tmp_path / "car.calibration.json"
    sidecar.write_text(json.dumps({
        "base": "lc500",
        "parameters": {"load_transfer_k": {
            "value": 3.07, "unit": "1/s", "interval_95": [2.91, 3.22], "residual_rms": 4e-4,
            "prior": 3.01, "samples": 1200,
            "segments": [{"session": "a", "t_from_s": 1.0, "t_to_s": 9.0}]}},
        "figures": [{"file": "car.pitch_fit.png", "title": "pitch response fit"}]}))
    out = tmp_path / "cal.html"
    code, err = run_main("report", sample, "--calibration", sidecar, "-o", out)
    assert code == 0, err
    page = out.read_text(encoding="utf-8")
    assert '<table id="table-calibration">' in page
    start = page.index('<table id="table-calibration">')
    row = next(r for r in page[start:].split("</tr>") if ">load_transfer_k</td>" in r)
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
    assert cells[:8] == ["load_transfer_k", "3.07", "1/s", "2.91", "3.22", "3.01", "0.0004",
                         "1200"]
    assert "Calibration: pitch response fit" in page
    (tmp_path / "car.pitch_fit.png").unlink()
    code, err = run_main("report", sample, "--calibration", sidecar, "-o", tmp_path / "x.html")
    assert code == 2 and err.count("\n") == 1
    assert "fit figure car.pitch_fit.png not found beside it" in err
    sidecar.write_text("{}")
    code, err = run_main("report", sample, "--calibration", sidecar, "-o", tmp_path / "x.html")
    assert code == 2 and "not a lapkit calibration sidecar" in err
    assert not (tmp_path / "x.html").exists()
