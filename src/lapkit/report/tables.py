"""The report's tables: summary, lap and sector times with deltas, solve statistics.

A :class:`Table` keeps the numbers (``rows``); the HTML and PDF writers format them with each
column's format, so tests and readers see the same values the page shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lapkit.replay.stats import PAPER
from lapkit.report.channels import combined_accel_g
from lapkit.report.inputs import ReportRun

#: a solve slower than this misses the paper's 20 Hz control period, ms
BUDGET_MS = 50.0


@dataclass
class Table:
    """A titled table: ``columns`` (header), ``rows`` (values), ``formats`` per column
    (``str.format`` specs; ``""`` for text) and a note under it."""

    title: str
    columns: list[str]
    rows: list[list[Any]]
    formats: list[str]
    note: str = ""
    key: str = ""

    def cell_text(self, i: int, j: int) -> str:
        value = self.rows[i][j]
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return "—"
        fmt = self.formats[j]
        return format(value, fmt) if fmt else str(value)

    def text_rows(self) -> list[list[str]]:
        return [[self.cell_text(i, j) for j in range(len(self.columns))]
                for i in range(len(self.rows))]


@dataclass
class SectorBounds:
    """Sector ends of the track (m) and the reference's time at each bound (s)."""

    bounds_m: list[float]
    reference_s: list[float] | None = field(default=None)

    @property
    def n(self) -> int:
        return len(self.bounds_m) - 1

    def reference_sectors(self) -> list[float] | None:
        if self.reference_s is None:
            return None
        return list(np.diff(self.reference_s))


def sector_bounds(track, sectors_m: list[float], reference) -> SectorBounds:
    bounds = [0.0, *sectors_m, float(track.length_m)]
    ref = None if reference is None else list(reference.at(np.array(bounds), "t_s")[:, 0])
    return SectorBounds(bounds, ref)


def summary_table(runs: list[ReportRun], reference) -> Table:
    """One row per session: what it is and its headline numbers."""
    rows = []
    for run in runs:
        tab, laps = run.table, run.session.laps
        s = tab["s_unwrapped_m"].to_numpy(float)
        distance = float(np.nanmax(s) - np.nanmin(s)) if np.isfinite(s).any() else math.nan
        best = float(laps["lap_time_s"].min()) if len(laps) else math.nan
        delta = best - reference.lap_time_s if reference is not None else math.nan
        mu_end = math.nan
        for rep in run.replays:
            valid = rep.ukf[rep.ukf["valid"]] if "valid" in rep.ukf else rep.ukf
            if len(valid):
                mu_end = float(valid["mu_front"].iat[-1])
        rows.append([run.label, float(tab["t_s"].iat[-1] - tab["t_s"].iat[0]), distance,
                     len(laps), best, delta, float(np.nanmax(combined_accel_g(tab))),
                     "yes" if run.has_can else "no (OxTS only)",
                     ", ".join(r.label for r in run.replays) or "—", mu_end])
    return Table("Sessions", ["session", "duration [s]", "distance [m]", "complete laps",
                              "best lap [s]", "Δ reference [s]", "max combined [g]", "CAN",
                              "replays", "μ̂ front at end"],
                 rows, ["", ".1f", ".0f", "d", ".3f", "+.3f", ".3f", "", "", ".3f"],
                 key="summary")


def lap_table(runs: list[ReportRun], sectors: SectorBounds, reference) -> Table:
    """Lap and sector times of every complete lap, the reference's first."""
    names = [f"S{i + 1} [s]" for i in range(sectors.n)]
    rows = []
    if reference is not None:
        rows.append(["reference", "", reference.lap_time_s, *sectors.reference_sectors()])
    for run in runs:
        for _, lap in run.session.laps.iterrows():
            rows.append([run.label, int(lap["lap"]), float(lap["lap_time_s"]),
                         *[float(lap.get(f"sector_{i + 1}_s", math.nan))
                           for i in range(sectors.n)]])
    note = "" if any(len(r.session.laps) for r in runs) else (
        "No session has a complete lap (from line to line); the plots along s still show "
        "what was driven.")
    return Table("Lap and sector times", ["session", "lap", "lap time [s]", *names], rows,
                 ["", "", ".3f", *[".3f"] * sectors.n], note=note, key="laps")


def delta_table(runs: list[ReportRun], sectors: SectorBounds, reference) -> Table | None:
    """Each complete lap against the reference (lap and per sector) and against the first
    session's best lap (+ = slower)."""
    base = next((r for r in runs if len(r.session.laps)), None)
    if base is None:
        return None
    best = float(base.session.laps["lap_time_s"].min())
    ref_sectors = sectors.reference_sectors()
    cols = ["session", "lap", f"Δ {base.label} best [s]"]
    if reference is not None:
        cols += ["Δ reference [s]", *[f"Δ S{i + 1} [s]" for i in range(sectors.n)]]
    rows = []
    for run in runs:
        for _, lap in run.session.laps.iterrows():
            row = [run.label, int(lap["lap"]), float(lap["lap_time_s"]) - best]
            if reference is not None:
                row.append(float(lap["lap_time_s"]) - reference.lap_time_s)
                row += [float(lap.get(f"sector_{i + 1}_s", math.nan)) - ref_sectors[i]
                        for i in range(sectors.n)]
            rows.append(row)
    return Table("Deltas", cols, rows, ["", "", "+.3f", *["+.3f"] * (len(cols) - 3)],
                 key="deltas")


def solve_table(runs: list[ReportRun]) -> Table | None:
    """Per replay: the solve-time and iteration statistics of its sidecar (the whole
    ``Nmpc.plan`` call), the paper's numbers last (V-A)."""
    rows = []
    for run in runs:
        for rep in run.replays:
            ov = rep.meta["overall"]
            attempted = rep.solves[~rep.solves["skipped"].astype(bool)]
            over = float((attempted["plan_wall_ms"] > BUDGET_MS).mean()) * 100.0 \
                if len(attempted) else math.nan
            rows.append([f"{run.label} · {rep.label}", ov["solves"], ov["solve_ms_mean"],
                         ov["solve_ms_std"], ov["solve_ms_median"], ov["solve_ms_p95"],
                         ov["solve_ms_p99"], ov["solve_ms_max"], over, ov["iterations_mean"],
                         ov["iterations_std"], ov["failures"]])
    if not rows:
        return None
    rows.append(["paper (V-A, IPOPT)", None, PAPER["solve_mean_ms"], PAPER["solve_std_ms"],
                 None, None, None, None, None, PAPER["iterations_mean"],
                 PAPER["iterations_std"], None])
    return Table("Solve statistics", ["replay", "solves", "mean [ms]", "std [ms]",
                                      "median [ms]", "p95 [ms]", "p99 [ms]", "max [ms]",
                                      f"> {BUDGET_MS:.0f} ms [%]", "iterations mean",
                                      "iterations std", "failures"],
                 rows, ["", "d", ".1f", ".1f", ".1f", ".1f", ".1f", ".1f", ".1f", ".1f",
                        ".1f", "d"],
                 note="Solve time is the whole controller call (lookahead, preparation and "
                      "solve), wall clock; std is the population standard deviation.",
                 key="solves")
