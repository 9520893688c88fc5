"""Laps, sectors and partial times from the projected arc length.

``s`` from the sequential projection lies in ``[0, L)``; it is unwrapped (a drop of more than
``L/2`` between samples is a crossing of the start/finish line), so ``s_unw = k L + s`` in lap
``k``. Crossing times of any arc length (the line, sector ends, turns) are found by linear
interpolation of time against the running maximum of ``s_unw``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from lapkit.errors import InputError
from lapkit.ingest.turns import TURNS


def track_turns(track_name: str) -> tuple[dict[str, float], list[float]]:
    """``({turn: s_m}, sector ends in m)`` for a track; empty when lapkit has no list."""
    entry = TURNS.get(track_name, {})
    return dict(entry.get("turns", {})), list(entry.get("sectors_m", []))


def unwrap_s(s: NDArray[np.float64], length_m: float) -> NDArray[np.float64]:
    """Continuous arc length: add ``L`` at each forward line crossing (NaN kept)."""
    out = np.full(s.shape, np.nan)
    ok = np.isfinite(s)
    if not ok.any():
        return out
    v = s[ok]
    d = np.diff(v)
    k = np.concatenate([[0], np.cumsum((d < -length_m / 2).astype(int)
                                       - (d > length_m / 2).astype(int))])
    out[ok] = v + k * length_m
    return out


def lap_columns(s_unw: NDArray[np.float64], length_m: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lap number (0 before the first line crossing, +1 at each) and lap distance."""
    ok = np.isfinite(s_unw)
    lap = np.full(s_unw.shape, np.nan)
    dist = np.full(s_unw.shape, np.nan)
    if ok.any():
        k = np.floor(s_unw[ok] / length_m)
        lap[ok] = k - k[0]
        dist[ok] = s_unw[ok] - k * length_m
    return lap, dist


def crossing_time(t: NDArray[np.float64], s_unw: NDArray[np.float64], target: float
                  ) -> float:
    """Time at which the car first reaches ``s_unw = target`` (NaN if never)."""
    ok = np.isfinite(s_unw) & np.isfinite(t)
    if not ok.any():
        return float("nan")
    sm = np.maximum.accumulate(s_unw[ok])
    if target < sm[0] or target > sm[-1]:
        return float("nan")
    j = int(np.searchsorted(sm, target, side="left"))
    if j == 0:
        return float(t[ok][0])
    t0, t1, s0, s1 = t[ok][j - 1], t[ok][j], sm[j - 1], sm[j]
    return float(t0 + (t1 - t0) * (target - s0) / max(s1 - s0, 1e-12))


def lap_table(t: NDArray[np.float64], s_unw: NDArray[np.float64], length_m: float,
              sectors_m: list[float]) -> pd.DataFrame:
    """One row per lap that starts and ends at the line inside the data: lap number, start and
    end time, lap time and sector times (sector ends at ``sectors_m`` and the line)."""
    ok = np.isfinite(s_unw)
    cols = ["lap", "t_start_s", "t_end_s", "lap_time_s"] + [
        f"sector_{i + 1}_s" for i in range(len(sectors_m) + 1)]
    if not ok.any():
        return pd.DataFrame(columns=cols)
    k_first = np.floor(s_unw[ok][0] / length_m)
    k0 = int(np.ceil(np.nanmin(s_unw) / length_m))
    k1 = int(np.floor(np.nanmax(s_unw) / length_m))
    rows = []
    for k in range(k0, k1):
        bounds = [k * length_m + b for b in [0.0, *sectors_m, length_m]]
        times = [crossing_time(t, s_unw, b) for b in bounds]
        row = {"lap": int(k - k_first), "t_start_s": times[0], "t_end_s": times[-1],
               "lap_time_s": times[-1] - times[0]}
        for i in range(len(bounds) - 1):
            row[f"sector_{i + 1}_s"] = times[i + 1] - times[i]
        rows.append(row)
    return pd.DataFrame(rows, columns=cols)


def partial_times(t: NDArray[np.float64], s_unw: NDArray[np.float64], length_m: float,
                  s_from: float, s_to: float) -> pd.DataFrame:
    """Time from arc length ``s_from`` to ``s_to`` (wrapping past the line if ``s_to <=
    s_from``) for every pass through both inside the data."""
    span = (s_to - s_from) % length_m or length_m
    rows = []
    lo, hi = np.nanmin(s_unw), np.nanmax(s_unw)
    k = int(np.floor((lo - s_from) / length_m))
    while k * length_m + s_from <= hi:
        a = k * length_m + s_from
        b = a + span
        if a >= lo and b <= hi:
            ta, tb = crossing_time(t, s_unw, a), crossing_time(t, s_unw, b)
            rows.append({"t_from_s": ta, "t_to_s": tb, "time_s": tb - ta})
        k += 1
    return pd.DataFrame(rows, columns=["t_from_s", "t_to_s", "time_s"])


def resolve_turn(track_name: str, turn: str | float) -> float:
    """A turn name of the track's list (``"T2"``) or an arc length in metres."""
    if isinstance(turn, int | float):
        return float(turn)
    turns, _ = track_turns(track_name)
    key = turn.upper() if turn.upper() in turns else turn
    if key not in turns:
        try:
            return float(turn)
        except ValueError:
            raise InputError(f"unknown turn {turn!r}; known: {', '.join(turns) or 'none'}",
                             source=track_name) from None
    return float(turns[key])
