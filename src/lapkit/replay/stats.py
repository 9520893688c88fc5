"""Solve statistics of a replay: the paper's numbers (V-A: solve time 31.3 ± 6.7 ms,
iterations 15.7 ± 3.1) for any log and configuration, over the whole run, per lap and per
turn.

Conventions: ``std`` is the population standard deviation (ddof = 0); percentiles are numpy's
linear interpolation; solve times are of the **whole** ``Nmpc.plan`` call (lookahead,
preparation and solve) unless the key says ``backend``; the failure gap is the longest stretch
of arc length between two successful solves (the paper's Fig. 10 "gap of solves").
Skipped instants (no valid state to start from) are counted apart and are not failures.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

#: Where the paper's numbers come from: section V-A, Thunderhill West at 0.95 μ.
PAPER = {"solve_mean_ms": 31.3, "solve_std_ms": 6.7, "iterations_mean": 15.7,
         "iterations_std": 3.1}


def _distribution(values: np.ndarray, prefix: str) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {f"{prefix}_{k}": math.nan for k in ("mean", "std", "median", "p95", "p99",
                                                   "max")}
    return {f"{prefix}_mean": float(v.mean()), f"{prefix}_std": float(v.std()),
            f"{prefix}_median": float(np.median(v)),
            f"{prefix}_p95": float(np.percentile(v, 95)),
            f"{prefix}_p99": float(np.percentile(v, 99)), f"{prefix}_max": float(v.max())}


def longest_gap_m(s_m: np.ndarray, success: np.ndarray) -> float:
    """Longest arc length between consecutive successful solves (and from the first or to the
    last instant when the run starts or ends failing), m; 0 with no failure."""
    s = np.asarray(s_m, dtype=float)
    ok = np.asarray(success, dtype=bool)
    if s.size == 0 or ok.all():
        return 0.0
    if not ok.any():
        return float(s[-1] - s[0])
    anchors = s[ok]
    gaps = np.diff(anchors)
    edges = [anchors[0] - s[0], s[-1] - anchors[-1]]
    return float(max(np.max(gaps, initial=0.0), *edges))


def solve_statistics(solves: pd.DataFrame) -> dict:
    """Counts, time and iteration distributions and failures of one set of solves (rows of
    ``replay.parquet``)."""
    attempted = solves[~solves["skipped"]]
    out: dict = {"instants": len(solves), "solves": len(attempted),
                 "skipped": int(solves["skipped"].sum())}
    out.update(_distribution(attempted["plan_wall_ms"], "solve_ms"))
    out.update(_distribution(attempted["plan_cpu_ms"], "solve_cpu_ms"))
    out.update(_distribution(attempted["backend_ms"], "backend_ms"))
    it = _distribution(attempted["iterations"], "iterations")
    out.update({k: it[k] for k in ("iterations_mean", "iterations_std", "iterations_median",
                                   "iterations_max")})
    fail = ~attempted["success"].to_numpy(dtype=bool)
    out["failures"] = int(fail.sum())
    out["failure_share"] = float(fail.mean()) if len(attempted) else math.nan
    out["longest_gap_m"] = longest_gap_m(attempted["s_m"].to_numpy(),
                                         attempted["success"].to_numpy(dtype=bool))
    out["statuses"] = {str(k): int(v) for k, v in attempted["status"].value_counts().items()}
    return out


def turn_labels(s_wrapped_m: np.ndarray, turns_m: dict[str, float]) -> np.ndarray:
    """Each arc length's turn: the last turn at or before it (``T3`` is T3 up to T4); before
    the first turn, the last one of the lap (the stretch across the line)."""
    if not turns_m:
        return np.full(np.shape(s_wrapped_m), "", dtype=object)
    names = sorted(turns_m, key=turns_m.get)
    where = np.array([turns_m[n] for n in names])
    idx = np.searchsorted(where, np.asarray(s_wrapped_m, float), side="right") - 1
    return np.asarray(names, dtype=object)[idx % len(names)]


def grouped_statistics(solves: pd.DataFrame, by: str) -> dict[str, dict]:
    """:func:`solve_statistics` per value of column ``by`` (e.g. ``lap``, ``turn``)."""
    out = {}
    for key, group in solves.groupby(by, sort=True, dropna=True):
        out[str(key)] = solve_statistics(group)
    return out
