"""Channels a report plots that the session table does not carry directly.

All functions take session-table columns (SI units) and return arrays on the session's rows
unless said otherwise.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

G_MPS2 = 9.80665  #: standard gravity, m/s² (the report's "g")


def combined_accel_g(table: pd.DataFrame) -> np.ndarray:
    """Total horizontal acceleration √(a_x² + a_y²) of the filtered body accelerations
    (the session's 9 Hz Butterworth), in g — the colour of the paper's Fig. 5 map."""
    return np.hypot(table["ax_filt_mps2"].to_numpy(float),
                    table["ay_filt_mps2"].to_numpy(float)) / G_MPS2


def break_at_wraps(s_m: np.ndarray, *values: np.ndarray, jump_m: float = 50.0
                   ) -> tuple[np.ndarray, ...]:
    """``s_m`` and ``values`` with a NaN inserted wherever s jumps back (the line) or ahead
    by more than ``jump_m`` (a gap), so that a line plot along s does not draw across."""
    s = np.asarray(s_m, float)
    cut = np.nonzero(np.abs(np.diff(s)) > jump_m)[0] + 1
    out = [np.insert(s, cut, np.nan)]
    for v in values:
        out.append(np.insert(np.asarray(v, float), cut, np.nan))
    return tuple(out)


def at_times(t_s: np.ndarray, source_t_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` (sampled at ``source_t_s``) linearly interpolated at ``t_s``; NaN outside."""
    src = np.asarray(source_t_s, float)
    v = np.asarray(values, float)
    ok = np.isfinite(src) & np.isfinite(v)
    if ok.sum() < 2:
        return np.full(np.shape(t_s), np.nan)
    return np.interp(t_s, src[ok], v[ok], left=np.nan, right=np.nan)


def passes(table: pd.DataFrame) -> list[tuple[int, np.ndarray]]:
    """The session's rows per lap number (lap 0: before the first line crossing), each as
    ``(lap, row indices)`` with finite s, in time order."""
    lap = table["lap"].to_numpy()
    ok = np.isfinite(table["s_unwrapped_m"].to_numpy(float))
    out = []
    for k in np.unique(lap[ok]):
        rows = np.nonzero((lap == k) & ok)[0]
        if rows.size >= 2:
            out.append((int(k), rows))
    return out


def time_delta_to_reference(table: pd.DataFrame, rows: np.ndarray, reference) -> np.ndarray:
    """Δt(s) of one pass against the reference lap, s: the time the car took from the pass's
    first s to each s, minus the reference's time over the same stretch (+ = slower)."""
    t = table["t_s"].to_numpy(float)[rows]
    s = table["s_unwrapped_m"].to_numpy(float)[rows]
    t_ref = reference.at(s, "t_s")[:, 0]
    return (t - t[0]) - (t_ref - t_ref[0])


def time_delta_to_lap(table: pd.DataFrame, rows: np.ndarray, base_table: pd.DataFrame,
                      base_rows: np.ndarray) -> np.ndarray:
    """Δt(s) of one pass against a complete base lap (the best lap when there is no
    reference), by lap distance: both times from the base lap's start, + = slower."""
    d = table["lap_distance_m"].to_numpy(float)[rows]
    t = table["t_s"].to_numpy(float)[rows]
    bd = base_table["lap_distance_m"].to_numpy(float)[base_rows]
    bt = base_table["t_s"].to_numpy(float)[base_rows]
    order = np.argsort(bd, kind="stable")
    tb = np.interp(d, bd[order], bt[order] - bt[0], left=np.nan, right=np.nan)
    tb0 = np.interp(d[0], bd[order], bt[order] - bt[0])
    return (t - t[0]) - (tb - tb0)
