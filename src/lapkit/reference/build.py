"""From a track and a vehicle to a :class:`Reference` table, with an on-disk cache."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from lapkit import __version__
from lapkit.model import (
    INPUT_NAMES,
    IP,
    IX,
    OUTPUT_NAMES,
    STATE_NAMES,
    NumericModel,
)
from lapkit.reference.ocp import ReferenceSettings, SolveOutcome, solve_min_time
from lapkit.reference.result import REFERENCE_FORMAT_VERSION, Reference
from lapkit.track import FIELDS as TRACK_ARRAYS
from lapkit.vehicle import PowertrainModel, VehicleParams

#: Brake torque below which an axle counts as braking (for ratios and time in braking), N m.
BRAKING_THRESHOLD_NM = -50.0


def cache_dir() -> Path:
    """``$LAPKIT_CACHE_DIR/reference`` (default ``~/.cache/lapkit/reference``)."""
    root = os.environ.get("LAPKIT_CACHE_DIR") or Path.home() / ".cache" / "lapkit"
    return Path(root) / "reference"


def _hash_json(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def vehicle_hash(vehicle: VehicleParams) -> str:
    """Hash of a vehicle's parameters (the reference's ``hashes["vehicle"]``)."""
    return _hash_json(vehicle.to_dict())


def track_hash(track) -> str:
    """Hash of a track's geometry (all arrays and the length)."""
    digest = hashlib.sha256()
    digest.update(repr((track.name, float(track.length_m), bool(track.closed))).encode())
    for name in TRACK_ARRAYS:
        digest.update(np.ascontiguousarray(getattr(track, name), dtype=np.float64).tobytes())
    return digest.hexdigest()


def input_hashes(track, vehicle: VehicleParams, settings: ReferenceSettings) -> dict[str, str]:
    """Hashes of everything that determines a reference (and the cache key built from them)."""
    hashes = {
        "track": track_hash(track),
        "vehicle": vehicle_hash(vehicle),
        "settings": _hash_json(settings.to_dict()),
    }
    hashes["key"] = _hash_json({**hashes, "format": REFERENCE_FORMAT_VERSION})
    return hashes


def reference_table(track, vehicle: VehicleParams, outcome: SolveOutcome) -> pd.DataFrame:
    """One row per node: s, t, states, inputs, model outputs, brake ratio, gear, track."""
    model = NumericModel(vehicle)
    params = outcome.params.copy()
    outputs = model.outputs(outcome.states, params)
    ay = outputs[:, OUTPUT_NAMES.index("ay_mps2")]
    params[:, IP["ay_ff_mps2"]] = ay  # the chassis layer's feed-forward, as in the OCP
    outputs = model.outputs(outcome.states, params)
    s = outcome.s_m
    t = np.concatenate([[0.0], np.cumsum(outcome.interval_time_s)[:-1]])
    data: dict[str, np.ndarray] = {"s_m": s, "t_s": t}
    data.update({name: outcome.states[:, i] for i, name in enumerate(STATE_NAMES)})
    data.update({name: outcome.inputs[:, i] for i, name in enumerate(INPUT_NAMES)})
    data.update({name: outputs[:, i] for i, name in enumerate(OUTPUT_NAMES)})
    front = outcome.states[:, IX["brake_torque_front_nm"]]
    rear = outcome.states[:, IX["brake_torque_rear_nm"]]
    braking = (front < BRAKING_THRESHOLD_NM) & (rear < BRAKING_THRESHOLD_NM)
    data["brake_ratio_front_rear"] = np.where(braking, front / np.where(braking, rear, 1.0),
                                              np.nan)
    data["combined_accel_mps2"] = np.hypot(data["ax_mps2"], data["ay_mps2"])
    data["gear"] = PowertrainModel(vehicle.powertrain).select_gear(
        outcome.states[:, IX["rear_wheel_speed_radps"]]).astype(np.int64)
    for name in ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm"):
        data[f"track_{name}"] = params[:, IP[name]]
    width_left, width_right = track.at(s, "width_left_m", "width_right_m")
    data["track_width_left_m"] = width_left
    data["track_width_right_m"] = width_right
    x, y = track.to_xy(s, outcome.states[:, IX["e_m"]])
    data["x_m"], data["y_m"] = x, y
    return pd.DataFrame(data)


def summarise(table: pd.DataFrame, interval_time_s: np.ndarray, g: float) -> dict[str, float]:
    """The one-screen numbers: top speed, max combined g, time in braking, time at full drive."""
    braking = table["brake_torque_front_nm"].to_numpy() < BRAKING_THRESHOLD_NM
    return {
        "top_speed_mps": float(table["speed_mps"].max()),
        "min_speed_mps": float(table["speed_mps"].min()),
        "max_combined_g": float(table["combined_accel_mps2"].max() / g),
        "time_braking_s": float(np.sum(interval_time_s[braking])),
        "max_utilisation_front": float(table["utilisation_front"].max()),
        "max_utilisation_rear": float(table["utilisation_rear"].max()),
    }


def compute_reference(track, vehicle: VehicleParams, settings: ReferenceSettings | None = None,
                      *, progress: Callable[[int, float], None] | None = None,
                      use_cache: bool = True) -> tuple[Reference, bool]:
    """Solve (or load from the cache) the reference; returns ``(reference, from_cache)``.

    Raises :class:`~lapkit.reference.ocp.ReferenceSolveError` when IPOPT does not converge;
    nothing is cached or written then.
    """
    settings = settings or ReferenceSettings()
    hashes = input_hashes(track, vehicle, settings)
    cached = cache_dir() / f"{hashes['key']}.parquet"
    if use_cache and cached.is_file():
        try:
            return Reference.load(cached), True
        except Exception:  # a corrupt cache entry is recomputed, not fatal
            cached.unlink(missing_ok=True)
    outcome = solve_min_time(track, vehicle, settings, progress=progress)
    table = reference_table(track, vehicle, outcome)
    params = outcome.params[0]
    metadata = {
        "lap_time_s": outcome.lap_time_s,
        "status": outcome.status,
        "iterations": outcome.iterations,
        "wall_time_s": outcome.wall_time_s,
        "mu_limit": settings.mu_limit,
        "mu_front": float(params[IP["mu_front"]]),
        "mu_rear": float(params[IP["mu_rear"]]),
        "track": track.name,
        "length_m": float(track.length_m),
        "ds_m": float(track.length_m / len(outcome.s_m)),
        "n_nodes": len(outcome.s_m),
        "vehicle": vehicle.name,
        "settings": settings.to_dict(),
        "hashes": hashes,
        "lapkit_version": __version__,
        "format_version": REFERENCE_FORMAT_VERSION,
        "transcription": "SDIRK2 (Alexander, L-stable), periodic, IPOPT + MUMPS",
        "initial_guess": outcome.initial_guess,
    }
    metadata.update(summarise(table, outcome.interval_time_s, vehicle.gravity_mps2))
    reference = Reference(table, metadata)
    if use_cache:
        cached.parent.mkdir(parents=True, exist_ok=True)
        reference.save(cached, force=True)
    return reference, False
