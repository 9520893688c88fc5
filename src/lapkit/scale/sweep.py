"""``lapkit sweep``: one closed-loop simulation per point of a grid, and its summary numbers.

:func:`prepare` loads everything the points name (tracks, vehicles, friction profiles) and
solves or loads their references *in this process*, before any simulation, so a mistake is
one line before anything runs and the workers never solve the same reference twice; it gives
one :class:`~lapkit.scale.tasks.Task` per point (:func:`resolve_inputs` alone is the fast part:
the files the points name). :func:`run_point` is the task (the same
function serves a serial run: ``run_point(**task.kwargs)``). :data:`METRICS` lists the
numbers of a row.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lapkit.scale.grid import EXTRA_KEYS, SweepGrid, SweepPoint
from lapkit.scale.tasks import Task

#: μ̂ errors are taken over the UKF steps after this much simulated time (the first seconds
#: are the filter's convergence from its initial guess), s
MU_ERROR_AFTER_S = 2.0

#: the numbers of a sweep row, after the point's settings (units in the names)
METRICS = (
    "completed", "sim_time_s", "driven_m", "mean_speed_mps", "laps_completed", "lap_time_s",
    "peak_combined_tyre_g", "p99_combined_tyre_g", "peak_combined_accel_g",
    "outside_track_pct", "outside_nmpc_bound_pct", "max_abs_e_m",
    "solves", "solve_failures", "solve_median_ms", "solve_p95_ms", "solve_max_ms",
    "solve_over_budget_pct", "iterations_mean",
    "mu_err_median_front", "mu_err_median_rear", "mu_err_final_front", "mu_err_final_rear",
    "mu_front_est_final", "mu_rear_est_final", "mu_front_true_final", "mu_rear_true_final",
)


def _column(value: Any) -> Any:
    """A setting as a Parquet cell: lists as JSON text."""
    return json.dumps(value) if isinstance(value, list) else value


def point_metrics(result, track, vehicle) -> dict[str, Any]:
    """The summary numbers of one closed-loop run (:data:`METRICS`)."""
    from lapkit.sim.record import summarise

    s = summarise(result, track, vehicle)
    smp = result.samples
    laps = s.get("lap_times_s") or []
    out = {"completed": bool(s.get("completed", True)),
           "sim_time_s": float(smp["t_s"][-1] - smp["t_s"][0]),
           "driven_m": float(smp["s_m"][-1] - smp["s_m"][0]),
           "laps_completed": len(laps), "lap_time_s": float(laps[0]) if laps else math.nan}
    out["mean_speed_mps"] = out["driven_m"] / out["sim_time_s"] if out["sim_time_s"] > 0 \
        else math.nan
    for name in ("peak_combined_tyre_g", "p99_combined_tyre_g", "peak_combined_accel_g",
                 "outside_track_pct", "outside_nmpc_bound_pct", "max_abs_e_m", "solves",
                 "solve_failures", "solve_median_ms", "solve_p95_ms", "solve_max_ms",
                 "solve_over_budget_pct", "iterations_mean", "mu_front_est_final",
                 "mu_rear_est_final", "mu_front_true_final", "mu_rear_true_final"):
        out[name] = s.get(name, math.nan)
    ukf = result.ukf
    for axle in ("front", "rear"):
        est, true = ukf.get(f"mu_{axle}_est"), ukf.get(f"mu_{axle}_true")
        if est is None or true is None or not len(est):
            out[f"mu_err_median_{axle}"] = out[f"mu_err_final_{axle}"] = math.nan
            continue
        n = min(len(est), len(true), len(ukf["t_s"]))
        err = np.asarray(est[:n], float) - np.asarray(true[:n], float)
        late = np.asarray(ukf["t_s"][:n]) >= ukf["t_s"][0] + MU_ERROR_AFTER_S
        out[f"mu_err_median_{axle}"] = float(np.median(np.abs(err[late] if late.any()
                                                              else err)))
        out[f"mu_err_final_{axle}"] = float(err[-1])
    return {k: out[k] for k in METRICS}


def run_point(*, index: int, key: str, values: dict[str, Any], track, vehicle, reference,
              profile, plant=None, progress: Callable[[dict], None] | None = None
              ) -> dict[str, Any]:
    """One sweep point: ``simulate_closed_loop`` with the point's settings, its metrics as one
    row (the point's index and settings first). ``progress`` gets ``{"fraction": 0..1}``."""
    from lapkit.scale.grid import SweepPoint
    from lapkit.sim.loop import simulate_closed_loop

    settings = SweepPoint(index, values, key).sim_settings()
    report = None
    if progress is not None:
        def report(d: dict) -> None:
            progress({"fraction": min(1.0, d["s_m"] / d["end_s_m"]) if d["end_s_m"] else 0.0})
    result = simulate_closed_loop(vehicle, track, reference, settings, friction=profile,
                                  progress=report, plant_vehicle=plant)
    row = {"point": index, **{k: _column(v) for k, v in values.items()}}
    row.update(point_metrics(result, track, vehicle))
    return row


@dataclass
class SweepInputs:
    """What the points name, loaded once: tracks, vehicles (model and plant, by spec) and
    friction profiles (by profile, plant and track spec)."""

    tracks: dict[str, Any] = field(default_factory=dict)
    vehicles: dict[str, Any] = field(default_factory=dict)
    profiles: dict[tuple[str, str, str], Any] = field(default_factory=dict)


def _specs(point: SweepPoint) -> tuple[str, str, str, str]:
    """A point's track, model vehicle, plant vehicle and friction profile specs."""
    model = point.get("vehicle")
    return point.get("track"), model, point.get("plant") or model, point.get("mu_profile")


def resolve_inputs(grid: SweepGrid) -> SweepInputs:
    """Load every track, vehicle and friction profile the points name (fast; a bad one is a
    one-line :class:`~lapkit.errors.LapkitError` naming the grid key)."""
    from lapkit.errors import InputError, LapkitError
    from lapkit.sim.friction import load_profile
    from lapkit.track import load_track
    from lapkit.vehicle import resolve_vehicle

    out = SweepInputs()

    def load(name: str, spec: str, loader):
        try:
            return loader(spec)
        except InputError as err:  # name the grid key as well as the file
            raise type(err)(f"{name} = {spec!r}: {err}", source=grid.source) from None
        except LapkitError as err:
            raise InputError(f"{name} = {spec!r}: {err}", source=grid.source) from None

    for point in grid.points:
        track, model, plant, profile = _specs(point)
        if track not in out.tracks:
            out.tracks[track] = load("track", track, load_track)
        for spec, name in ((model, "vehicle"), (plant, "plant")):
            if spec not in out.vehicles:
                out.vehicles[spec] = load(name, spec, resolve_vehicle)
        if (profile, plant, track) not in out.profiles:
            out.profiles[(profile, plant, track)] = load(
                "mu_profile", profile,
                lambda p, v=out.vehicles[plant], L=out.tracks[track].length_m:
                load_profile(p, v, L))
    return out


def prepare(grid: SweepGrid, inputs: SweepInputs | None = None, *,
            status: Callable[[str], None] | None = None) -> list[Task]:
    """One task per point, after solving (or loading from the cache) each reference the
    points need, here. ``status`` is told which reference is being made."""
    from lapkit.reference import ReferenceSettings, compute_reference

    inputs = inputs or resolve_inputs(grid)
    references: dict[tuple, Any] = {}
    tasks = []
    for point in grid.points:
        settings = point.sim_settings()
        track, model, plant, profile = _specs(point)
        ref_mu = point.get("reference_mu_limit") or settings.mu_limit
        ref_key = (track, model, ref_mu)
        if ref_key not in references:
            if status is not None:
                status(f"reference {track} · {model} · μ_lim {ref_mu:g}")
            references[ref_key], _ = compute_reference(
                inputs.tracks[track], inputs.vehicles[model], ReferenceSettings(mu_limit=ref_mu))
        tasks.append(Task(point.key, run_point, {
            "index": point.index, "key": point.key, "values": point.values,
            "track": inputs.tracks[track], "vehicle": inputs.vehicles[model],
            "plant": None if plant == model else inputs.vehicles[plant],
            "reference": references[ref_key],
            "profile": inputs.profiles[(profile, plant, track)]},
            reports_progress=True))
    return tasks


def settings_columns(grid: SweepGrid) -> list[str]:
    """The settings columns of a sweep table: every key a point sets, in first-seen order."""
    cols: list[str] = []
    for p in grid.points:
        cols += [k for k in p.values if k not in cols]
    return [c for c in cols if c in EXTRA_KEYS] + [c for c in cols if c not in EXTRA_KEYS]
