"""``lapkit replay``: the adaptive NMPC and the UKF open loop against a session table."""

from __future__ import annotations

from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table


def replay(
    sessions: list[Path] = typer.Argument(..., help="Session table(s) from `lapkit ingest` "
                                          "(.parquet); several: each replayed whole as one "
                                          "task, into the folder -o."),
    reference: Path = typer.Option(..., "--reference", help="Reference lap from "
                                   "`lapkit reference` (.parquet), of the session's track."),
    vehicle: str = typer.Option(None, "--vehicle", help="Preset name or vehicle TOML "
                                "(default: the reference's vehicle)."),
    config: str = typer.Option("rti-hpipm", "--config", help="NMPC solver configuration "
                               "(lapkit.nmpc.PRESETS; paper = the paper's IPOPT)."),
    rate_hz: float = typer.Option(20.0, "--rate-hz", help="Replay instants per second."),
    ukf: bool = typer.Option(True, "--ukf/--no-ukf", help="Feed the NMPC the UKF's friction "
                             "estimate (else the vehicle's friction or --mu-init)."),
    mu_init: float = typer.Option(None, "--mu-init", min=0.3, max=1.6,
                                  help="Initial (or, with --no-ukf, fixed) friction."),
    mu_limit: float = typer.Option(0.95, "--mu-limit", min=0.1, max=1.0,
                                   help="Fraction of the estimated friction the NMPC uses."),
    ukf_noise: Path = typer.Option(None, "--ukf-noise", help="The UKF's process noise from "
                                   "`lapkit calibrate --only ukf` (its .calibration.json)."),
    lap: int = typer.Option(None, "--lap", help="Replay only this lap of the session."),
    from_s: float = typer.Option(None, "--from-s", help="Replay only the track from here, "
                                 "m (on every lap; with --lap, on that lap)."),
    to_s: float = typer.Option(None, "--to-s", help="... to here, m (across the line "
                               "when smaller than --from-s)."),
    workers: int = typer.Option(1, "--workers", min=1, max=64,
                                help="One session: segments with a warm-up overlap, each a "
                                     "Dask task on its own worker process (local unless "
                                     "--scheduler). Several: sessions at once."),
    scheduler: str = typer.Option(None, "--scheduler", help="Run the segments on an existing "
                                  "Dask cluster: tcp://HOST:8786 or a scheduler file (the "
                                  "workers must read the session and reference files)."),
    output: Path = typer.Option(..., "-o", "--output", help="Per-solve table (.parquet); "
                                ".plans.parquet, .ukf.parquet and .json are written beside. "
                                "With several sessions: a folder (STEM.replay.parquet each)."),
    force: bool = typer.Option(False, "--force", help="Overwrite existing outputs."),
) -> None:
    """Replay a log: what lapkit's NMPC and UKF would have done at every instant."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from lapkit.calibrate.output import read_ukf_noise
    from lapkit.errors import InputError
    from lapkit.fileio import refuse_inputs
    from lapkit.ingest.session import Session
    from lapkit.reference import Reference
    from lapkit.replay import ReplaySettings, replay_session, write_replay
    from lapkit.replay.output import check_outputs
    from lapkit.vehicle import resolve_vehicle

    settings = ReplaySettings(config=config, rate_hz=rate_hz, ukf=ukf, mu_init=mu_init,
                              mu_limit=mu_limit, lap=lap, from_s_m=from_s, to_s_m=to_s,
                              ukf_process_noise_psd=read_ukf_noise(ukf_noise))
    if len(sessions) > 1:
        _replay_many(sessions, reference, output, settings, vehicle=vehicle, force=force,
                     workers=workers, scheduler=scheduler)
        return
    session = sessions[0]
    outputs = check_outputs(output, force=force)
    refuse_inputs(outputs.values(), [session, session.with_suffix(".json"), reference,
                                     reference.with_suffix(".json")])
    sess = Session.load(session)
    if getattr(sess.track, "flat", False):
        raise InputError("a flat-plane session has no track to drive: replay needs a track "
                         "(ingest the log with --track NAME)", source=session)
    ref = Reference.load(reference)
    vehicle_spec = vehicle or ref.metadata.get("vehicle") or "lc500"
    vehicle_obj = resolve_vehicle(vehicle_spec)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[info]}"))
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("replay", total=None, info="UKF and NMPC set-up")

        def report(d: dict) -> None:
            rtf = d["log_s"] / d["wall_s"] if d["wall_s"] > 0 else 0.0
            bar.update(task, completed=d["done"], total=d["total"],
                       info=f"t {d['t_s']:6.1f} s  {rtf:4.1f}x real time")

        try:
            result = replay_session(sess, ref, vehicle_obj, settings, session_path=session,
                                    reference_path=reference, vehicle_spec=vehicle_spec,
                                    workers=workers, scheduler=scheduler, progress=report)
        except KeyboardInterrupt:
            console.print("[red]interrupted[/]: nothing written")
            raise typer.Exit(130) from None
    paths = write_replay(result, output, force=force)
    ov = result.meta["overall"]
    rows = [("solves", f"{ov['solves']} ({ov['skipped']} skipped)"),
            ("solve time (whole call)", f"{ov['solve_ms_mean']:.1f} ± {ov['solve_ms_std']:.1f} ms"
             f" (median {ov['solve_ms_median']:.1f}, p99 {ov['solve_ms_p99']:.1f}, max "
             f"{ov['solve_ms_max']:.1f}); paper 31.3 ± 6.7 ms"),
            ("iterations", f"{ov['iterations_mean']:.1f} ± {ov['iterations_std']:.1f}; "
             "paper 15.7 ± 3.1"),
            ("failures", f"{ov['failures']} ({100 * ov['failure_share']:.1f} %), longest gap "
             f"{ov['longest_gap_m']:.1f} m"),
            ("real-time factor", f"{result.meta['real_time_factor']:.2f}x"),
            ("written", f"{paths['solves']} + .plans.parquet, .ukf.parquet, .json")]
    ag = result.meta["agreement"]
    if ag["steer_cmd_rad"]["n"]:
        rows.insert(4, ("plan vs logged commands (median/p95)",
                        f"steer {ag['steer_cmd_rad']['median']:.4f}/"
                        f"{ag['steer_cmd_rad']['p95']:.4f} rad, drive "
                        f"{ag['drive_torque_cmd_nm']['median']:.0f}/"
                        f"{ag['drive_torque_cmd_nm']['p95']:.0f} N m, brake f "
                        f"{ag['brake_torque_front_cmd_nm']['median']:.0f}/"
                        f"{ag['brake_torque_front_cmd_nm']['p95']:.0f} N m"))
    console.print(key_value_table(f"replay {sess.track.name} · {vehicle_obj.name} · {config}",
                                  rows))
    for w in result.meta["warnings"]:
        console.print(f"[yellow]warning:[/] {w}")



def _replay_many(sessions, reference, folder: Path, settings, *, vehicle, force, workers,
                 scheduler) -> None:
    """Several sessions: each a task, into ``folder`` (lapkit.replay.batch)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from lapkit.fileio import refuse_inputs
    from lapkit.ingest.session import Session
    from lapkit.reference import Reference
    from lapkit.replay.batch import batch_output, check_batch, replay_many
    from lapkit.replay.output import output_paths
    from lapkit.replay.session_replay import check_reference

    check_batch(sessions, folder)
    ref = Reference.load(reference)
    for s in sessions:  # every input read and checked before any work
        check_reference(Session.load(s), ref, str(reference))
        refuse_inputs(output_paths(batch_output(folder, s)).values(),
                      [s, s.with_suffix(".json"), reference, reference.with_suffix(".json")])
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[info]}"))
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("replay", total=len(sessions), info="starting the workers")

        def report(done: int, total: int, key: str) -> None:
            bar.update(task, completed=done, total=total, info=Path(key).name if key else "")

        outcomes = replay_many(list(sessions), reference, folder, settings, vehicle=vehicle,
                               force=force, workers=workers, scheduler=scheduler,
                               progress=report)
    rows = []
    for o in outcomes:
        if o.skipped:
            rows.append((o.session.name, f"already written: {o.output} (--force to redo)"))
        elif o.error is not None:
            rows.append((o.session.name, f"[red]failed[/]: {o.error}"))
        else:
            st = o.stats
            rows.append((o.session.name, f"{st['solves']} solves, median "
                                         f"{st['solve_ms_median']:.1f} ms, {st['failures']} "
                                         f"failed, {st['real_time_factor']:.2f}x real time → "
                                         f"{o.output}"))
    console.print(key_value_table(f"replay {len(sessions)} sessions · {settings.config}", rows))
    if any(o.error is not None for o in outcomes):
        raise typer.Exit(1)
