"""``lapkit report``: an HTML (and PDF) report of sessions, their replays and a reference."""

from __future__ import annotations

from pathlib import Path

import typer

from lapkit.cli.output import console


def report(
    sessions: list[Path] = typer.Argument(..., help="Session tables from `lapkit ingest` "
                                          "(.parquet); several overlay in one report."),
    replay: list[Path] = typer.Option(None, "--replay", help="Replays from `lapkit replay` "
                                      "(.parquet, repeatable); each is matched to the session "
                                      "it was made from."),
    reference: Path = typer.Option(None, "--reference", help="Reference lap from "
                                   "`lapkit reference` (.parquet) of the sessions' track."),
    calibration: Path = typer.Option(None, "--calibration", help="Calibration sidecar from "
                                     "`lapkit calibrate` (.calibration.json)."),
    title: str = typer.Option(None, "--title", help="Report title (default: track and "
                              "sessions)."),
    output: Path = typer.Option(..., "-o", "--output", help="The report (.html); with --pdf "
                                "the PDF is written beside it (.pdf)."),
    pdf: bool = typer.Option(False, "--pdf", help="Also write the A4 PDF."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
) -> None:
    """Report sessions as an engineer reads them: maps, GG, inputs, friction, states, time
    delta, solve statistics, lap and sector tables."""
    from rich.progress import Progress

    from lapkit.errors import InputError
    from lapkit.report import (
        build_report,
        check_report_outputs,
        load_reference,
        load_runs,
        write_report,
    )
    from lapkit.report.calibration import load_calibration

    check_report_outputs(output, pdf=pdf, force=force)
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("report: loading", total=4)
        runs = load_runs(list(sessions), list(replay or []))
        for run in runs:
            if getattr(run.session.track, "flat", False):
                raise InputError("a flat-plane session has no track to drive: the report "
                                 "needs a track (ingest the log with --track NAME)",
                                 source=run.path)
        ref = load_reference(reference, runs[0].session.meta["track"])
        cal = load_calibration(calibration)
        bar.update(task, advance=1, description="report: figures")
        content = build_report(runs, ref, reference_path=reference, calibration=cal,
                               title=title)
        bar.update(task, advance=1, description="report: writing")
        paths = write_report(content, output, pdf=pdf, force=force)
        bar.update(task, advance=2)
        content.close()
    for run in runs:
        if not run.has_can:
            console.print(f"[yellow]note:[/] {run.label} has no CAN channels: its input "
                          "pages say so")
    written = " and ".join(str(p) for p in paths.values())
    console.print(f"report: {len(content.figures)} figures, {len(content.tables)} tables → "
                  f"{written}")
