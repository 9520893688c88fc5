"""One replay of one session: the window, the UKF pass, the NMPC (serial or in segments on
worker processes), prediction errors and the run's statistics."""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from lapkit.errors import InputError
from lapkit.replay.adapter import LoggedSignals, signals_from_session
from lapkit.replay.run import (
    ReplayResult,
    ReplaySettings,
    logged_at_commands,
    plan_matrix,
    plans_table,
    prediction_errors,
    replay_instants,
    replay_loop,
    replay_window,
)
from lapkit.replay.stats import PAPER, grouped_statistics, solve_statistics, turn_labels
from lapkit.stepping import COMMAND_NAMES


class ReplayWarning(UserWarning):
    """Something the user should know about a replay that still ran (e.g. no CAN)."""


def check_reference(session, reference, source: str) -> None:
    """The reference must be of the session's track (same name and length)."""
    ref_track = reference.metadata.get("track")
    if ref_track is not None and ref_track != session.track.name:
        raise InputError(f"the reference is of track {ref_track!r}, the session of "
                         f"{session.track.name!r}", source=source)
    if abs(reference.length_m - session.track.length_m) > 1.0:
        raise InputError(f"the reference is {reference.length_m:.1f} m long, the session's "
                         f"track {session.track.length_m:.1f} m", source=source)


def build_nmpc(vehicle, track, reference, settings: ReplaySettings):
    """The controller of a replay (its compiled libraries come from the cache)."""
    from lapkit.nmpc import PRESETS, Nmpc, NmpcSettings

    if settings.config not in PRESETS:
        raise InputError(f"unknown solver configuration (known: {', '.join(PRESETS)})",
                         source=settings.config)
    return Nmpc(vehicle, track, reference, NmpcSettings(mu_limit=settings.mu_limit),
                config=settings.config)


def split_segments(instants: np.ndarray, t_s: np.ndarray, workers: int, warmup_s: float
                   ) -> list[tuple[np.ndarray, int]]:
    """``workers`` contiguous runs of instants, each preceded by up to ``warmup_s`` of
    earlier instants: ``(instants to solve, how many of them are warm-up)``."""
    parts = np.array_split(np.arange(instants.size), max(1, workers))
    out = []
    for part in parts:
        if part.size == 0:
            continue
        start_t = t_s[instants[part[0]]] - warmup_s
        first = int(np.searchsorted(t_s[instants], start_t - 1e-9)) if part[0] > 0 else 0
        out.append((instants[first:part[-1] + 1], int(part[0] - first)))
    return out


def ukf_frame(stack) -> pd.DataFrame:
    """The UKF's steps: time, whether it had valid signals, μ̂, dF_z and the covariance's
    diagonal (``var_<state>``)."""
    from lapkit.ukf.settings import UKF_STATE_NAMES

    rows = stack.ukf_rows
    frame = pd.DataFrame({"t_s": rows["t_s"], "valid": rows["valid"],
                          "mu_front": rows["mu_front_est"], "mu_rear": rows["mu_rear_est"],
                          "dfz_n": rows["dfz_n"]})
    var = np.array(stack.ukf_variances).reshape(-1, len(UKF_STATE_NAMES))
    for j, name in enumerate(UKF_STATE_NAMES):
        frame[f"var_{name}"] = var[:, j]
    return frame


def _segment_task(*, session: str, reference: str, vehicle: str | None,
                  settings: ReplaySettings, instants: np.ndarray, warmup: int, with_ukf: bool,
                  progress: Callable[[dict], None] | None = None
                  ) -> tuple[list[dict], list, pd.DataFrame]:
    """One segment on a worker (a :class:`lapkit.scale.Task`): rebuild what it needs from
    files and replay its instants (the UKF from the session's start, so that it is the serial
    run's); ``progress`` gets ``{"done": instants solved so far}``."""
    from lapkit.ingest.session import Session
    from lapkit.reference import Reference
    from lapkit.road import RoadSampler
    from lapkit.vehicle import resolve_vehicle

    sess = Session.load(session)
    ref = Reference.load(reference)
    car = resolve_vehicle(vehicle)
    signals = signals_from_session(sess, source=session)
    nmpc = build_nmpc(car, sess.track, ref, settings)
    stack = replay_loop(signals, nmpc, car, RoadSampler(sess.track, ref), settings, instants,
                        with_ukf=with_ukf,
                        progress=None if progress is None else
                        (lambda d: progress({"done": d["done"]})))
    return stack.solves[warmup:], stack.plan_arrays[warmup:], ukf_frame(stack)


def replay_session(session, reference, vehicle, settings: ReplaySettings, *,
                   session_path: str | Path | None = None,
                   reference_path: str | Path | None = None,
                   vehicle_spec: str | None = None, workers: int = 1,
                   scheduler: str | None = None,
                   nmpc=None, progress: Callable[[dict], None] | None = None) -> ReplayResult:
    """Replay ``session`` (a :class:`lapkit.ingest.Session`) against ``reference``.

    ``workers > 1`` splits the instants into that many segments replayed as tasks of
    :mod:`lapkit.scale` (each with ``settings.warmup_s`` of warm-up solves that are
    discarded) on a local cluster of ``workers`` processes, or on the Dask cluster
    ``scheduler`` names (then even one segment runs there); the workers reload the session,
    reference and vehicle from ``session_path``, ``reference_path`` and ``vehicle_spec``.
    """
    from lapkit.road import RoadSampler

    source = str(session_path or "session")
    check_reference(session, reference, str(reference_path or "reference"))
    signals: LoggedSignals = signals_from_session(session, source=source)
    window = replay_window(signals, settings, session.track.length_m)
    instants = replay_instants(signals, window, settings.rate_hz)
    if instants.size == 0:
        raise InputError("no replay instant in the chosen window", source=source)
    warn = []
    if not signals.has_can:
        mu = settings.mu_init if settings.mu_init is not None else \
            f"{vehicle.tyres.mu_front}/{vehicle.tyres.mu_rear}"
        warn.append(f"{source}: no CAN actuator channels; the UKF needs the logged steering "
                    f"and torques, so friction is fixed at {mu} and the command comparison "
                    "columns are empty")
        settings = replace(settings, ukf=False)
    wall0 = time.perf_counter()
    if workers <= 1 and scheduler is None:
        ctl = nmpc or build_nmpc(vehicle, session.track, reference, settings)
        stack = replay_loop(signals, ctl, vehicle, RoadSampler(session.track, reference),
                            settings, instants, with_ukf=signals.has_can, progress=progress)
        rows, arrays, ukf = stack.solves, stack.plan_arrays, ukf_frame(stack)
    else:
        rows, arrays, ukf = _parallel(signals, instants, settings, workers, session_path,
                                      reference_path, vehicle_spec, progress, scheduler)
    wall = time.perf_counter() - wall0
    solves = pd.DataFrame(rows)
    solves.insert(0, "solve", np.arange(len(solves)))
    for name, ms in (("solve_time_s", "backend_ms"), ("plan_wall_s", "plan_wall_ms"),
                     ("plan_cpu_s", "plan_cpu_ms"), ("preparation_s", "preparation_ms")):
        solves[ms] = 1e3 * solves.pop(name)
    solves["lap"] = signals.lap[instants]
    plans = [plan_matrix(a) if a is not None and ok else None
             for a, ok in zip(arrays, solves["success"], strict=True)]
    solves = pd.concat([solves, logged_at_commands(solves, signals),
                        prediction_errors(solves, plans, signals,
                                          settings.prediction_distances_m)], axis=1)
    solves["turn"] = turn_labels(np.mod(solves["s_m"], session.track.length_m),
                                 session.meta.get("turns_m", {}))
    plans_df = plans_table(plans, solves["solve"].to_numpy())
    t_from = float(signals.t_s[instants[0]])
    if not ukf.empty:
        ukf = ukf[ukf["t_s"] >= t_from - 1e-9].reset_index(drop=True)
        ukf.insert(1, "s_m", np.interp(ukf["t_s"], signals.t_s, signals.s_m))
    log_s = float(signals.t_s[instants[-1]] - t_from) + 1.0 / settings.rate_hz
    from lapkit.nmpc import PRESETS
    from lapkit.reference.build import vehicle_hash

    meta = {
        "settings": settings.to_dict(), "workers": workers,
        "config": PRESETS[settings.config].to_dict(),
        "vehicle": vehicle.name, "vehicle_sha256": vehicle_hash(vehicle),
        "track": session.track.name,
        "reference": {"path": str(reference_path) if reference_path else None,
                      "hashes": reference.metadata.get("hashes"),
                      "lap_time_s": reference.metadata.get("lap_time_s"),
                      "mu_limit": reference.metadata.get("mu_limit")},
        "session": {"path": str(session_path) if session_path else None,
                    "sources": [s.get("sha256") for s in session.meta.get("sources", [])],
                    "duration_s": session.meta.get("duration_s")},
        "log_seconds": log_s, "wall_s": wall,
        "real_time_factor": log_s / wall if wall > 0 else math.nan,
        "has_can": signals.has_can, "warnings": warn,
        "paper": PAPER,
        "overall": solve_statistics(solves),
        "per_lap": grouped_statistics(solves, "lap"),
        "per_turn": grouped_statistics(solves, "turn"),
        "skipped_reasons": {str(k): int(v) for k, v in solves.loc[
            solves["skipped"], "status"].value_counts().items()},
    }
    meta["agreement"] = command_agreement(solves)
    for text in warn:
        warnings.warn(text, ReplayWarning, stacklevel=2)
    return ReplayResult(solves=solves, plans=plans_df, ukf=ukf, meta=meta)


def command_agreement(solves: pd.DataFrame) -> dict:
    """Median and 95th percentile of |plan − logged| of each command (NaN rows left out)."""
    out = {}
    for name in COMMAND_NAMES:
        d = np.abs(solves[f"{name}_plan"] - solves[f"{name}_log"]).to_numpy(dtype=float)
        d = d[np.isfinite(d)]
        out[name] = {"median": float(np.median(d)) if d.size else math.nan,
                     "p95": float(np.percentile(d, 95)) if d.size else math.nan,
                     "n": int(d.size)}
    return out


def _parallel(signals, instants, settings, workers, session_path, reference_path,
              vehicle_spec, progress, scheduler=None):
    """The segments as tasks on Dask (lapkit.scale): a local cluster of ``workers``
    processes, or the cluster ``scheduler`` names."""
    from lapkit.errors import LapkitError
    from lapkit.scale import ClusterSettings, Task, run_tasks

    if session_path is None or reference_path is None:
        raise InputError("parallel replay needs the session and reference files",
                         source="--workers")
    segments = split_segments(instants, signals.t_s, max(workers, 1), settings.warmup_s)
    tasks = [Task(f"segment-{k}", _segment_task,
                  {"session": str(Path(session_path).resolve()),
                   "reference": str(Path(reference_path).resolve()), "vehicle": vehicle_spec,
                   "settings": settings, "instants": seg, "warmup": warm,
                   "with_ukf": signals.has_can},
                  reports_progress=progress is not None)
             for k, (seg, warm) in enumerate(segments)]
    done = [0] * len(tasks)
    t0 = time.perf_counter()

    def tell() -> None:
        total_done = sum(max(d - seg[1], 0) for d, seg in zip(done, segments, strict=True))
        progress({"done": total_done, "total": len(instants), "t_s": 0.0,
                  "log_s": total_done / settings.rate_hz, "wall_s": time.perf_counter() - t0})

    def on_event(ev: dict) -> None:
        done[int(ev["key"].rsplit("-", 1)[1])] = int(ev["done"])
        tell()

    def on_task(p) -> None:
        if p.outcome is not None and p.outcome.ok:
            k = int(p.outcome.key.rsplit("-", 1)[1])
            done[k] = segments[k][0].size
            tell()

    cluster = ClusterSettings(workers=None if scheduler else len(tasks), scheduler=scheduler)
    run = run_tasks(tasks, cluster=cluster, progress=on_task if progress else None,
                    on_event=on_event if progress else None)
    if run.failed:
        bad = run.failed[0]
        raise LapkitError(f"replay {bad.key} failed: {bad.error}")
    results = run.values()
    rows, arrays = [], []
    for seg_rows, seg_arrays, _ in results:
        rows.extend(seg_rows)
        arrays.extend(seg_arrays)
    return rows, arrays, results[-1][2]  # the last segment's UKF ran from the start to the end
