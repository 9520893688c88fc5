"""``lapkit ingest`` and ``lapkit info``."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from lapkit.cli.output import console, print_json
from lapkit.errors import OutputExistsError


def _progress() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), DownloadColumn(),
                    TimeRemainingColumn(), console=console, transient=True)


def ingest(
    logs: list[Path] = typer.Argument(..., help="Log files/folders: .mcap, .bag, ROS 2 bag "
                                      "folder, .ncom, .log/.asc/.blf (any mix)."),
    track: str | None = typer.Option(None, "--track", help="Track name or file (see `lapkit "
                                     "track list`); `flat` or none: a log on no track (a "
                                     "local plane at the first fix, no s/e/laps)."),
    dbc: Path | None = typer.Option(None, "--dbc", help="DBC for CAN (default: lapkit's)."),
    mapping: Path | None = typer.Option(None, "--mapping", help="TOML channel mapping."),
    rate: float = typer.Option(100.0, "--rate", help="Resample rate, Hz."),
    cutoff_hz: float = typer.Option(9.0, "--cutoff-hz", help="Acceleration low-pass, Hz."),
    output: Path = typer.Option(..., "-o", "--output", help="Session table (.parquet)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
) -> None:
    """Read raw OxTS/CAN logs into one session table (Parquet + JSON sidecar)."""
    from lapkit.ingest import ingest as run_ingest
    from lapkit.ingest.session import sidecar_path

    for p in (output, sidecar_path(output)):
        if p.exists() and not force:
            raise OutputExistsError(f"{p}: exists; pass --force to overwrite")
    with _progress() as bar:
        task = bar.add_task("reading", total=None)

        def cb(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        session = run_ingest(logs, track=track, dbc=dbc, mapping=mapping, rate_hz=rate,
                             cutoff_hz=cutoff_hz, progress=cb)
    table_path, sidecar = session.write(output, force=force)
    m = session.meta
    where = (m["frame"].split(":")[0] if getattr(session.track, "flat", False)
             else f"{len(session.laps)} complete lap(s)")
    console.print(f"[bold]{table_path}[/]: {m['rows']} rows at {m['rate_hz']:g} Hz, "
                  f"{m['duration_s']:.1f} s, nav from {m['nav']['source']}, "
                  f"{where}; sidecar {sidecar}")
    for sp in m.get("can", {}).get("sources", []):
        console.print(f"  CAN {sp['source']}: {sp['frames']} frames over "
                      f"{100 * sp['nav_cover_fraction']:.1f} % of the navigation's time")
    for _, lap in session.laps.iterrows():
        console.print(f"  lap {int(lap['lap'])}: {lap['lap_time_s']:.3f} s")
    for w in m["warnings"]:
        console.print(f"[yellow]warning:[/] {w}")


def info(
    log: Path = typer.Argument(..., help="A log file or ROS 2 bag folder."),
    dbc: Path | None = typer.Option(None, "--dbc", help="DBC for CAN (default: lapkit's)."),
    as_json: bool = typer.Option(False, "--json", help="One JSON object on stdout."),
) -> None:
    """Duration, topics, types, counts and rates, CAN ids seen and how many the DBC knows."""
    from lapkit.logs.info import log_info

    data = log_info(log, dbc=dbc)
    if as_json:
        print_json(data)
        return
    dur = data["duration_s"]
    console.print(f"[bold]{data['path']}[/] ({data['format']}, {data['bytes'] / 1e6:.2f} MB)")
    console.print(f"duration {dur:.3f} s, {data['messages']} messages" if dur is not None
                  else f"{data['messages']} messages")
    t = Table(show_header=True, title_justify="left")
    for col, just in (("topic", "left"), ("type", "left"), ("count", "right"),
                      ("rate Hz", "right")):
        t.add_column(col, justify=just)
    for row in data["topics"]:
        rate = "" if row["rate_hz"] is None else f"{row['rate_hz']:.1f}"
        t.add_row(row["topic"], row["type"], str(row["count"]), rate)
    console.print(t)
    if data["can_ids"]:
        console.print(f"CAN ids: {data['can_ids_seen']} seen, {data['can_ids_known']} in the "
                      f"DBC ({data['dbc']})")
        for c in data["can_ids"]:
            console.print(f"  {c['id']:>6} {c['count']:>8}  {c['dbc_message'] or '(unknown)'}")
    if data["can_remote_frames"]:
        console.print("CAN remote frames (no data): " + ", ".join(
            f"{c['id']} ×{c['count']}" for c in data["can_remote_frames"]))
    if data["can_error_frames"]:
        console.print(f"CAN error frames: {data['can_error_frames']}")
    for w in data["warnings"]:
        console.print(f"[yellow]warning:[/] {w}")
