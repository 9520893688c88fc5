"""The report's figures and tables show the data: values read back from the plotted artists
and from the HTML tables, against numbers computed here from the input files."""

from __future__ import annotations

import json
from html.parser import HTMLParser

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

G = 9.80665


class _Tables(HTMLParser):
    """Every <table id=...> of a page as a list of rows of cell texts."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self._current: str | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self._current = dict(attrs).get("id", "")
            self.tables[self._current] = []
        elif tag == "tr" and self._current is not None:
            self.tables[self._current].append([])
        elif tag in ("td", "th") and self._current is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.tables[self._current][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._current = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


@pytest.fixture(scope="module")
def html_tables(report_files):
    parser = _Tables()
    parser.feed(report_files.html.read_text(encoding="utf-8"))
    return parser.tables


def _figure(report_files, key):
    return next(f for f in report_files.report.figures if f.key == key).figure


def _columns(path, *names):
    table = pq.read_table(path, columns=list(names))  # pyarrow, not lapkit's loader
    return [table.column(n).to_numpy(zero_copy_only=False).astype(float) for n in names]


def test_gg_points_are_the_sessions_filtered_accelerations(report_files):
    ax = _figure(report_files, "gg").axes[0]
    clouds = [c.get_offsets() for c in ax.collections if len(c.get_offsets()) > 100]
    assert len(clouds) == 2  # one per session
    for cloud, path in zip(clouds, report_files.sessions, strict=True):
        a_x, a_y = _columns(path, "ax_filt_mps2", "ay_filt_mps2")
        peak = np.nanmax(np.hypot(a_x, a_y)) / G
        assert np.max(np.hypot(cloud[:, 0], cloud[:, 1])) == pytest.approx(peak, rel=1e-9)
        assert len(cloud) == np.count_nonzero(np.isfinite(a_x) & np.isfinite(a_y))


def test_gg_envelope_is_mu_limit_times_the_median_estimate(report_files):
    ukf = pq.read_table(report_files.replay.with_suffix(".ukf.parquet")).to_pandas()
    ukf = ukf[ukf["valid"]]
    mu_limit = json.loads(report_files.replay.with_suffix(".json").read_text())[
        "settings"]["mu_limit"]
    expected = mu_limit * np.median(np.minimum(ukf["mu_front"], ukf["mu_rear"]))
    ax = _figure(report_files, "gg").axes[0]
    dotted = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"]
    assert len(dotted) == 1
    radius = np.hypot(dotted[0].get_xdata(), dotted[0].get_ydata())
    np.testing.assert_allclose(radius, expected, rtol=1e-9)


def test_the_acceleration_map_is_coloured_by_the_combined_acceleration(report_files):
    ax = _figure(report_files, "map-short_sim").axes[0]
    points = ax.collections[0]
    a_x, a_y, x, y = _columns(report_files.sessions[0], "ax_filt_mps2", "ay_filt_mps2", "x_m",
                              "y_m")
    ok = np.isfinite(a_x) & np.isfinite(x)
    np.testing.assert_allclose(points.get_array(), np.hypot(a_x, a_y)[ok] / G, rtol=1e-12)
    np.testing.assert_allclose(points.get_offsets(), np.column_stack([x[ok], y[ok]]))


def test_friction_traces_are_the_estimate_and_the_logs_truth(report_files, lc500):
    ax_front = _figure(report_files, "friction").axes[0]
    lines = {ln.get_label(): ln for ln in ax_front.get_lines()}
    ukf = pq.read_table(report_files.replay.with_suffix(".ukf.parquet")).to_pandas()
    estimate = lines["μ̂ short_sim (ipopt-warm)"].get_ydata()
    np.testing.assert_allclose(estimate[np.isfinite(estimate)],
                               ukf.loc[ukf["valid"], "mu_front"], rtol=1e-12)
    truth = lines["true μ short_sim"].get_ydata()
    (true_mu,) = _columns(report_files.sessions[0], "true_mu_front")
    np.testing.assert_allclose(truth[np.isfinite(truth)], true_mu[np.isfinite(true_mu)])
    # the simulator's default road: the vehicle's own friction
    assert np.nanmedian(truth) == pytest.approx(lc500.tyres.mu_front, abs=1e-6)


def test_lap_table_shows_the_sessions_lap_and_sector_times(report_files, html_tables):
    rows = html_tables["table-laps"]
    header, body = rows[0], rows[1:]
    laps = json.loads(report_files.sessions[1].with_suffix(".json").read_text())["laps"]
    reference = json.loads(report_files.reference.with_suffix(".json").read_text())
    assert header[:3] == ["session", "lap", "lap time [s]"]
    assert body[0][0] == "reference" and body[0][2] == f"{reference['lap_time_s']:.3f}"
    synthetic = [r for r in body if r[0] == "synthetic"]
    assert [r[1] for r in synthetic] == [str(lap["lap"]) for lap in laps] == ["1"]
    for row, lap in zip(synthetic, laps, strict=True):
        assert row[2] == f"{lap['lap_time_s']:.3f}"
        sectors = [float(v) for v in row[3:]]
        assert sum(sectors) == pytest.approx(lap["lap_time_s"], abs=2e-3)  # 3 sectors a lap
    deltas = html_tables["table-deltas"]
    d_ref = float(deltas[1][deltas[0].index("Δ reference [s]")])
    assert d_ref == pytest.approx(laps[0]["lap_time_s"] - reference["lap_time_s"], abs=1e-3)


def test_solve_table_equals_the_replays_rows_and_sidecar(report_files, html_tables):
    rows = html_tables["table-solves"]
    header, body = rows[0], rows[1:]
    row = dict(zip(header, body[0], strict=True))
    solves = pq.read_table(report_files.replay).to_pandas()
    done = solves[~solves["skipped"]]
    ms = done["plan_wall_ms"].to_numpy()
    assert int(row["solves"]) == len(done)
    assert row["mean [ms]"] == f"{ms.mean():.1f}"
    assert row["std [ms]"] == f"{ms.std():.1f}"  # population std, as the sidecar's
    assert row["p95 [ms]"] == f"{np.percentile(ms, 95):.1f}"
    assert row["> 50 ms [%]"] == f"{100 * np.mean(ms > 50):.1f}"
    assert row["iterations mean"] == f"{done['iterations'].mean():.1f}"
    assert int(row["failures"]) == int((~done["success"]).sum())
    meta = json.loads(report_files.replay.with_suffix(".json").read_text())["overall"]
    assert row["max [ms]"] == f"{meta['solve_ms_max']:.1f}"
    paper = dict(zip(header, body[-1], strict=True))
    assert (paper["mean [ms]"], paper["std [ms]"]) == ("31.3", "6.7")
    assert (paper["iterations mean"], paper["iterations std"]) == ("15.7", "3.1")


def test_a_page_per_figure_and_table_group(report_files):
    titles = report_files.pdf_page_titles
    assert titles[0] == report_files.report.title
    figures = [f.title for f in report_files.report.figures]
    assert [t for t in titles if t in figures] == figures
    assert report_files.figure_count == len(figures) == 9  # 2 maps, GG, 2 inputs, μ, x, Δt, t


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(-0.2, 0.5), offset=st.floats(-50.0, 50.0),
       s0=st.floats(0.0, 2600.0), length=st.floats(100.0, 3000.0))
def test_time_delta_of_a_scaled_reference_is_closed_form(thw_reference, scale, offset, s0,
                                                         length):
    """A car whose time is t_ref(s)·(1 + a) + c loses a·(t_ref(s) − t_ref(s₀))."""
    import pandas as pd

    from lapkit.report.channels import time_delta_to_reference

    reference = thw_reference[3]
    s = np.linspace(s0, s0 + length, 200)
    t_ref = reference.at(s, "t_s")[:, 0]
    table = pd.DataFrame({"t_s": t_ref * (1 + scale) + offset, "s_unwrapped_m": s})
    dt = time_delta_to_reference(table, np.arange(len(s)), reference)
    np.testing.assert_allclose(dt, scale * (t_ref - t_ref[0]), atol=1e-9)
