"""What a report says, independent of its format: titled sections of tables, figures and
notes, built once from the loaded inputs and written as HTML and PDF."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lapkit import __version__
from lapkit.report import figures as fg
from lapkit.report import tables as tb
from lapkit.report.inputs import ReportRun


@dataclass
class Section:
    """A titled part of the report; ``items`` are Tables, FigureItems and note strings."""

    title: str
    key: str
    items: list = field(default_factory=list)


@dataclass
class Report:
    title: str
    subtitle: str
    inputs: list[tuple[str, str]]
    sections: list[Section]

    @property
    def figures(self) -> list[fg.FigureItem]:
        return [i for s in self.sections for i in s.items if isinstance(i, fg.FigureItem)]

    @property
    def tables(self) -> list[tb.Table]:
        return [i for s in self.sections for i in s.items if isinstance(i, tb.Table)]

    def table(self, key: str) -> tb.Table:
        return next(t for t in self.tables if t.key == key)

    def close(self) -> None:
        """Free the figures' memory (matplotlib keeps them until closed)."""
        for f in self.figures:
            f.figure.clear()


def _inputs(runs: list[ReportRun], reference_path: Path | None) -> list[tuple[str, str]]:
    rows = []
    for run in runs:
        logs = ", ".join(Path(s["path"]).name for s in run.session.meta.get("sources", []))
        rows.append((f"session {run.label}", f"{run.path.name} (from {logs})"))
        for rep in run.replays:
            st = rep.meta.get("settings", {})
            rows.append((f"replay {run.label} · {rep.label}",
                         f"{rep.path.name}: μ_lim {st.get('mu_limit')}, UKF "
                         f"{'on' if st.get('ukf') else 'off'}, μ init "
                         f"{st.get('mu_init') or 'the vehicle’s'}"))
    if reference_path is not None:
        rows.append(("reference", Path(reference_path).name))
    return rows


def build_report(runs: list[ReportRun], reference, *, reference_path: Path | None = None,
                 calibration=None, title: str | None = None) -> Report:
    """Every section the inputs allow; a missing input is said, not skipped silently."""
    track = runs[0].session.track
    meta = runs[0].session.meta
    sectors = tb.sector_bounds(track, list(meta.get("sectors_m", [])), reference)
    summary = Section("Summary", "summary", [tb.summary_table(runs, reference),
                                             tb.lap_table(runs, sectors, reference)])
    deltas = tb.delta_table(runs, sectors, reference)
    if deltas is not None:
        summary.items.append(deltas)
    if reference is None:
        summary.items.append("No reference given (--reference): no deltas to it, no "
                             "reference traces.")
    sections = [summary,
                Section("Track maps", "maps", [fg.track_maps(r, track) for r in runs]),
                Section("GG diagram", "gg", [fg.gg_diagram(runs, reference)]),
                Section("Inputs", "inputs", [fg.inputs_along_s(r) for r in runs]),
                Section("Friction estimate", "friction", [fg.friction_along_s(runs)]),
                Section("States", "states", [fg.states_along_s(runs, reference, track)]),
                Section("Time delta", "delta", [fg.time_delta_along_s(runs, reference)])]
    solves = Section("Solve times", "solves")
    figure = fg.solve_times(runs)
    if figure is None:
        solves.items.append("No replay given (--replay): the controller's solve statistics "
                            "come from lapkit replay.")
    else:
        solves.items += [figure, tb.solve_table(runs)]
    sections.append(solves)
    if calibration is not None:
        sections.append(calibration.section())
    names = ", ".join(r.label for r in runs)
    return Report(title=title or f"{track.name}: {names}",
                  subtitle=f"lapkit {__version__} · {track.name} ({track.length_m:.0f} m)",
                  inputs=_inputs(runs, reference_path), sections=sections)
