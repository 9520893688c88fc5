"""Many logs at once: ``lapkit replay A.parquet B.parquet … -o FOLDER/`` replays each session
whole as one task of lapkit's execution layer (:mod:`lapkit.scale`: local worker processes or
a Dask cluster), each written to ``FOLDER/<session stem>.replay.parquet`` (+ its sidecars) as
it finishes. A session that fails is recorded with its error and the others go on; a rerun
skips the sessions whose replay is already written (pass ``--force`` to redo them)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from lapkit.replay.run import ReplaySettings


def batch_output(folder: Path, session: Path) -> Path:
    """Where the replay of ``session`` goes in ``folder``."""
    return Path(folder) / f"{Path(session).stem}.replay.parquet"


def check_batch(sessions: list[Path], folder: Path) -> None:
    """Refuse, before any work, an output that is not a folder and two sessions whose replays
    would get one name."""
    from lapkit.errors import InputError

    if Path(folder).suffix == ".parquet" or Path(folder).is_file():
        raise InputError("with several sessions the output is a folder (each replay is "
                         "written there as STEM.replay.parquet)", source=folder)
    stems = [Path(s).stem for s in sessions]
    if len(set(stems)) != len(stems):
        dup = next(s for s in stems if stems.count(s) > 1)
        raise InputError(f"two sessions named {dup!r}: their replays would share a name",
                         source=folder)


def replay_file(*, session: str, reference: str, vehicle: str | None,
                settings: ReplaySettings, output: str, force: bool) -> dict:
    """A worker's task: replay one session file and write its four files; returns the
    run's overall statistics (a small dict)."""
    from lapkit.ingest.session import Session
    from lapkit.reference import Reference
    from lapkit.replay.output import write_replay
    from lapkit.replay.session_replay import replay_session
    from lapkit.vehicle import resolve_vehicle

    sess, ref = Session.load(session), Reference.load(reference)
    spec = vehicle or ref.metadata.get("vehicle") or "lc500"
    result = replay_session(sess, ref, resolve_vehicle(spec), settings,
                            session_path=session, reference_path=reference, vehicle_spec=spec)
    write_replay(result, output, force=force)
    ov = result.meta["overall"]
    return {"session": session, "output": output, "solves": ov["solves"],
            "failures": ov["failures"], "solve_ms_median": ov["solve_ms_median"],
            "real_time_factor": result.meta["real_time_factor"]}


@dataclass
class BatchOutcome:
    """One session of a batch: its output, and the statistics or the error."""

    session: Path
    output: Path
    stats: dict | None = None
    error: str | None = None
    skipped: bool = False  #: already written (no --force)


def replay_many(sessions: list[Path], reference: Path, folder: Path, settings: ReplaySettings,
                *, vehicle: str | None = None, force: bool = False,
                workers: int | None = None, scheduler: str | None = None,
                progress: Callable[[int, int, str], None] | None = None
                ) -> list[BatchOutcome]:
    """Replay every session (one task each); see the module docstring."""
    from lapkit.replay.output import output_paths
    from lapkit.scale import Task, run_tasks

    check_batch(sessions, folder)
    folder.mkdir(parents=True, exist_ok=True)
    outcomes, tasks = [], []
    for s in sessions:
        out = batch_output(folder, s)
        written = all(p.exists() for p in output_paths(out).values())
        outcomes.append(BatchOutcome(Path(s), out, skipped=written and not force))
        if not outcomes[-1].skipped:
            tasks.append(Task(str(s), replay_file, {
                "session": str(s), "reference": str(reference), "vehicle": vehicle,
                "settings": settings, "output": str(out), "force": True}))
    if tasks:
        def report(p) -> None:
            if progress is not None:
                progress(p.done, p.total, p.outcome.key if p.outcome is not None else "")

        run = run_tasks(tasks, workers=workers, scheduler=scheduler, progress=report)
        for o in outcomes:
            r = run.outcomes.get(str(o.session))
            if r is not None:
                o.stats, o.error = (r.value, None) if r.ok else (None, r.error)
    return outcomes
