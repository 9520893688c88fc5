"""``lapkit reproduce``: plan the experiments' runs, run what is not stored yet, and write
the page (``reproduction.md`` + ``.html``, ``findings.json``) into the output folder.

Runs are stored in ``OUT/runs/`` as they finish (:mod:`lapkit.reproduce.runs`); a rerun
with the same settings reuses them, so an interrupted ``all`` resumes where it stopped.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

from lapkit.fileio import atomic_path, check_writable, jsonable
from lapkit.reproduce import figures as fg
from lapkit.reproduce import findings as fd
from lapkit.reproduce.page import ExperimentPage, build_page, write_markdown
from lapkit.reproduce.runs import RunFrames, is_stored, run_and_store, stored
from lapkit.reproduce.solve_times import e6_file, e6_task
from lapkit.reproduce.specs import (
    E4_DROP_FACTORS,
    ExperimentId,
    Placement,
    RunSpec,
    experiment_runs,
)
from lapkit.sim.loop import SimSettings


@dataclass(frozen=True)
class ReproduceSettings:
    """What to rerun and how. ``base``: the settings every run starts from (the simulator's
    defaults); ``quick``: shortened runs (tests, a first look)."""

    experiments: tuple[ExperimentId, ...] = tuple(ExperimentId)
    quick: bool = False
    base: SimSettings = field(default_factory=SimSettings)
    track: str = "thunderhill_west"
    vehicle: str = "lc500"


def output_paths(out_dir: Path) -> dict[str, Path]:
    return {"md": out_dir / "reproduction.md", "html": out_dir / "reproduction.html",
            "json": out_dir / "findings.json"}


def plan(settings: ReproduceSettings):
    """The placement on the track and every run the chosen experiments need."""
    from lapkit.reference import ReferenceSettings, compute_reference
    from lapkit.track import load_track
    from lapkit.vehicle import resolve_vehicle

    track, vehicle = load_track(settings.track), resolve_vehicle(settings.vehicle)
    reference, _ = compute_reference(track, vehicle)
    place = Placement.of(reference, track)
    specs = [replace(s, track=settings.track, vehicle=settings.vehicle)
             for e in settings.experiments
             for s in experiment_runs(e, place, settings.base, quick=settings.quick)]
    # every μ_lim's reference solved (or loaded) here, once, before workers need it
    for mu_limit in sorted({s.settings.mu_limit for s in specs}):
        compute_reference(track, vehicle, ReferenceSettings(mu_limit=mu_limit))
    return place, vehicle, specs


def execute(tasks: list[tuple[str, Callable, dict]], *, workers: int | None,
            scheduler: str | None, progress: Callable[[str, int, int], None] | None) -> dict:
    """Run ``(key, function, kwargs)`` tasks: in this process when ``workers == 1`` and no
    scheduler is given, else through :mod:`lapkit.scale`. Returns {key: error text} of the
    tasks that failed."""
    failed: dict[str, str] = {}
    if workers == 1 and scheduler is None:
        for i, (key, fn, kwargs) in enumerate(tasks):
            if progress is not None:
                progress(key, i, len(tasks))
            fn(**kwargs)
        return failed
    from lapkit.scale import Task, run_tasks

    def report(p) -> None:
        if progress is not None:
            progress(p.outcome.key if p.outcome is not None else "", p.done, p.total)

    run = run_tasks([Task(key, fn, kwargs) for key, fn, kwargs in tasks],
                    workers=workers, scheduler=scheduler, progress=report)
    for outcome in run.failed:
        failed[outcome.key] = outcome.error
    return failed


def reproduce(settings: ReproduceSettings, out_dir: Path, *, force: bool = False,
              workers: int | None = 1, scheduler: str | None = None,
              runs_dir: Path | None = None,
              progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Run (or reuse) every run, compute the findings and write the page. Returns the
    findings as plain rows and the paths written. ``runs_dir``: where runs are stored
    (default ``out_dir/runs``; several pages may share one)."""
    from lapkit.errors import LapkitError

    paths = output_paths(out_dir)
    for p in paths.values():
        check_writable(p, force=force)
    place, vehicle, specs = plan(settings)
    runs_dir = Path(runs_dir) if runs_dir is not None else out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(s.key, run_and_store, {"spec": s, "folder": str(runs_dir)})
             for s in specs if not is_stored(runs_dir, s)]
    want_e6 = ExperimentId.E6 in settings.experiments
    if want_e6 and not (runs_dir / e6_file(settings.quick)).is_file():
        tasks.append(("E6", e6_task, {"folder": str(runs_dir), "quick": settings.quick,
                                      "track": settings.track, "vehicle": settings.vehicle}))
    failed = execute(tasks, workers=workers, scheduler=scheduler, progress=progress)
    runs: dict[str, RunFrames] = {}
    for s in specs:
        frames = stored(runs_dir, s)
        if frames is not None:
            runs[s.key] = frames
    parts = []
    by_experiment: dict[ExperimentId, list[RunSpec]] = {}
    for s in specs:
        by_experiment.setdefault(s.experiment, []).append(s)
    for e in settings.experiments:
        missing = [s.key for s in by_experiment.get(e, []) if s.key not in runs]
        if e is ExperimentId.E6:
            table_path = runs_dir / e6_file(settings.quick)
            if not table_path.is_file():
                parts.append(_failed_part(e, ["E6"], failed))
                continue
            table = pd.read_parquet(table_path)
            from lapkit.reproduce.solve_times import statistics

            parts.append(ExperimentPage(e, _setup(e, place, settings),
                                        fd.findings(e, runs, place, vehicle,
                                                    statistics(table)),
                                        [fg.e6_figure(table)]))
            continue
        if missing:
            parts.append(_failed_part(e, missing, failed))
            continue
        parts.append(ExperimentPage(e, _setup(e, place, settings),
                                    fd.findings(e, runs, place, vehicle),
                                    _figures(e, runs, place)))
    if all(not p.findings for p in parts):
        raise LapkitError("no experiment finished: "
                          + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    title = "lapkit beside the paper: the comparative experiments in simulation"
    report = build_page(parts, title=title, notes=_notes(settings, place))
    from lapkit.report.output import write_report

    write_report(report, paths["html"], force=force)
    write_markdown(report, paths["md"], force=force)
    rows = [{"experiment": f.experiment, "quantity": f.quantity, "paper": f.paper,
             "lapkit": f.lapkit, "unit": f.unit, "comparison": f.comparison,
             "sign_only": f.sign_only,
             "same_sign": f.same_sign, "ratio": f.ratio, "note": f.note}
            for p in parts for f in p.findings]
    with atomic_path(paths["json"], force=force) as tmp:
        tmp.write_text(json.dumps(jsonable({"findings": rows, "failed": failed,
                                            "placement": {"turn3": place.turn3.to_dict(),
                                                          "turn7": place.turn7.to_dict()},
                                            "quick": settings.quick}), indent=1) + "\n")
    report.close()
    return {"findings": rows, "failed": failed, "written": list(paths.values())}


def _figures(e: ExperimentId, runs, place) -> list:
    E = ExperimentId
    if e is E.E1:
        return fg.e1_figures(runs, place)
    if e is E.E2:
        return [fg.e2_figure(runs, place)]
    if e is E.E3:
        return [fg.e3_figure(runs)]
    if e is E.E4:
        return [fg.e4_figure(runs, place, f) for f in E4_DROP_FACTORS]
    return [fg.e5_figure(runs)]


def _failed_part(e: ExperimentId, missing: list[str], failed: dict) -> ExperimentPage:
    why = "; ".join(f"{k}: {failed.get(k, 'not run')}" for k in missing)
    return ExperimentPage(e, [f"Not reproduced: {why}"], [])


def _setup(e: ExperimentId, place: Placement, settings: ReproduceSettings) -> list[str]:
    E = ExperimentId
    t3, t7 = place.turn3, place.turn7
    text = {
        E.E1: f"The paper's turn 3 (≈ 40 → 25 m/s, heavy braking) is lapkit's {t3.describe()}. "
              "Four runs through it at μ_lim 0.9 with the true friction known (fixed "
              "controller): the dynamic balance (load transfer modelled) and static ratios "
              "τ_f/τ_r = 1, 3, 5 (load transfer off, the ratio imposed).",
        E.E2: f"The same zone ({t3.turn}); the controller with and without the brake-split yaw "
              "moment τ_bb in its model, true friction known, μ_lim 0.95. The plant always "
              "splits the brakes left/right by load, so the moment is there either way.",
        E.E3: "One lap from a flying start at s = 0; both controllers start from μ̂ = 0.85 "
              "(front and rear), μ_lim 0.9; the true friction is the plant's nominal. Fixed: "
              "the NMPC keeps 0.85; adaptive: the UKF updates it at every call.",
        E.E4: f"The paper's turn 7 (≈ 36 → 13 m/s hairpin) is lapkit's {t7.describe()}. Both "
              "controllers start from 1.004/1.03 (the paper's fixed values, the plant's "
              "nominal), μ_lim 0.95; the true friction drops to 0.93 × nominal (the drop of the "
              "paper's Fig. 8) and, in a second pair of runs, to 0.85 × nominal, from 500 m "
              "before the braking zone to 150 m after the apex; the fixed controller does not "
              "learn it. The paper gives no profile of its friction change; this one is "
              "lapkit's stand-in (docs/reproduce.md).",
        E.E5: "Two laps from s = 0 for each initial guess (low 0.7/0.7, medium 0.85/0.85, "
              "nominal 1.003/1.04), two runs each with different sensor-noise seeds; "
              "adaptive, μ_lim 0.95, true friction nominal (1.004/1.03).",
        E.E6: "States recorded along 600 m of the lap (a model-as-plant closed loop); the "
              "paper's configuration and lapkit's fastest converged and real-time "
              "controllers each solve that same sequence with their own warm start. The "
              "paper's times are on the car's computer, lapkit's on this machine.",
    }[e]
    if settings.quick:
        text += " (quick: shortened runs)"
    return [text]


def _notes(settings: ReproduceSettings, place: Placement) -> list[str]:
    base = settings.base
    return [f"Every run is lapkit's four-wheel plant (the true car, LC 500 preset) driven by "
            f"its NMPC ({base.solver}) and friction UKF at the paper's rates, seeded "
            f"(seed {base.seed} unless stated). Turn numbers are lapkit's (the shipped "
            "Thunderhill West is the 2016 short configuration); each experiment's zone is "
            "chosen by the paper's description of its turn, as its section says.",
            "Where lapkit's difference has the other sign from the paper's, the row says "
            "\"no\"; docs/reproduce.md says what was found about why."]
