"""``lapkit sweep``: a grid of closed-loop simulations on Dask, one row of numbers per point."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table


def sweep(
    grid: Path = typer.Argument(..., help="Sweep file (TOML): top-level settings, a \\[grid] "
                                "table of lists and/or \\[\\[points]] (docs/scale.md)."),
    output: Path = typer.Option(..., "-o", "--output", help="One row per point (.parquet); "
                                "finished points are kept in OUTPUT.parts/ until the end."),
    workers: int = typer.Option(None, "--workers", min=1, max=1024,
                                help="Local worker processes (default: the core count)."),
    scheduler: str = typer.Option(None, "--scheduler", help="An existing Dask cluster: "
                                  "tcp://HOST:8786 or a scheduler file."),
    force: bool = typer.Option(False, "--force", help="Start afresh: drop the stored points "
                               "and overwrite the output."),
) -> None:
    """Simulate every point of a grid (Dask workers); a rerun resumes where it stopped."""
    from lapkit.errors import InputError, OutputExistsError
    from lapkit.fileio import refuse_inputs
    from lapkit.scale import ClusterSettings, ResultStore, parts_dir_for
    from lapkit.scale.grid import load_grid
    from lapkit.scale.sweep import resolve_inputs

    if output.suffix != ".parquet":
        raise InputError("the output must end in .parquet", source=output)
    refuse_inputs([output], [grid])
    points = load_grid(grid)  # the whole grid, checked before anything runs
    inputs = resolve_inputs(points)  # and every track, vehicle and friction profile it names
    cluster = ClusterSettings(workers=workers, scheduler=scheduler)
    store = ResultStore(parts_dir_for(output))
    if output.exists() and not force:
        import pandas as pd

        try:
            before = pd.read_parquet(output, columns=["task_key", "task_status"])
        except Exception:
            before = None
        if before is None or set(before["task_key"]) != set(points.keys):
            raise OutputExistsError(f"{output}: exists (not this grid's sweep); pass --force "
                                    "to overwrite")
        if (before["task_status"] == "ok").all():
            console.print(f"all {len(before)} points are in {output}: nothing to run "
                          "(--force to run them again)")
            return
    if force:
        store.clear()
    try:
        run, startup_s = _connect_prepare_run(points, inputs, cluster, store, scheduler)
    except KeyboardInterrupt:
        console.print(f"[red]interrupted[/]: {len(store.done_keys())} points kept in "
                      f"{store.folder}; run the same command again to resume")
        raise typer.Exit(130) from None
    _finish(run, points, store, grid, output, scheduler, startup_s)


def _connect_prepare_run(points, inputs, cluster, store, scheduler):
    """Reach (or start) the cluster first — an unreachable scheduler fails before any
    reference is solved —, then the references and the tasks, then the run."""
    from lapkit.scale import open_client
    from lapkit.scale.sweep import prepare

    with contextlib.ExitStack() as stack:
        t0 = time.perf_counter()
        with console.status("starting the workers" if scheduler is None else
                            f"connecting to {scheduler}"):
            client = stack.enter_context(open_client(cluster))  # unreachable: fails here
        startup_s = time.perf_counter() - t0
        with console.status("loading the tracks, vehicles and references") as status:
            tasks = prepare(points, inputs, status=lambda text: status.update(text))
        return _run(tasks, client, store), startup_s


def _run(tasks, client, store):
    """The tasks on ``client`` with a progress bar (Ctrl-C: the finished points are kept)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from lapkit.scale import run_tasks

    columns = (TextColumn("[bold]sweep"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn())
    fractions: dict[str, float] = {}
    counts = {"done": 0, "failed": 0, "resumed": 0}
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("sweep", total=len(tasks), info="starting the workers")

        def redraw(info: str | None = None) -> None:
            running = sum(fractions.values())
            bar.update(task, completed=counts["done"] + running,
                       **({"info": info} if info is not None else {}))

        def on_progress(p) -> None:
            counts.update(done=p.done, failed=p.failed, resumed=p.resumed)
            if p.outcome is not None:
                fractions.pop(p.outcome.key, None)
            last = "" if p.outcome is None else (
                f"last {p.outcome.wall_s:.0f} s" if p.outcome.ok else "[red]last failed[/]")
            redraw(f"{p.failed} failed  {p.resumed} resumed  {last}")

        def on_event(ev: dict) -> None:
            fractions[ev["key"]] = float(ev.get("fraction", 0.0))
            redraw()

        return run_tasks(tasks, client=client, store=store, progress=on_progress,
                         on_event=on_event)


def _finish(run, points, store, grid: Path, output: Path, scheduler: str | None,
            startup_s: float) -> None:
    """Write the table, print the summary; exit 1 when a point failed."""
    table = store.write_table(points.keys, output, force=True)
    failed = run.failed
    if not failed:
        store.clear()  # every point is in the output; the parts are only for resuming
    ok = table[table["task_status"] == "ok"]
    rows = [("points", f"{len(points.points)} ({len(run.resumed)} resumed, "
                       f"{len(failed)} failed)"),
            ("workers", f"{run.workers}" + (f" on {scheduler}" if scheduler else " (local)")),
            ("wall time", f"{run.wall_s:.1f} s (+ {startup_s:.1f} s to start or reach the "
                          "cluster)"),
            ("per point (worker)", f"median {ok['task_wall_s'].median():.1f} s, peak memory "
                                   f"{ok['task_peak_rss_mib'].max():.0f} MiB"
             if len(ok) else "-"),
            ("written", str(output))]
    console.print(key_value_table(f"sweep {grid.name}", rows))
    for outcome in failed[:10]:
        console.print(f"[red]failed[/] {outcome.key}: {outcome.error}")
    if failed:
        console.print(f"{len(failed)} point(s) failed (task_error in {output.name}); run the "
                      "same command again to retry them")
        raise typer.Exit(1)
