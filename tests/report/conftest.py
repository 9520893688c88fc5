"""A report of two sessions once per test run: the tests' 200 m simulator log (with its
replay by the simulator's own controller, and its true friction) and a synthetic log with one
complete lap (lap and sector tables), against the Thunderhill West reference."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest


@dataclass
class ReportFiles:
    html: Path
    pdf: Path
    pdf_page_titles: list[str]
    figure_count: int
    sessions: list[Path]
    replay: Path
    reference: Path
    report: object  # lapkit.report.Report (its tables and figures, before closing)


@pytest.fixture(scope="session")
def report_inputs(short_sim_replay, thw_reference, written, tmp_path_factory):
    """``(simulator session, synthetic session, replay, reference)`` paths."""
    from lapkit.ingest import ingest

    _, sim_session, _, replay = short_sim_replay
    reference = thw_reference[3]
    folder = tmp_path_factory.mktemp("report-inputs")
    ref_path = folder / "reference.parquet"
    reference.save(ref_path)
    synthetic = folder / "synthetic.parquet"
    ingest([written["mcap"]], track="thunderhill_west").write(synthetic)
    return sim_session, synthetic, replay, ref_path


@pytest.fixture(scope="session")
def report_files(report_inputs, tmp_path_factory) -> ReportFiles:
    from lapkit.report import build_report, load_reference, load_runs, write_report
    from lapkit.report.render import pdf_page_titles

    sample, synthetic, replay, ref_path = report_inputs
    runs = load_runs([sample, synthetic], [replay])
    reference = load_reference(ref_path, "thunderhill_west")
    report = build_report(runs, reference, reference_path=ref_path)
    html = tmp_path_factory.mktemp("report") / "report.html"
    paths = write_report(report, html, pdf=True)
    return ReportFiles(html=paths["html"], pdf=paths["pdf"],
                       pdf_page_titles=pdf_page_titles(report),
                       figure_count=len(report.figures), sessions=[sample, synthetic],
                       replay=replay, reference=ref_path, report=report)
