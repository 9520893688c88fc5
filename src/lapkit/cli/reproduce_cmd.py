"""``lapkit reproduce``: the paper's comparative experiments in simulation, beside its
numbers (docs/reproduce.md)."""

from __future__ import annotations

from pathlib import Path

import typer

from lapkit.cli.output import console, key_value_table


def reproduce(
    experiments: str = typer.Argument("all", help="all, or a comma list: E1,E2,…,E6."),
    output: Path = typer.Option(..., "-o", "--output", help="Folder for reproduction.md, "
                                ".html, findings.json (runs are kept in OUT/runs/)."),
    runs: Path = typer.Option(None, "--runs", help="Where the runs are stored and reused "
                              "(default OUT/runs; pages for single experiments can share "
                              "the runs of 'all')."),
    quick: bool = typer.Option(False, "--quick", help="Shortened runs (a first look; the "
                               "numbers are not the experiment's)."),
    workers: int = typer.Option(None, "--workers", min=1, max=256, help="Worker processes "
                                "(default: the core count; 1: in this process)."),
    scheduler: str = typer.Option(None, "--scheduler", help="A Dask scheduler address "
                                  "(tcp://HOST:8786) or scheduler file, instead of local "
                                  "workers."),
    solver: str = typer.Option(None, "--solver", help="NMPC configuration of every run "
                               "(default: the simulator's)."),
    seed: int = typer.Option(0, "--seed", help="Sensor-noise seed (E5 uses 1 and 2)."),
    force: bool = typer.Option(False, "--force", help="Overwrite the pages (stored runs with "
                               "the same settings are reused either way)."),
) -> None:
    """Rerun the paper's experiments E1–E6 and write their table and figures."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from lapkit.errors import InputError
    from lapkit.fileio import check_writable
    from lapkit.nmpc import PRESETS
    from lapkit.reproduce.run import ReproduceSettings, output_paths
    from lapkit.reproduce.run import reproduce as run
    from lapkit.reproduce.specs import ExperimentId
    from lapkit.sim.loop import SimSettings

    chosen = tuple(ExperimentId.parse(experiments))
    if solver is not None and solver not in PRESETS:
        raise InputError(f"unknown configuration (known: {', '.join(PRESETS)})",
                         source="--solver")
    if output.exists() and not output.is_dir():
        raise InputError("the output must be a folder", source=output)
    for path in output_paths(output).values():  # before any work
        check_writable(path, force=force)
    base = SimSettings(seed=seed) if solver is None else SimSettings(seed=seed, solver=solver)
    settings = ReproduceSettings(experiments=chosen, quick=quick, base=base)
    columns = (TextColumn("[bold]{task.description}"), BarColumn(),
               TextColumn("{task.completed}/{task.total} {task.fields[info]}"),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("reproduce", total=None, info="placing the experiments")

        def report(key: str, done: int, total: int) -> None:
            bar.update(task, completed=done, total=total, info=key)

        result = run(settings, output, force=force, workers=workers, scheduler=scheduler,
                     runs_dir=runs, progress=report)
    rows = []
    for f in result["findings"]:
        if f["comparison"]:
            sign = {True: "same sign", False: "[red]other sign[/]", None: "—"}[f["same_sign"]]
            rows.append((f"{f['experiment']} {f['quantity']}",
                         f"paper {_paper(f)}, lapkit {_num(f['lapkit'])} {f['unit']}"
                         f" ({sign})"))
    for key, why in result["failed"].items():
        rows.append((f"[red]failed[/] {key}", why))
    rows.append(("written", ", ".join(str(p) for p in result["written"])))
    console.print(key_value_table("reproduce " + ",".join(e.value for e in chosen), rows))
    if result["failed"]:
        raise typer.Exit(1)


def _num(value) -> str:
    return "—" if value is None else f"{value:.3g}"


def _paper(row: dict) -> str:
    if row["sign_only"] and row["paper"] is not None:
        return "> 0" if row["paper"] > 0 else "< 0"
    return _num(row["paper"])
