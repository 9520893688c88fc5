"""E6: the paper's solve-time and iteration statistics, rerun on one sequence of states.

The paper reports a mean solve time of 31.3 ± 6.7 ms and 15.7 ± 3.1 iterations over its lap
(Sec. VI, on the car's RAVE computer). Here a closed loop with the model as the plant
(``lapkit.nmpc.closed_loop``, driven by the real-time iteration) records the initial states of
every call along a stretch of the lap; then each configuration solves that same sequence in
order with its own warm-start chain (as ``bench/nmpc.py`` does, shorter): the paper's
configuration (``paper``: IPOPT + MUMPS, interpreted), lapkit's fastest converged
(``ipopt-consistent-c``) and its real-time iteration (``rti-hpipm``, one SQP step a call).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd

#: the configurations E6 compares, the paper's first
E6_CONFIGS = ("paper", "ipopt-consistent-c", "rti-hpipm")
#: where the recorded stretch starts and how long it is (full / quick), m
E6_START_M, E6_DISTANCE_M, E6_QUICK_DISTANCE_M = 50.0, 600.0, 120.0


def record_states(track, vehicle, reference, distance_m: float, s_start: float):
    """The (lookahead state, s) of every call of a model-as-plant closed loop."""
    from lapkit.nmpc import Nmpc
    from lapkit.nmpc.closed_loop import run_closed_loop

    ctl = Nmpc(vehicle, track, reference, config="rti-hpipm")
    mu = (vehicle.tyres.mu_front, vehicle.tyres.mu_rear)
    record = run_closed_loop(ctl, reference.states_at([s_start])[0], s_start, distance_m,
                             mu_front=mu[0], mu_rear=mu[1])
    return list(zip(record.solve_x0, record.solve_s0, strict=True)), mu


def time_configs(configs=E6_CONFIGS, *, quick: bool = False, track_name="thunderhill_west",
                 vehicle_name="lc500") -> pd.DataFrame:
    """One row per (configuration, call): solve time (s), iterations, success."""
    from lapkit.nmpc import Nmpc
    from lapkit.reference import compute_reference
    from lapkit.track import load_track
    from lapkit.vehicle import resolve_vehicle

    track, vehicle = load_track(track_name), resolve_vehicle(vehicle_name)
    reference, _ = compute_reference(track, vehicle)
    distance = E6_QUICK_DISTANCE_M if quick else E6_DISTANCE_M
    sequence, mu = record_states(track, vehicle, reference, distance, E6_START_M)
    rows = []
    for name in configs:
        ctl = Nmpc(vehicle, track, reference, config=name)  # compiles or loads here
        x0, s0 = sequence[0]
        Nmpc(vehicle, track, reference, config=name).solve_from(x0, s0, *mu)  # warm-up
        for i, (x0, s0) in enumerate(sequence):
            wall = time.perf_counter()
            r = ctl.solve_from(x0, s0, *mu)
            rows.append({"config": name, "call": i, "s_m": float(s0),
                         "solve_time_s": float(r.solve_time_s),
                         "call_time_s": time.perf_counter() - wall,
                         "iterations": int(r.iterations), "success": bool(r.success)})
    return pd.DataFrame(rows)


def statistics(table: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Per configuration: mean and standard deviation of the solve time (ms) and of the
    iterations, as the paper states them, plus median, p95 and failures."""
    out = {}
    for name, g in table.groupby("config", sort=False):
        ms = 1e3 * g["solve_time_s"].to_numpy()
        it = g["iterations"].to_numpy(dtype=float)
        out[str(name)] = {"solve_mean_ms": float(ms.mean()), "solve_std_ms": float(ms.std()),
                          "solve_median_ms": float(np.median(ms)),
                          "solve_p95_ms": float(np.percentile(ms, 95)),
                          "iterations_mean": float(it.mean()),
                          "iterations_std": float(it.std()),
                          "calls": len(g), "failures": int((~g["success"]).sum())}
    return out


def e6_file(quick: bool) -> str:
    """The stored E6 table's name."""
    return "E6-quick.solves.parquet" if quick else "E6.solves.parquet"


def e6_task(folder: str, quick: bool, track: str, vehicle: str) -> dict:
    """A worker's task: E6's solve timings, stored in ``folder`` (atomically)."""
    from lapkit.fileio import atomic_path

    table = time_configs(quick=quick, track_name=track, vehicle_name=vehicle)
    with atomic_path(Path(folder) / e6_file(quick), force=True) as tmp:
        table.to_parquet(tmp, index=False)
    return {"key": "E6", "calls": len(table)}
