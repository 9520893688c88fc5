"""``lapkit reference``: the full-track minimum-time reference trajectory."""

from __future__ import annotations

from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table


def reference(
    track: str = typer.Option(..., "--track", help="Track name or file."),
    vehicle: str = typer.Option("lc500", "--vehicle", help="Preset name or vehicle TOML."),
    mu_limit: float = typer.Option(0.95, "--mu-limit", min=0.1, max=1.0,
                                   help="Fraction of the available friction to use."),
    mu_front: float = typer.Option(None, "--mu-front", min=0.05, max=3.0,
                                   help="Front friction (default: the vehicle's)."),
    mu_rear: float = typer.Option(None, "--mu-rear", min=0.05, max=3.0,
                                  help="Rear friction (default: the vehicle's)."),
    ds: float = typer.Option(3.0, "--ds", min=0.5, max=20.0, help="Grid step along s, m."),
    output: Path = typer.Option(..., "-o", "--output", help="Output .parquet (a .json "
                                                            "sidecar is written beside it)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Solve even if cached."),
) -> None:
    """Solve the periodic minimum-time lap on the 11-state model (IPOPT) and write it."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from lapkit.errors import InputError
    from lapkit.fileio import check_writable
    from lapkit.reference import ReferenceSettings, compute_reference, sidecar_path
    from lapkit.track import load_track
    from lapkit.vehicle import resolve_vehicle

    if output.suffix.lower() != ".parquet":
        raise InputError("output must end in .parquet", output)
    check_writable(output, force=force)
    check_writable(sidecar_path(output), force=force)
    track_obj = load_track(track)
    vehicle_obj = resolve_vehicle(vehicle)
    settings = ReferenceSettings(ds_m=ds, mu_limit=mu_limit, mu_front=mu_front,
                                 mu_rear=mu_rear)
    with Progress(SpinnerColumn(), TextColumn("[bold]IPOPT[/bold] {task.description}"),
                  TimeElapsedColumn(), console=console, transient=True) as bar:
        task = bar.add_task(f"building the problem for {track_obj.name} …", total=None)

        def report(iteration: int, objective: float) -> None:
            bar.update(task, description=f"iteration {iteration:4d}  objective {objective:9.3f}")

        ref, cached = compute_reference(track_obj, vehicle_obj, settings, progress=report,
                                        use_cache=not no_cache)
    ref.save(output, force=force)
    m = ref.metadata
    rows = [
        ("lap time", f"{m['lap_time_s']:.3f} s"),
        ("top speed", f"{m['top_speed_mps']:.1f} m/s ({3.6 * m['top_speed_mps']:.0f} km/h)"),
        ("max combined", f"{m['max_combined_g']:.3f} g"),
        ("time braking", f"{m['time_braking_s']:.1f} s"),
        ("max utilisation f/r", f"{m['max_utilisation_front']:.4f} / "
                                f"{m['max_utilisation_rear']:.4f} (limit {m['mu_limit']})"),
        ("solver", f"{m['status']}, {m['iterations']} iterations, {m['wall_time_s']:.1f} s"
                   + (" (cached)" if cached else "")),
        ("grid", f"{m['n_nodes']} nodes, ds = {m['ds_m']:.3f} m"),
        ("written", f"{output} + {sidecar_path(output).name}"),
    ]
    console.print(key_value_table(f"reference {m['track']} · {m['vehicle']}", rows))
