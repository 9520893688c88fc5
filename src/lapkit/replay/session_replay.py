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


def _segment_worker(job: dict) -> tuple[list[dict], list, pd.DataFrame]:
    """Worker process: rebuild what a segment needs from files and replay its instants
    (the UKF from the session's start, so that it is the serial run's)."""
    from lapkit.ingest.session import Session
    from lapkit.reference import Reference
    from lapkit.road import RoadSampler
    from lapkit.vehicle import resolve_vehicle

    session = Session.load(job["session"])
    reference = Reference.load(job["reference"])
    vehicle = resolve_vehicle(job["vehicle"])
    signals = signals_from_session(session, source=job["session"])
    nmpc = build_nmpc(vehicle, session.track, reference, job["settings"])
    queue, index = job["progress"], job["index"]
    stack = replay_loop(signals, nmpc, vehicle, RoadSampler(session.track, reference),
                        job["settings"],
                        job["instants"], with_ukf=job["with_ukf"],
                        progress=lambda d: queue.put((index, d["done"])))
    warm = job["warmup"]
    return stack.solves[warm:], stack.plan_arrays[warm:], ukf_frame(stack)


def replay_session(session, reference, vehicle, settings: ReplaySettings, *,
                   session_path: str | Path | None = None,
                   reference_path: str | Path | None = None,
                   vehicle_spec: str | None = None, workers: int = 1,
                   nmpc=None, progress: Callable[[dict], None] | None = None) -> ReplayResult:
    """Replay ``session`` (a :class:`lapkit.ingest.Session`) against ``reference``.

    ``workers > 1`` splits the instants into segments replayed by worker processes (each
    with ``settings.warmup_s`` of warm-up solves that are discarded); they reload the session,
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
    if workers <= 1:
        ctl = nmpc or build_nmpc(vehicle, session.track, reference, settings)
        stack = replay_loop(signals, ctl, vehicle, RoadSampler(session.track, reference),
                            settings, instants, with_ukf=signals.has_can, progress=progress)
        rows, arrays, ukf = stack.solves, stack.plan_arrays, ukf_frame(stack)
    else:
        rows, arrays, ukf = _parallel(signals, instants, settings, workers, session_path,
                                      reference_path, vehicle_spec, progress)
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


#: worker processes use one thread each for BLAS/OpenMP (no oversubscription of the cores)
SINGLE_THREAD_ENV = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                      "MKL_NUM_THREADS")}


def _parallel(signals, instants, settings, workers, session_path, reference_path,
              vehicle_spec, progress):
    import multiprocessing
    import os
    import queue
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    if session_path is None or reference_path is None:
        raise InputError("parallel replay needs the session and reference files",
                         source="--workers")
    segments = split_segments(instants, signals.t_s, workers, settings.warmup_s)
    ctx = multiprocessing.get_context("spawn")
    manager = ctx.Manager()
    ticks = manager.Queue()
    jobs = [{"session": str(session_path), "reference": str(reference_path),
             "vehicle": vehicle_spec, "settings": settings, "instants": seg, "warmup": warm,
             "with_ukf": signals.has_can, "index": k, "progress": ticks}
            for k, (seg, warm) in enumerate(segments)]
    done = [0] * len(jobs)
    t0 = time.perf_counter()
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    try:
        with ProcessPoolExecutor(max_workers=len(jobs), mp_context=ctx) as pool:
            futures = {pool.submit(_segment_worker, job): job["index"] for job in jobs}
            pending = set(futures)
            while pending:
                _, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                while True:
                    try:
                        k, n = ticks.get_nowait()
                    except queue.Empty:
                        break
                    done[k] = n
                if progress is not None:
                    total_done = sum(max(d - seg[1], 0) for d, seg in zip(done, segments,
                                                                           strict=True))
                    progress({"done": total_done, "total": len(instants), "t_s": 0.0,
                              "log_s": total_done / settings.rate_hz,
                              "wall_s": time.perf_counter() - t0})
            results = [f.result() for f in sorted(futures, key=futures.get)]
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        manager.shutdown()
    rows, arrays = [], []
    for seg_rows, seg_arrays, _ in results:
        rows.extend(seg_rows)
        arrays.extend(seg_arrays)
    return rows, arrays, results[-1][2]  # the last segment's UKF ran from the start to the end
