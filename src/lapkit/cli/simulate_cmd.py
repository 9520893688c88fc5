"""``lapkit simulate``: closed-loop NMPC + UKF laps (or calibration manoeuvres) on the plant,
written as the logs a real car records. ``--vehicle`` is the model the NMPC, the low level and
the UKF believe, ``--plant`` the true car the four-wheel plant simulates (default: the same)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table


def simulate(
    track: str = typer.Option("thunderhill_west", "--track", help="Track name or file."),
    vehicle: str = typer.Option("lc500", "--vehicle",
                                help="The model the controller and UKF believe: preset name "
                                     "or vehicle TOML."),
    plant: str = typer.Option(None, "--plant",
                              help="The true car the plant simulates: preset name or vehicle "
                                   "TOML (e.g. base = \"lc500\" + overrides; default: "
                                   "--vehicle)."),
    laps: float = typer.Option(2.0, "--laps", min=0.01, max=50, help="Laps to drive."),
    distance: float = typer.Option(None, "--distance", min=1.0,
                                   help="Drive this many metres instead of --laps."),
    controller: str = typer.Option("adaptive", "--controller",
                                   help="adaptive (UKF feeds the NMPC) or fixed."),
    mu_init: float = typer.Option(None, "--mu-init", min=0.3, max=1.6,
                                  help="Initial friction guess (default: the vehicle's)."),
    mu_init_front: float = typer.Option(None, "--mu-init-front", min=0.3, max=1.6,
                                        help="Initial front friction (overrides --mu-init)."),
    mu_init_rear: float = typer.Option(None, "--mu-init-rear", min=0.3, max=1.6,
                                       help="Initial rear friction (overrides --mu-init)."),
    static_brake_ratio: float = typer.Option(None, "--static-brake-ratio", min=0.05, max=20.0,
                                             help="Impose τ_f/τ_r = R with load transfer off "
                                                  "in the controller (else dynamic balance)."),
    no_tau_bb: bool = typer.Option(False, "--no-tau-bb", help="The controller's model "
                                   "without the brake-split yaw moment τ_bb."),
    no_load_transfer: bool = typer.Option(False, "--no-load-transfer", help="The "
                                          "controller's model without load transfer."),
    mu_profile: str = typer.Option("nominal", "--mu-profile",
                                   help="True friction: nominal, drop or a TOML table."),
    mu_limit: float = typer.Option(0.95, "--mu-limit", min=0.1, max=1.0,
                                   help="Fraction of the estimated friction the NMPC uses."),
    reference_mu_limit: float = typer.Option(None, "--reference-mu-limit", min=0.1, max=1.0,
                                             help="μ_lim of the reference lap (default: "
                                                  "--mu-limit). A new value solves a "
                                                  "reference (≈ 110 s, then cached); a "
                                                  "sweep over --mu-limit may hold it."),
    solver: str = typer.Option("rti-hpipm", "--solver",
                               help="NMPC solver configuration (lapkit.nmpc.PRESETS; default "
                                    "the real-time iteration, ≈ 3× real time; ipopt-warm: the "
                                    "converged interior point, ≈ 10× slower)."),
    seed: int = typer.Option(0, "--seed", help="Sensor-noise seed."),
    manoeuvre: str = typer.Option(None, "--manoeuvre",
                                  help="steps | ramp-steer: open-loop calibration run."),
    duration: float = typer.Option(None, "--duration", min=0.01,
                                   help="Stop after this much simulated time, s."),
    output: Path = typer.Option(..., "-o", "--output",
                                help="Log file (.mcap, .bag, .ncom, .log, NAME_ros2/)."),
    all_formats: bool = typer.Option(False, "--all-formats",
                                     help="Also write every other format beside it."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
) -> None:
    """Drive the four-wheel plant with the NMPC (+ UKF) and write what the car logs."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from lapkit.errors import InputError, ParameterError
    from lapkit.fileio import atomic_path, check_writable, jsonable
    from lapkit.logs import write_log
    from lapkit.sim.friction import load_profile
    from lapkit.sim.record import summarise, to_rundata
    from lapkit.track import load_track
    from lapkit.vehicle import resolve_vehicle

    if controller not in ("adaptive", "fixed"):
        raise InputError("--controller must be adaptive or fixed")
    if manoeuvre is not None and manoeuvre not in ("steps", "ramp-steer"):
        raise InputError("--manoeuvre must be steps or ramp-steer")
    from lapkit.nmpc import PRESETS

    if manoeuvre is None and solver not in PRESETS:
        raise InputError(f"--solver: unknown configuration (known: {', '.join(PRESETS)})")
    targets = output_paths(output, all_formats=all_formats)
    summary_path = targets[-1]
    for path in targets:  # every output, before any work
        check_writable(path, force=force)
    track_obj = load_track(track)
    vehicle_obj = resolve_vehicle(vehicle)
    if plant is None:
        plant_obj = vehicle_obj
    else:
        try:
            plant_obj = resolve_vehicle(plant)
        except ParameterError as err:
            raise ParameterError(f"--plant: {err}") from None
    # the true friction is the plant's (nominal = its μ_f, μ_r; drop and scale tables multiply it)
    profile = load_profile(mu_profile, plant_obj, track_obj.length_m)

    columns = (TextColumn("[bold]{task.description}"), BarColumn(),
               TextColumn("{task.fields[info]}"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        if manoeuvre is not None:
            from lapkit.sim.manoeuvre import ManoeuvreSettings, simulate_manoeuvre

            task = bar.add_task(f"manoeuvre {manoeuvre}", total=1.0, info="")

            def report_m(d):
                bar.update(task, completed=d["t_s"] / d["end_t_s"],
                           info=f"t {d['t_s']:6.1f} s  V {d['speed_mps']:5.1f} m/s  "
                                f"{d['phase']}")

            result = simulate_manoeuvre(vehicle_obj,
                                        ManoeuvreSettings(kind=manoeuvre, seed=seed,
                                                          duration_s=duration),
                                        friction=profile, progress=report_m,
                                        plant_vehicle=plant_obj)
        else:
            from lapkit.reference import ReferenceSettings, compute_reference
            from lapkit.sim.loop import SimSettings, simulate_closed_loop

            task = bar.add_task("reference", total=1.0, info="solving / loading the reference")
            ref_mu = mu_limit if reference_mu_limit is None else reference_mu_limit
            reference, _ = compute_reference(track_obj, vehicle_obj,
                                             ReferenceSettings(mu_limit=ref_mu))
            bar.update(task, description="simulate", info="building the NMPC")
            settings = SimSettings(laps=laps, distance_m=distance, controller=controller,
                                   mu_init=mu_init, mu_init_front=mu_init_front,
                                   mu_init_rear=mu_init_rear, mu_limit=mu_limit,
                                   solver=solver, seed=seed, max_time_s=duration,
                                   tau_bb=not no_tau_bb,
                                   load_transfer=not (no_load_transfer
                                                      or static_brake_ratio is not None),
                                   static_brake_ratio=static_brake_ratio)

            def report(d):
                bar.update(task, completed=d["s_m"] / d["end_s_m"],
                           info=f"t {d['t_s']:6.1f} s  lap {d['lap']}  "
                                f"V {d['speed_mps']:5.1f} m/s  solve mean "
                                f"{d['solve_mean_ms']:5.1f} / max {d['solve_max_ms']:5.1f} ms"
                                f"  μ̂ {d['mu_est'][0]:.3f}/{d['mu_est'][1]:.3f}")

            result = simulate_closed_loop(vehicle_obj, track_obj, reference, settings,
                                          friction=profile, progress=report,
                                          plant_vehicle=plant_obj)
        bar.update(task, description="writing", info=str(output))
        run = to_rundata(result, track_obj, vehicle_obj, seed=seed,
                         flat=manoeuvre is not None)
        written = [write_log(path, run, force=force) for path in targets[:-1]]
    summary = summarise(result, track_obj, vehicle_obj) if manoeuvre is None else {
        "duration_s": float(result.samples["t_s"][-1]), "manoeuvre": manoeuvre}
    vehicles = result.meta["vehicles"]
    if manoeuvre is None:
        summary["reference_mu_limit"] = ref_mu
    summary.update(meta={k: v for k, v in result.meta.items() if k != "plant"},
                   friction_profile=profile.describe(), written=[str(p) for p in written],
                   vehicle={**vehicles["model"], "source": vehicle},
                   plant={**vehicles["plant"], "source": vehicle if plant is None else plant,
                          "is_model": vehicles["plant_is_model"],
                          "differs": vehicles["plant_differs"]})
    with atomic_path(summary_path, force=force) as tmp:
        tmp.write_text(json.dumps(jsonable(summary), indent=1, default=str) + "\n")
    rows = [(k, f"{v:.4g}" if isinstance(v, float) else str(v)) for k, v in summary.items()
            if k not in ("meta", "written", "vehicle", "plant")]
    rows.append(("model vehicle", _identity(summary["vehicle"])))
    rows.append(("plant (true car)", "= model" if vehicles["plant_is_model"]
                 else _identity(summary["plant"])))
    rows.append(("written", ", ".join(str(p) for p in written) + f" + {summary_path.name}"))
    title = f"simulate {track_obj.name} · {vehicle_obj.name}"
    if not vehicles["plant_is_model"]:
        title += f" (plant {plant_obj.name})"
    console.print(key_value_table(title, rows))


#: the log formats by how the output is named (as lapkit.logs.write_log reads the name)
_SUFFIXES = (".mcap", ".bag", ".ncom", ".log", ".asc", ".blf")
_FOLDERS = ("_ros2mcap", "_ros2")
#: what --all-formats writes beside the output (the names of lapkit.logs.write_all)
_ALL_FORMATS = (".mcap", ".bag", "_ros2", "_ros2mcap", ".ncom", ".log")


def output_paths(output: Path, *, all_formats: bool = False) -> list[Path]:
    """Every file ``simulate -o output`` writes: the log, with ``all_formats`` every other
    format beside it (``STEM.mcap``, ``STEM.bag``, ``STEM_ros2/``, ``STEM_ros2mcap/``,
    ``STEM.ncom``, ``STEM.log``), and last ``OUTPUT.summary.json``. A name that no log
    writer takes is refused here, before the simulation."""
    from lapkit.errors import InputError

    name = output.name
    own = next((f for f in _FOLDERS if name.endswith(f)), None)  # the output's format
    if own is not None:
        stem = name[: -len(own)]
    elif output.suffix.lower() in _SUFFIXES:
        stem, own = name[: -len(output.suffix)], output.suffix.lower()
    elif output.suffix == "":
        stem, own = name, "_ros2"  # write_log's sqlite3 bag folder: no STEM_ros2 beside it
    else:
        raise InputError("no log format ends in "
                         f"{output.suffix!r} (.mcap, .bag, .ncom, .log, .asc, .blf, "
                         "NAME_ros2/, NAME_ros2mcap/)", source=output)
    paths = [output]
    if all_formats:
        paths += [output.with_name(stem + end) for end in _ALL_FORMATS if end != own]
    return [*paths, output.with_name(name + ".summary.json")]


def _identity(entry: dict) -> str:
    """``name (sha256 12 digits)`` and, for a plant, what differs from the model."""
    text = f"{entry['name']} ({entry['sha256'][:12]})"
    differs = entry.get("differs")
    if differs:
        text += ": " + ", ".join(f"{k} {v['model']:.4g} → {v['plant']:.4g}"
                                 if isinstance(v["model"], float) else k
                                 for k, v in differs.items())
    return text
