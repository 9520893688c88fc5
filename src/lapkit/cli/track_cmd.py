"""``lapkit track``: list, inspect, plot and import tracks."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table, print_json

app = typer.Typer(help="Race tracks: shipped ones and your own.", no_args_is_help=True)


@app.command("list")
def list_cmd(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """List the shipped and user tracks."""
    from lapkit.track import list_tracks

    tracks = list_tracks()
    if as_json:
        print_json({"tracks": [entry._asdict() if hasattr(entry, "_asdict") else dict(entry)
                               for entry in tracks]})
        return
    from rich.table import Table

    table = Table(title="tracks", title_justify="left")
    for column in ("name", "kind", "description"):
        table.add_column(column)
    for entry in tracks:
        table.add_row(entry.name, entry.kind, entry.description)
    console.print(table)


@app.command("info")
def info(
    name: str = typer.Argument(..., help="Track name (see `lapkit track list`) or a file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (SI keys)."),
) -> None:
    """Length, radii, elevation, grade, bank and widths of a track."""
    from lapkit.track import load_track

    summary = load_track(name).summary()
    if as_json:
        print_json(summary)
        return
    rows = [
        ("length", f"{summary['length_m']:.1f} m"),
        ("closed lap", str(summary["closed"])),
        ("min radius", f"{summary['min_radius_m']:.1f} m"),
        ("elevation", f"{summary['elevation_min_m']:.1f} … {summary['elevation_max_m']:.1f} m"
                      f" (range {summary['elevation_range_m']:.1f} m)"),
        ("max grade", f"{math.degrees(summary['max_grade_rad']):.2f}° "
                      f"({100 * math.tan(summary['max_grade_rad']):.1f} %)"),
        ("max bank", f"{math.degrees(summary['max_abs_bank_rad']):.2f}°"),
        ("width", f"{summary['width_min_m']:.1f} … {summary['width_max_m']:.1f} m "
                  f"(mean {summary['mean_width_m']:.1f} m)"),
        ("grid", f"{summary['n_points']} points, ds = {summary['ds_m']:.2f} m"),
    ]
    if summary.get("source"):
        rows.append(("source", str(summary["source"])))
    console.print(key_value_table(f"track {summary['name']}", rows))


@app.command("plot")
def plot(
    name: str = typer.Argument(..., help="Track name or file."),
    output: Path = typer.Option(..., "-o", "--output", help="Image file (.png, .pdf, .svg)."),
    force: bool = typer.Option(False, "--force", help="Overwrite the output file."),
) -> None:
    """Draw the track map (coloured by curvature) and curvature, grade, bank, width vs s."""
    from lapkit.track import load_track
    from lapkit.track.plot import save_track_figure

    save_track_figure(load_track(name), output, force=force)
    console.print(f"wrote {output}")


@app.command("import")
def import_cmd(
    path: Path = typer.Argument(..., help="Track file: TUMFTM CSV, centreline+banking CSV, "
                                          "3-D bounds CSV, lapkit CSV or KML."),
    name: str = typer.Option(None, "--name", help="Name to save it under (default: file stem)."),
    fmt: str = typer.Option(None, "--format",
                            help="Force a format: tumftm, banking, bounds3d, native, kml."),
    output: Path = typer.Option(None, "-o", "--output",
                                help="Write a lapkit track CSV here instead of the user "
                                     "track directory."),
    width: float = typer.Option(None, "--width",
                                help="Total width in m for a KML centre line (default 10)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing track."),
) -> None:
    """Convert a track file to lapkit's format and save it (then usable by name)."""
    from lapkit.track import import_track, save_user_track

    build = {} if width is None else {"width_m": width}
    track = import_track(path, fmt=fmt, name=name, **build)
    if output is not None:
        track.save_csv(output, force=force)
        where = output
    else:
        where = save_user_track(track, force=force)
    s = track.summary()
    console.print(f"imported [bold]{track.name}[/bold]: {s['length_m']:.1f} m, "
                  f"min radius {s['min_radius_m']:.1f} m → {where}")
