"""One experiment run: simulate it, keep what the metrics and figures read, store it.

A run is stored as ``runs/KEY.samples.parquet`` (100 Hz truth), ``KEY.solves.parquet``
(one row per NMPC call), ``KEY.ukf.parquet`` and ``KEY.json`` (the summary, the run's
digest and settings) — the JSON is written last, so a run counts as done only when all of it
is there; a stored run whose digest differs from the spec's is stale and rerun.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from lapkit.fileio import atomic_path, jsonable
from lapkit.reproduce.specs import RunSpec

#: the 100 Hz sample columns an experiment reads
SAMPLE_COLUMNS = ("t_s", "s_m", "e_m", "vx_mps", "vy_mps", "yaw_rate_radps", "ax_mps2",
                  "ay_mps2", "ax_tyre_mps2", "ay_tyre_mps2", "steer_rad",
                  "brake_torque_front_nm", "brake_torque_rear_nm", "drive_torque_nm",
                  "mu_front", "mu_rear", "mu_front_est", "mu_rear_est", "mu_front_ctl",
                  "mu_rear_ctl", "utilisation_front", "utilisation_rear")
SOLVE_COLUMNS = ("t_s", "s_m", "success", "iterations", "solve_time_s")


@dataclass
class RunFrames:
    """A finished run as tables: ``samples`` (100 Hz), ``solves``, ``ukf``; ``summary``
    (:func:`lapkit.sim.record.summarise` plus the reference's e and bounds)."""

    key: str
    label: str
    samples: pd.DataFrame
    solves: pd.DataFrame
    ukf: pd.DataFrame
    summary: dict


def simulate_run(spec: RunSpec) -> RunFrames:
    """Run ``spec`` (builds the track, vehicle and the reference for its μ_lim, cached)."""
    from lapkit.nmpc import NmpcSettings
    from lapkit.reference import ReferenceSettings, compute_reference
    from lapkit.sim.loop import simulate_closed_loop
    from lapkit.sim.record import summarise
    from lapkit.track import load_track
    from lapkit.vehicle import resolve_vehicle

    track, vehicle = load_track(spec.track), resolve_vehicle(spec.vehicle)
    reference, _ = compute_reference(track, vehicle,
                                     ReferenceSettings(mu_limit=spec.settings.mu_limit))
    result = simulate_closed_loop(vehicle, track, reference, spec.settings,
                                  friction=spec.friction.profile(vehicle, track.length_m))
    smp = result.samples
    samples = pd.DataFrame({c: np.asarray(smp[c], float) for c in SAMPLE_COLUMNS})
    samples["e_ref_m"], samples["v_ref_mps"] = reference.at(samples["s_m"], "e_m",
                                                            "speed_mps").T
    wl, wr = track.at(samples["s_m"].to_numpy(), "width_left_m", "width_right_m")
    samples["width_left_m"], samples["width_right_m"] = wl, wr
    solves = pd.DataFrame({c: np.asarray(result.solves[c]) for c in SOLVE_COLUMNS})
    ukf = pd.DataFrame({k: np.asarray(v) for k, v in result.ukf.items() if np.ndim(v) == 1})
    summary = summarise(result, track, vehicle)
    summary.update(wall_time_s=result.meta["wall_time_s"],
                   nmpc_margin_m=NmpcSettings().margin_m(vehicle),
                   body_half_width_m=0.5 * vehicle.chassis.body_width_m,
                   reference_lap_time_s=reference.lap_time_s)
    return RunFrames(spec.key, spec.label, samples, solves, ukf, summary)


def _paths(folder: Path, key: str) -> dict[str, Path]:
    return {part: folder / f"{key}.{part}.parquet" for part in ("samples", "solves", "ukf")} \
        | {"json": folder / f"{key}.json"}


def is_stored(folder: Path, spec: RunSpec) -> bool:
    """Whether ``folder`` holds a complete run of ``spec`` with its digest (the JSON is
    written last; nothing else is read)."""
    paths = _paths(folder, spec.key)
    if not all(p.is_file() for p in paths.values()):
        return False
    try:
        return json.loads(paths["json"].read_text()).get("digest") == spec.digest()
    except (OSError, json.JSONDecodeError):
        return False


def stored(folder: Path, spec: RunSpec) -> RunFrames | None:
    """The stored result of ``spec`` in ``folder``, or None (missing, partial or stale)."""
    if not is_stored(folder, spec):
        return None
    paths = _paths(folder, spec.key)
    meta = json.loads(paths["json"].read_text())
    return RunFrames(spec.key, spec.label, pd.read_parquet(paths["samples"]),
                     pd.read_parquet(paths["solves"]), pd.read_parquet(paths["ukf"]),
                     meta["summary"])


def store(folder: Path, spec: RunSpec, frames: RunFrames) -> None:
    """Write ``frames`` (each file atomically, the JSON last)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = _paths(folder, spec.key)
    for part in ("samples", "solves", "ukf"):
        with atomic_path(paths[part], force=True) as tmp:
            getattr(frames, part).to_parquet(tmp, index=False)
    meta = {"key": spec.key, "label": spec.label, "experiment": spec.experiment.value,
            "digest": spec.digest(), "settings": spec.settings.to_dict(),
            "friction": {"factor": spec.friction.factor, "start_m": spec.friction.start_m,
                         "end_m": spec.friction.end_m},
            "summary": frames.summary}
    with atomic_path(paths["json"], force=True) as tmp:
        tmp.write_text(json.dumps(jsonable(meta), indent=1) + "\n")


def run_and_store(spec: RunSpec, folder: str) -> dict:
    """A worker's task: simulate ``spec`` and store it in ``folder``; returns a small
    summary (picklable, for the progress display)."""
    frames = simulate_run(spec)
    store(Path(folder), spec, frames)
    return {"key": spec.key, "wall_time_s": frames.summary["wall_time_s"],
            "duration_s": frames.summary["duration_s"]}
