"""``lapkit calibrate``: sessions → a refined vehicle TOML with its fit record."""

from __future__ import annotations

import os
from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table


def calibrate(
    sessions: list[Path] = typer.Argument(..., help="Session tables from `lapkit ingest` "
                                          "(.parquet): laps, manoeuvres, any mix."),
    vehicle: str = typer.Option("lc500", "--vehicle", help="The vehicle to refine: a preset "
                                "name or a vehicle TOML (written as the output's base)."),
    only: str = typer.Option("k,tyres", "--only", help="What to fit, comma-separated: k, "
                             "tyres, ukf (the UKF's process noise by L-BFGS, minutes)."),
    workers: int = typer.Option(None, "--workers", min=1, max=64, help="Processes for the "
                                "UKF tuning (default: the core count)."),
    laps: str = typer.Option(None, "--laps", help="Use only these laps, e.g. 1,2."),
    output: Path = typer.Option(..., "-o", "--output", help="The vehicle file (.toml); "
                                ".calibration.json and the fit figures (.png) beside it."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
) -> None:
    """Fit the load-transfer constant k and the tyres per axle from logs."""
    from lapkit.calibrate import Part, check_calibration_outputs, write_calibration
    from lapkit.calibrate import calibrate as run
    from lapkit.errors import InputError
    from lapkit.ingest.session import Session
    from lapkit.vehicle import resolve_vehicle
    from lapkit.vehicle.params import list_presets

    try:
        parts = {Part(p.strip()) for p in only.split(",") if p.strip()}
    except ValueError:
        raise InputError(f"unknown part in {only!r} (known: "
                         f"{', '.join(p.value for p in Part)})", source="--only") from None
    if vehicle in list_presets():
        base = vehicle
    elif vehicle.lower().endswith(".toml"):
        # the output inherits from the file: its path as seen from the output's folder
        base = os.path.relpath(Path(vehicle).resolve(), output.resolve().parent)
    else:
        raise InputError("not a preset (" + ", ".join(list_presets()) + ") nor a vehicle "
                         "file (.toml)", source="--vehicle")
    vehicle_obj = resolve_vehicle(vehicle)
    lap_set = None
    if laps:
        try:
            lap_set = {int(v) for v in laps.split(",") if v.strip()}
        except ValueError:
            raise InputError(f"not a list of lap numbers: {laps!r}", source="--laps") from None
    check_calibration_outputs(output, force=force)
    loaded = []
    for path in sessions:
        s = Session.load(path)
        if lap_set is not None:
            keep = s.table["lap"].isin(sorted(lap_set)).to_numpy()
            if not keep.any():
                raise InputError(f"no lap {sorted(lap_set)} in the session", source=path)
            s = Session(s.table[keep].reset_index(drop=True), s.laps, s.meta, s.track)
        loaded.append((path.stem, s))
    with console.status("calibrate: fitting"):
        result = run(loaded, vehicle_obj, base=base, parts=parts,
                     ukf_workers=workers)
    for why in result.skipped.values():
        console.print(f"[yellow]note:[/] {why}")
    paths = write_calibration(result, output, force=force)
    rows = [(fit.key, fit_summary(fit)) for fit in result.fits]
    rows.append(("written", ", ".join(str(p) for p in paths.values())))
    console.print(key_value_table(f"calibrate {vehicle} · {len(loaded)} session(s)", rows))


def fit_summary(fit) -> str:
    """One line per fitted parameter: value and interval, the bound the data support, or
    (when nothing bounds it) what the data lacked."""
    if fit.identified and fit.interval_95 is not None:
        lo, hi = fit.interval_95
        return (f"{fit.value:.5g} {fit.unit} (95 % {lo:.4g}–{hi:.4g}; prior "
                f"{fit.prior:.4g})")
    if fit.identified:
        return f"{fit.value:.4g} {fit.unit} (prior {fit.prior:.4g})"
    if fit.bound is not None:
        sign = "≥" if fit.bound_kind == "lower" else "≤"
        return f"not identified: {sign} {fit.bound:.3f} (prior {fit.prior:.4g})"
    return f"{fit.note} (prior {fit.prior:.4g})"
