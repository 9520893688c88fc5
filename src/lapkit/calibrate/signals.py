"""Session columns → the stretches the fits use: valid navigation, moving, finite signals."""

from __future__ import annotations

import numpy as np

from lapkit.calibrate.load_transfer import PitchData, runs_of, transient_weights

#: below this speed slip angles and pitch dynamics are not the model's, m/s
MIN_SPEED_MPS = 5.0
#: a stretch shorter than this is dropped, s
MIN_STRETCH_S = 2.0


def valid_rows(table) -> np.ndarray:
    """Rows with valid navigation (no GNSS gap) and speed above :data:`MIN_SPEED_MPS`."""
    ok = np.ones(len(table), bool)
    for col, good in (("nav_valid", True), ("gnss_gap", False)):
        if col in table:
            ok &= table[col].fillna(not good).to_numpy(bool) == good
    return ok & (table["speed_mps"].to_numpy(float) > MIN_SPEED_MPS)


def stretches(mask: np.ndarray, t_s: np.ndarray) -> list[np.ndarray]:
    """Contiguous runs of ``mask`` at least :data:`MIN_STRETCH_S` long, as row indices."""
    return [np.arange(a, b) for a, b in runs_of(mask)
            if b - a >= 2 and t_s[b - 1] - t_s[a] >= MIN_STRETCH_S]


def road_grade_rad(session, s_m: np.ndarray) -> np.ndarray:
    """The track's grade at the car's s (+ downhill, as the INS pitch's nose-down); zero on
    a flat plane or where s is unknown."""
    track = session.track
    if track is None or not np.isfinite(s_m).any() or getattr(track, "flat", False):
        return np.zeros_like(s_m)
    return np.where(np.isfinite(s_m), track.interp("grade_rad", np.nan_to_num(s_m)), 0.0)


def pitch_data(label: str, session) -> list[PitchData]:
    """The session's stretches for the load-transfer fit (empty without a pitch channel)."""
    tab = session.table
    if "pitch_rad" not in tab or not tab["pitch_rad"].notna().any():
        return []
    t = tab["t_s"].to_numpy(float)
    ax = tab["ax_filt_mps2"].to_numpy(float)
    pitch = tab["pitch_rad"].to_numpy(float) - road_grade_rad(
        session, tab["s_m"].to_numpy(float) if "s_m" in tab else np.full(len(tab), np.nan))
    mask = valid_rows(tab) & np.isfinite(ax) & np.isfinite(pitch)
    out = []
    for rows in stretches(mask, t):
        out.append(PitchData(label, t[rows], ax[rows], pitch[rows],
                             transient_weights(t[rows], ax[rows])))
    return out
